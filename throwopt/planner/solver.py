"""``Planner``: validate a request, solve the throw OCP, and turn the solution into a plan.

The fast path is fatrop (a structure-exploiting interior-point solver shipped in the CasADi
wheel) on the stage-wise problem of :mod:`throwopt.planner.ocp`, warm-started from the last
solution of the same discretisation. The robust fallback is IPOPT on the same problem from a cold
start (status ``ok_fallback``). A solution is accepted only when its 1 ms samples pass an
independent check of every limit (:func:`check_samples`); otherwise the status is ``failed``.

The release time is free over the frame grid: ``n_throw`` is chosen by the agility setting
(faithful: a longer, gentler throw; aggressive: a short one), and when the preferred
discretisation fails the neighbouring ones are tried.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from throwopt.errors import StateError
from throwopt.model import RobotModel, load_model
from throwopt.planner.ocp import OcpSettings, ThrowOcp, build_ocp, direction_basis, model_functions
from throwopt.planner.result import Frames, Plan, PlanRequest, PlanStatus, Release
from throwopt.speedmap import envelope_from_table

logger = logging.getLogger(__name__)

__all__ = ["READY_POSE_RAD", "Planner", "PlannerConfig", "check_samples", "validate_request"]

#: The documented ready-to-throw pose [rad]: upper arm raised forward and up (pitch 2.0),
#: elbow flexed (2.4) so that the hand is behind the elbow and above the shoulder, pocket facing
#: forward. The default start of a request.
READY_POSE_RAD = (2.0, 0.0, 0.0, 2.4)

MAX_ABS_AZIMUTH_DEG = 180.0
MAX_ABS_ELEVATION_DEG = 80.0
MAX_SPEED_MPS = 50.0

#: Building CasADi expressions and solvers is not thread-safe (concurrent construction in two
#: planner threads crashed the planner service): every planner builds under this lock. Solving
#: with solvers already built runs in parallel.
_BUILD_LOCK = threading.Lock()


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """How the planner solves.

    Attributes:
        ready_pose_rad: Default start pose [rad].
        n_throw_by_agility: Frames to the release for agility 0 (faithful) .. 1 (aggressive),
            interpolated and rounded.
        n_brake: Frames from release to rest.
        kp_nm_rad, kd_nm_s_rad: Firmware PD gains the frames carry (tracking of the plan).
        timeout_ms: Default solve deadline [ms].
        max_iterations: Iteration cap of the fast path.
        use_fallback: Try IPOPT from a cold start when the fast path fails.
        envelope: Optional reachable-speed table ``(azimuth_deg, elevation_deg, max_speed_mps)``
            used to refuse requests beyond reach before solving.
    """

    ready_pose_rad: tuple[float, ...] = READY_POSE_RAD
    n_throw_by_agility: tuple[int, int] = (28, 20)
    n_brake: int = 25
    kp_nm_rad: tuple[float, ...] = (20.0, 20.0, 20.0, 12.0)
    kd_nm_s_rad: tuple[float, ...] = (0.3, 0.3, 0.3, 0.18)
    timeout_ms: float = 2000.0
    max_iterations: int = 200
    use_fallback: bool = True
    envelope: tuple[tuple[float, ...], tuple[float, ...], tuple[tuple[float, ...], ...]] | None = (
        None
    )
    settings: OcpSettings = field(default_factory=OcpSettings)


def validate_request(
    model: RobotModel, request: PlanRequest, ready_pose: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Check a request; return its start state. Raises :class:`StateError` with the reason."""
    for name, value, bound in (
        ("azimuth_deg", request.azimuth_deg, MAX_ABS_AZIMUTH_DEG),
        ("elevation_deg", request.elevation_deg, MAX_ABS_ELEVATION_DEG),
    ):
        if not math.isfinite(value):
            raise StateError(f"{name}={value} is not a finite number")
        if abs(value) > bound:
            raise StateError(f"{name}={value} is outside [-{bound}, {bound}] deg")
    speed = request.speed_mps
    if not math.isfinite(speed) or speed <= 0.0:
        raise StateError(f"speed_mps={speed} must be a positive finite number")
    if speed > MAX_SPEED_MPS:
        raise StateError(f"speed_mps={speed} is absurd (above {MAX_SPEED_MPS} m/s)")
    if not (math.isfinite(request.agility) and 0.0 <= request.agility <= 1.0):
        raise StateError(f"agility={request.agility} must be in [0, 1]")
    q = ready_pose if request.start_q_rad is None else request.start_q_rad
    return model.check_state(q, request.start_dq_rad_s, what="start state")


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


