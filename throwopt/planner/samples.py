"""A trajectory as a plan: its 1 ms samples, its MIT frames and its release, and the check of
every limit on the samples.

The planner's own check (:class:`PlanSampler`) recomputes the torques of every sample with the
compiled RNEA (the states and torques in compiled C with a compiler,
:class:`~throwopt.planner.kernel.SampleKernel`, else numpy); :func:`check_samples` is the same
check with Pinocchio's own RNEA, for tests and users. It also checks that the ball leaves the
head after the release (:meth:`PlanSampler.release_problem`), as the client's plan check does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from throwopt.arrays import readonly
from throwopt.compiled import BufferedFunction, CompiledFunction
from throwopt.planner.clock import elapsed_ms
from throwopt.planner.kernel import SampleKernel
from throwopt.planner.ocp import OcpSettings
from throwopt.planner.result import Frames, Plan, PlanStatus, Release
from throwopt.robot.model import RobotModel

__all__ = ["PlanSampler", "check_samples"]


def check_samples(model: RobotModel, plan: Plan, *, tol: float = 1e-6) -> str | None:
    """An independent check of a plan's 1 ms samples; ``None`` if every limit holds, else why.

    Torques are recomputed with Pinocchio's RNEA (with the ball before the release).
    """
    loaded = model.loaded_model()
    data_loaded, data_free = loaded.createData(), model.create_data()
    carried = plan.ball_carried()
    for i, t in enumerate(plan.t_s):
        q, dq, ddq = plan.q_rad[i], plan.dq_rad_s[i], plan.ddq_rad_s2[i]
        if np.any(q < model.min_q_rad - tol) or np.any(q > model.max_q_rad + tol):
            return f"q out of limits at t={t:.3f} s: {np.round(q, 4).tolist()}"
        if np.any(np.abs(dq) > model.max_dq_rad_s + tol):
            return f"|dq| above the limit at t={t:.3f} s: {np.round(dq, 3).tolist()}"
        pm, data = (loaded, data_loaded) if carried[i] else (model.pin_model, data_free)
        tau = pin.rnea(pm, data, q, dq, ddq)
        if np.any(np.abs(tau) > model.max_tau_nm + tol):
            return f"|tau| above the limit at t={t:.3f} s: {np.round(tau, 3).tolist()}"
    return None


#: The samples whose lift the release check computes at once (64 ms): most balls clear the
#: rim within it, the rest within the next.
_LIFT_CHUNK = 64

#: The slack of the planner's sample check [rad, rad/s, N m]: rounding, not margin.
_LIMIT_TOL = 1e-6


@dataclass(frozen=True, slots=True)
class _Layout:
    """Where a discretisation's plan is evaluated: its 1 ms samples (the last at the end, at
    rest), then each frame's start, middle and end, then the end once more (its holding
    torque).

    Attributes:
        t_s: The samples' instants [s].
        frame_of: ``(M + 1,)`` each evaluated state's frame (its start state's node); the last
            entry is the end's node ``N``.
        offset_s: ``(M, 1)`` the instant of each inside its frame [s] (all but the last).
        loaded: ``(M + 1,)`` whether the ball is carried there.
        frame_t_s: ``(N + 1,)`` the frames' send times [s] (the last: the end, held).
    """

    t_s: np.ndarray
    frame_of: np.ndarray
    offset_s: np.ndarray
    loaded: np.ndarray
    frame_t_s: np.ndarray

    @classmethod
    def make(cls, N: int, R: int, h: float) -> _Layout:
        steps = int(round(h / 1e-3))
        frame = np.repeat(np.arange(N), steps)
        inside = np.tile(np.arange(steps) * 1e-3, N)
        pf = np.repeat(np.arange(N), 3)
        ps = np.tile(np.array([0.0, h / 2, h]), N)
        # the end sample (index len(frame)) is overwritten with the end at rest; it sits on the
        # last frame's start here only to keep the arrays aligned
        frame_of = np.concatenate([frame, [N - 1], pf, [N]])
        offset = np.concatenate([inside, [0.0], ps])[:, None]
        loaded = np.concatenate([frame < R, [False], pf < R, [False]])
        t_s = np.concatenate([frame * h + inside, [N * h]])
        frame_t_s = np.arange(N + 1) * h
        for array in (t_s, frame_of, offset, loaded, frame_t_s):
            array.flags.writeable = False
        return cls(t_s, frame_of, offset, loaded, frame_t_s)


class PlanSampler:
    """Turns trajectories of one robot model into plans (:meth:`plan`), its torques on the
    compiled RNEA with and without the ball (``rnea_pair``, from
    :func:`~throwopt.planner.condensed.rnea_pair_function`).

    Args:
        model: The arm.
        rnea_pair: ``[q; dq; ddq] -> [tau with the ball; tau without]``, compiled.
        kp_nm_rad, kd_nm_s_rad: The firmware PD gains the frames carry (one per joint, or one
            for all).
        kernel: The states and torques in compiled C instead (one RNEA per instant, the model
            with the ball or without it; :class:`~throwopt.planner.kernel.SampleKernel`); the
            numpy code with ``rnea_pair`` is its reference.
        ball_lift: ``(q, tau, [p_R; v_R]) -> lift``, compiled
            (:func:`~throwopt.planner.condensed.ball_lift_function`), and
        rim_depth_m: how far off the pocket, along its normal, the ball is out of the head [m]:
            with both, a plan whose pocket catches the ball again after the release is refused
            (:meth:`release_problem`); ``None``: not checked.
    """

    def __init__(
        self,
        model: RobotModel,
        rnea_pair: CompiledFunction,
        kp_nm_rad: Sequence[float],
        kd_nm_s_rad: Sequence[float],
        kernel: SampleKernel | None = None,
        ball_lift: CompiledFunction | None = None,
        rim_depth_m: float | None = None,
    ):
        self.model = model
        self._ball_lift = ball_lift if rim_depth_m is not None else None
        self._rim_depth_m = rim_depth_m
        self._lift_functions: dict[int, BufferedFunction] = {}
        self._kernel = kernel
        self.kp_nm_rad = kp_nm_rad
        self.kd_nm_s_rad = kd_nm_s_rad
        # one gain per joint, read-only (every plan's frames share them)
        self._gains = tuple(
            readonly(np.resize(np.asarray(g, dtype=float), model.nq))
            for g in (kp_nm_rad, kd_nm_s_rad)
        )
        self._rnea_pair = rnea_pair
        #: the limits every sample is checked against (``limit_problem``'s)
        self._limits = tuple(
            np.asarray(v, dtype=float)
            for v in (model.min_q_rad, model.max_q_rad, model.max_dq_rad_s, model.max_tau_nm)
        )
        self._sample_functions: dict[int, Any] = {}
        self._layouts: dict[tuple[int, int, float], _Layout] = {}
        #: the release's ball state is computed in this workspace (one sampler per planner)
        self._data = model.create_data()

    def _sample_function(self, count: int) -> Any:
        if count not in self._sample_functions:
            self._sample_functions[count] = BufferedFunction(self._rnea_pair.function.map(count))
        return self._sample_functions[count]

    def _layout(self, N: int, R: int, h: float) -> _Layout:
        """The sample instants of a discretisation (cached)."""
        key = (N, R, h)
        if key not in self._layouts:
            layout = self._layouts[key] = _Layout.make(N, R, h)
            if self._kernel is not None:
                # the end sample (index t_s.size - 1) at rest at the end, as the last entry
                frame_of = np.array(layout.frame_of)
                frame_of[layout.t_s.size - 1] = N
                self._kernel.bind(key, N, frame_of, layout.offset_s[:, 0], layout.loaded)
        return self._layouts[key]

    def torques(
        self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, loaded: np.ndarray
    ) -> np.ndarray:
        """RNEA torques ``(M, nq)`` at ``M`` states, with the ball where ``loaded``."""
        nq = self.model.nq
        (out,) = self._sample_function(len(q))(np.hstack([q, dq, ddq]))
        out = out.T  # (M, 2 nq)
        return np.where(loaded[:, None], out[:, :nq], out[:, nq:])

    def plan(
        self,
        settings: OcpSettings,
        X: np.ndarray,
        A: np.ndarray,
        started: float,
        base: dict,
        iterations: int,
        solver_name: str,
        status: PlanStatus,
        reachable: float | None,
    ) -> tuple[Plan, str | None]:
        """The plan of a trajectory, and ``None`` or why its samples break a limit.

        Args:
            settings: The trajectory's discretisation.
            X, A: Node states ``(N + 1, 2 nq)`` and frame accelerations ``(N, nq)`` [rad/s^2].
            started: When the solve started (``time.perf_counter()``), for ``solve_time_ms``.
            base: The plan's fields that do not depend on the trajectory (request, model names).
            iterations, solver_name, status: What solved it, how.
            reachable: The envelope's speed for the request's direction [m/s], if known.
        """
        nq = self.model.nq
        h = settings.period_s
        R, N = settings.n_throw, settings.n_frames
        layout = self._layout(N, R, h)
        # 1 ms samples of the planned motion (exact quadratics per frame), then the end at rest,
        # and each frame's start, middle and end (the feed-forward's torques), then the end's
        # holding torque: every torque the plan needs in one call of the compiled RNEA
        n_s = layout.t_s.size
        if self._kernel is not None:
            q_all, dq_all, ddq_all, tau_all = self._kernel.samples((N, R, h), X, A)
        else:
            at = layout.frame_of
            s = layout.offset_s
            x_at, a_at = X[at], A[at[:-1]]
            q_all = np.empty((at.size, nq))
            dq_all = np.zeros((at.size, nq))
            ddq_all = np.zeros((at.size, nq))
            inner = slice(0, at.size - 1)
            q_all[inner] = x_at[:-1, :nq] + s * x_at[:-1, nq:] + 0.5 * s * s * a_at
            dq_all[inner] = x_at[:-1, nq:] + s * a_at
            ddq_all[inner] = a_at
            q_all[-1] = X[N, :nq]
            # the sample at the end is at rest (its velocity and acceleration zero)
            q_all[n_s - 1], dq_all[n_s - 1], ddq_all[n_s - 1] = X[N, :nq], 0.0, 0.0
            tau_all = self.torques(q_all, dq_all, ddq_all, layout.loaded)
        q_s, dq_s, ddq_s, tau_s = q_all[:n_s], dq_all[:n_s], ddq_all[:n_s], tau_all[:n_s]
        t_s = layout.t_s
        if self._kernel is not None and self._kernel.within_limits(
            q_s, dq_s, tau_s, self._limits, _LIMIT_TOL
        ):
            problem = None  # every sample within every limit: the same test, in C
        else:
            problem = self.limit_problem(t_s, q_s, dq_s, tau_s)
        q_r, dq_r = X[R, :nq], X[R, nq:]
        p_ball, v_ball, _ = self.model.ball_state(q_r, dq_r, self._data)
        if problem is None and self._ball_lift is not None:
            problem = self.release_problem(t_s, q_s, R * int(round(h / 1e-3)), p_ball, v_ball)
        # frames: setpoints at mid-frame, feed-forward = the frame's mean torque (Simpson)
        # the last frame: the end, at rest, held with its holding torque
        kp, kd = self._gains
        tau_p = tau_all[n_s:-1].reshape(N, 3, nq)
        f_tau = np.empty((N + 1, nq))
        np.add(tau_p[:, 0], 4 * tau_p[:, 1], out=f_tau[:N])
        f_tau[:N] += tau_p[:, 2]
        f_tau[:N] /= 6
        f_tau[N] = tau_all[-1]
        f_q = np.empty((N + 1, nq))
        np.add(X[:N, :nq], h / 2 * X[:N, nq:], out=f_q[:N])
        f_q[:N] += h * h / 8 * A
        f_q[N] = X[N, :nq]
        f_dq = np.zeros((N + 1, nq))
        np.add(X[:N, nq:], h / 2 * A, out=f_dq[:N])
        frames = Frames(
            period_s=h,
            t_s=layout.frame_t_s,
            q_rad=f_q,
            dq_rad_s=f_dq,
            tau_ff_nm=f_tau,
            kp_nm_rad=kp,
            kd_nm_s_rad=kd,
            release_index=R,
        )
        release = Release(
            t_s=R * h, q_rad=q_r, dq_rad_s=dq_r, ball_position_m=p_ball, ball_velocity_mps=v_ball
        )
        plan = Plan(
            status=status,
            message=f"{solver_name}: {iterations} iterations, release at {R * h:.2f} s",
            solve_time_ms=elapsed_ms(started),
            t_s=t_s,
            q_rad=q_s,
            dq_rad_s=dq_s,
            ddq_rad_s2=ddq_s,
            tau_nm=tau_s,
            release=release,
            frames=frames,
            max_speed_mps=reachable,
            solver=solver_name,
            iterations=iterations,
            **base,
        )
        return plan, problem

    def release_problem(
        self,
        t_s: np.ndarray,
        q: np.ndarray,
        release: int,
        p_ball: np.ndarray,
        v_ball: np.ndarray,
    ) -> str | None:
        """``None`` if the ball, released at sample ``release`` at ``p_ball``, ``v_ball`` [m,
        m/s] and flying free under gravity, gets ``rim_depth_m`` off the pocket along its
        normal before the pocket (on the samples ``q`` after it) catches it again; else why.

        The rule of the client's plan check
        (:func:`~throwopt.teleop.recompute.check_ball_leaves`, a loop of Pinocchio's forward
        kinematics: its reference), on every sample at once. A plan that breaks it would be
        refused by the client; refused here, the planner tries its next attempt.
        """
        assert self._ball_lift is not None and self._rim_depth_m is not None
        rim = self._rim_depth_m
        released = np.concatenate([p_ball, v_ball])
        lifted = False  # off the net at some sample before this chunk
        # most balls clear the rim within 40-90 ms: the lift in chunks, until it is clear
        for start in range(release + 1, len(q), _LIFT_CHUNK):
            after = q[start : start + _LIFT_CHUNK]
            count = len(after)
            if count not in self._lift_functions:
                mapped = self._ball_lift.function.map(count, [False, False, True], [False])
                self._lift_functions[count] = BufferedFunction(mapped)
            tau = t_s[start : start + count] - t_s[release]
            (lift,) = self._lift_functions[count].raw(after, tau, released)
            above = lift >= rim
            end = int(np.argmax(above)) if above.any() else count
            # caught: back at 0 (or below) after having lifted off, before it cleared
            up = lift[:end] > 0.0
            first_up = 0 if lifted else (int(np.argmax(up)) + 1 if up.any() else end)
            down = ~up[first_up:]
            if down.any():
                k = first_up + int(np.argmax(down))
                return (
                    f"the pocket catches the ball again {1e3 * tau[k]:.0f} ms after the release "
                    f"(t={t_s[start + k]:.3f} s) before it clears the rim ({1e3 * rim:.0f} mm)"
                )
            if end < count:
                return None
            lifted = lifted or bool(up.any())
        return f"the ball does not clear the rim ({1e3 * rim:.0f} mm) by the plan's end"

    def limit_problem(
        self,
        t_s: np.ndarray,
        q: np.ndarray,
        dq: np.ndarray,
        tau: np.ndarray,
        tol: float = _LIMIT_TOL,
    ) -> str | None:
        """``None`` if every sample is within the model's limits (``tol`` of slack), else the
        first limit broken, when, and the sample's values."""
        m = self.model
        if (
            np.all(q >= m.min_q_rad - tol)
            and np.all(q <= m.max_q_rad + tol)
            and np.all(np.abs(dq) <= m.max_dq_rad_s + tol)
            and np.all(np.abs(tau) <= m.max_tau_nm + tol)
        ):
            return None  # every limit holds (NaN fails every comparison: never here)
        checks = (
            ("q out of limits", (q < m.min_q_rad - tol) | (q > m.max_q_rad + tol), q),
            ("|dq| above the limit", np.abs(dq) > m.max_dq_rad_s + tol, dq),
            ("|tau| above the limit", np.abs(tau) > m.max_tau_nm + tol, tau),
        )
        for what, bad, values in checks:
            rows = np.nonzero(bad.any(axis=1))[0]
            if rows.size:
                i = rows[0]
                return f"{what} at t={t_s[i]:.3f} s: {np.round(values[i], 3).tolist()}"
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(tau))):
            return "non-finite samples"
        return None