class _Discretisation:
    """One built problem (one ``n_throw``) with its solvers and last solution (warm start)."""

    def __init__(
        self, model: RobotModel, settings: OcpSettings, functions: dict, max_iterations: int
    ):
        with _BUILD_LOCK:
            self.ocp: ThrowOcp = build_ocp(model, settings, functions)
            opts: dict[str, Any] = {
                "structure_detection": "auto",
                "equality": self.ocp.equality,
                "expand": True,
                "print_time": False,
                "fatrop": {"print_level": 0, "max_iter": max_iterations, "tol": 1e-7},
            }
            self.fast = ca.nlpsol("throw_fatrop", "fatrop", self.ocp.nlp, opts)
        self._fallback: ca.Function | None = None
        self.last: dict | None = None

    def fallback(self) -> ca.Function:
        if self._fallback is None:
            with _BUILD_LOCK:
                self._fallback = self._build_fallback()
        return self._fallback

    def _build_fallback(self) -> ca.Function:
        return ca.nlpsol(
            "throw_ipopt",
            "ipopt",
            self.ocp.nlp,
            {
                "expand": True,
                "print_time": False,
                "ipopt": {
                    "print_level": 0,
                    "max_iter": 1000,
                    "sb": "yes",
                    "max_wall_time": 5.0,
                },
            },
        )


class Planner:
    """Plans torque-limited throws for one robot model. Not thread-safe: one per worker.

    Args:
        model: The arm (default: the agile arm's URDF).
        config: Solver settings.
    """

    def __init__(self, model: RobotModel | None = None, config: PlannerConfig | None = None):
        self.model = model or load_model()
        self.config = config or PlannerConfig()
        with _BUILD_LOCK:
            self._functions = model_functions(self.model)
        self._discretisations: dict[int, _Discretisation] = {}
        self._loaded = self.model.loaded_model()
        self._envelope = (
            None if self.config.envelope is None else envelope_from_table(*self.config.envelope)
        )

    # ------------------------------------------------------------------ public
    def warm_up(self, agility: float = 0.5) -> None:
        """Build the preferred discretisation now (it takes a second)."""
        self._discretisation(self._n_throw(agility))

    def solve(self, request: PlanRequest) -> Plan:
        """Plan one throw. Never raises for a bad request: the status says what happened."""
        started = time.perf_counter()
        base: dict[str, Any] = {
            "request": request,
            "joint_names": self.model.joint_names,
            "urdf": str(self.model.urdf_path),
            "ball_frame": self.model.arm.ball_frame,
        }
        try:
            q0, dq0 = validate_request(self.model, request, self.config.ready_pose_rad)
        except StateError as exc:
            return Plan(
                status=PlanStatus.INVALID, message=str(exc), solve_time_ms=_ms(started), **base
            )
        reachable = self.max_speed_mps(request.azimuth_deg, request.elevation_deg)
        if reachable is not None and request.speed_mps > reachable:
            return Plan(
                status=PlanStatus.INFEASIBLE,
                message=(
                    f"speed_mps={request.speed_mps:.2f} exceeds the reachable {reachable:.2f} m/s for "
                    f"azimuth {request.azimuth_deg:.1f} deg, elevation {request.elevation_deg:.1f} deg"
                ),
                solve_time_ms=_ms(started),
                max_speed_mps=reachable,
                **base,
            )
        timeout_ms = request.timeout_ms or self.config.timeout_ms
        n_pref = self._n_throw(request.agility)
        params = self._params(q0, dq0, request.target_velocity_mps())
        attempts: list[str] = []
        for n_throw, use_fallback in self._attempts(n_pref):
            if _ms(started) > timeout_ms:
                return Plan(
                    status=PlanStatus.TIMEOUT,
                    message=f"no plan within {timeout_ms:.0f} ms ({'; '.join(attempts)})",
                    solve_time_ms=_ms(started),
                    max_speed_mps=reachable,
                    **base,
                )
            disc = self._discretisation(n_throw)
            solution, iterations, solver_name, ok = self._run(disc, params, q0, dq0, use_fallback)
            attempts.append(f"{solver_name} n_throw={n_throw}: {'ok' if ok else 'failed'}")
            if not ok:
                continue
            plan = self._plan_from_solution(
                disc,
                solution,
                request,
                started,
                base,
                iterations,
                solver_name,
                PlanStatus.OK_FALLBACK if use_fallback or n_throw != n_pref else PlanStatus.OK,
            )
            problem = check_samples(self.model, plan)
            if problem is None:
                disc.last = solution
                return plan
            attempts.append(f"rejected by the sample check: {problem}")
        return Plan(
            status=PlanStatus.FAILED,
            message="no solver converged: " + "; ".join(attempts),
            solve_time_ms=_ms(started),
            max_speed_mps=reachable,
            **base,
        )

    def max_speed_mps(self, azimuth_deg: float, elevation_deg: float) -> float | None:
        """Reachable release speed for a direction from the ready pose [m/s], from the envelope
        table (bilinear, clamped at the grid's edges); ``None`` without a table."""
        if self._envelope is None:
            return None
        return self._envelope(azimuth_deg, elevation_deg)

    # ------------------------------------------------------------------ internals
    def _n_throw(self, agility: float) -> int:
        slow, fast = self.config.n_throw_by_agility
        return int(round(slow + (fast - slow) * min(max(agility, 0.0), 1.0)))

    def _attempts(self, n_pref: int) -> list[tuple[int, bool]]:
        out = [(n_pref, False)]
        if self.config.use_fallback:
            out += [(n_pref, True), (n_pref + 4, True), (n_pref - 4, True)]
        return out

    def _discretisation(self, n_throw: int) -> _Discretisation:
        if n_throw not in self._discretisations:
            settings = dataclasses.replace(
                self.config.settings, n_throw=n_throw, n_brake=self.config.n_brake
            )
            self._discretisations[n_throw] = _Discretisation(
                self.model, settings, self._functions, self.config.max_iterations
            )
        return self._discretisations[n_throw]

    def _params(self, q0: np.ndarray, dq0: np.ndarray, v_target: np.ndarray) -> np.ndarray:
        e1, e2 = direction_basis(v_target)
        return np.concatenate([q0, dq0, v_target, e1, e2])

    def _initial_guess(self, disc: _Discretisation, q0: np.ndarray, dq0: np.ndarray) -> np.ndarray:
        N = disc.ocp.layout.n_frames
        h = disc.ocp.settings.period_s
        X = np.zeros((N + 1, 2 * self.model.nq))
        U = np.zeros((N, self.model.nq))
        # brake the start velocity exponentially (time constant brake_s), then stand still
        brake_s = 0.1
        q, dq = q0.copy(), dq0.copy()
        for k in range(N + 1):
            X[k] = np.concatenate([q, dq])
            if k < N:
                a = -dq / brake_s
                U[k] = a
                q = q + h * dq + h * h / 2 * a
                dq = dq + h * a
        return disc.ocp.layout.pack(X, U)

    def _run(
        self,
        disc: _Discretisation,
        params: np.ndarray,
        q0: np.ndarray,
        dq0: np.ndarray,
        use_fallback: bool,
    ) -> tuple[dict, int, str, bool]:
        ocp = disc.ocp
        if use_fallback:
            solver = disc.fallback()
            x0 = self._initial_guess(disc, q0, dq0)
            args: dict = {"x0": x0}
            name = "ipopt"
        else:
            solver = disc.fast
            name = "fatrop"
            if disc.last is not None:
                X, U = ocp.layout.unpack(np.array(disc.last["x"]))
                X[0] = np.concatenate([q0, dq0])
                args = {"x0": ocp.layout.pack(X, U), "lam_g0": disc.last["lam_g"]}
            else:
                args = {"x0": self._initial_guess(disc, q0, dq0)}
        try:
            result = solver(p=params, lbg=ocp.lbg, ubg=ocp.ubg, **args)
        except RuntimeError as exc:
            logger.warning("%s raised: %s", name, exc)
            return {}, 0, name, False
        stats = solver.stats()
        ok = bool(stats.get("success", False))
        iterations = int(stats.get("iter_count", 0) or 0)
        solution = {
            "x": np.array(result["x"]).reshape(-1),
            "lam_g": np.array(result["lam_g"]).reshape(-1),
        }
        return solution, iterations, name, ok

    def _plan_from_solution(
        self,
        disc: _Discretisation,
        solution: dict,
        request: PlanRequest,
        started: float,
        base: dict,
        iterations: int,
        solver_name: str,
        status: PlanStatus,
    ) -> Plan:
        ocp = disc.ocp
        settings = ocp.settings
        X, A = ocp.layout.unpack(solution["x"])
        nq = self.model.nq
        h = settings.period_s
        R, N = settings.n_throw, settings.n_frames
        # 1 ms samples of the planned motion (exact quadratics per frame) and their RNEA torques
        steps = int(round(h / 1e-3))
        loaded, free = self._loaded, self.model.pin_model
        data_loaded, data_free = loaded.createData(), free.createData()
        t_s, q_s, dq_s, ddq_s, tau_s = [], [], [], [], []
        for k in range(N):
            q0, dq0, a = X[k, :nq], X[k, nq:], A[k]
            pm, data = (loaded, data_loaded) if k < R else (free, data_free)
            for j in range(steps):
                s = j * 1e-3
                q = q0 + s * dq0 + 0.5 * s * s * a
                dq = dq0 + s * a
                t_s.append(k * h + s)
                q_s.append(q)
                dq_s.append(dq)
                ddq_s.append(a)
                tau_s.append(pin.rnea(pm, data, q, dq, a))
        q_end, dq_end = X[N, :nq], np.zeros(nq)
        t_s.append(N * h)
        q_s.append(q_end)
        dq_s.append(dq_end)
        ddq_s.append(np.zeros(nq))
        tau_s.append(pin.rnea(free, data_free, q_end, dq_end, np.zeros(nq)))
        # frames: setpoints at mid-frame, feed-forward = the frame's mean torque (Simpson)
        kp = np.resize(np.asarray(self.config.kp_nm_rad, dtype=float), nq)
        kd = np.resize(np.asarray(self.config.kd_nm_s_rad, dtype=float), nq)
        f_q, f_dq, f_tau = [], [], []
        for k in range(N):
            q0, dq0, a = X[k, :nq], X[k, nq:], A[k]
            pm, data = (loaded, data_loaded) if k < R else (free, data_free)
            taus = [
                pin.rnea(pm, data, q0 + s * dq0 + 0.5 * s * s * a, dq0 + s * a, a)
                for s in (0.0, h / 2, h)
            ]
            f_tau.append((taus[0] + 4 * taus[1] + taus[2]) / 6)
            f_q.append(q0 + h / 2 * dq0 + h * h / 8 * a)
            f_dq.append(dq0 + h / 2 * a)
        f_q.append(q_end)
        f_dq.append(np.zeros(nq))
        f_tau.append(pin.rnea(free, data_free, q_end, np.zeros(nq), np.zeros(nq)))
        frames = Frames(
            period_s=h,
            t_s=np.arange(N + 1) * h,
            q_rad=np.array(f_q),
            dq_rad_s=np.array(f_dq),
            tau_ff_nm=np.array(f_tau),
            kp_nm_rad=kp,
            kd_nm_s_rad=kd,
            release_index=R,
        )
        q_r, dq_r = X[R, :nq], X[R, nq:]
        p_ball, v_ball, _ = self.model.ball_state(q_r, dq_r)
        release = Release(
            t_s=R * h, q_rad=q_r, dq_rad_s=dq_r, ball_position_m=p_ball, ball_velocity_mps=v_ball
        )
        return Plan(
            status=status,
            message=f"{solver_name}: {iterations} iterations, release at {R * h:.2f} s",
            solve_time_ms=_ms(started),
            t_s=np.array(t_s),
            q_rad=np.array(q_s),
            dq_rad_s=np.array(dq_s),
            ddq_rad_s2=np.array(ddq_s),
            tau_nm=np.array(tau_s),
            release=release,
            frames=frames,
            max_speed_mps=self.max_speed_mps(request.azimuth_deg, request.elevation_deg),
            solver=solver_name,
            iterations=iterations,
            **base,
        )


def _ms(started: float) -> float:
    return (time.perf_counter() - started) * 1e3
