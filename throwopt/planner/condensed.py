"""The fast path's problem: the throw OCP condensed onto the frame accelerations, in a reduced
space around a warm start.

The problem is the one of :mod:`throwopt.planner.ocp` (same constraints, same cost, same
discretisation, same margins); only its unknowns differ. It is solved by the Gauss-Newton SQP of
:mod:`throwopt.planner.sqp`.

**Condensed.** With a constant joint acceleration ``a_k`` per 10 ms frame the motion is exact
quadratics, so every node state is *linear* in the accelerations::

    dq_k = dq_0 + h sum_{j<k} a_j
    q_k  = q_0 + k h dq_0 + h^2 sum_{j<k} (k - j - 1/2) a_j

and so is the state at any point ``s`` inside a frame. The dynamics constraints disappear; joint
position/velocity bounds and the rest at the end are linear; the nonlinear constraints (torques
by RNEA at the start, middle and end of every frame, the pocket's hold, the release conditions)
are functions of the state at those ``3 N`` points. One *point function*
(``[tau_loaded, tau_free, v_ball, n_pocket, a_ball]`` and its Jacobian wrt ``(q, dq, ddq)``,
generated C: :mod:`throwopt.compiled`) evaluates them all in one call.

**Reduced space.** The step is sought as ``a = a_warm + B theta``: ``B`` holds piecewise-linear
"hat" functions of the frame index, per joint (knots every ``throw_knot_frames`` frames before the
release and every ``brake_knot_frames`` after it, with the release itself a break, so the push
and the brake stay independent). Around a good warm start (the precomputed table of optimal throws
of :mod:`throwopt.planner.warmstart`, or the last plan) the correction is smooth, so about 60
unknowns instead of ``N nq`` = 200 suffice, and each QP is small and dense.

**Compiled.** With a C compiler the evaluation and the Jacobians' chain rule run in
:mod:`throwopt.planner.kernel` (the numpy code here is their reference, and runs without one).

Every constraint row is measured in its own scale: torques as fractions of their limit, ball
velocity in m/s, the normal's components, pocket accelerations in g, positions over their
half-range, velocities over their limit.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from throwopt.compiled import BufferedFunction, CompiledFunction, compile_function
from throwopt.planner.clock import WorkClock
from throwopt.planner.kernel import ProblemKernel, load_problem_kernel
from throwopt.planner.ocp import OcpSettings, direction_basis
from throwopt.planner.pointparts import compiled_point_parts, point_outputs
from throwopt.robot.config import GRAVITY_MPS2
from throwopt.robot.model import RobotModel
from throwopt.robot.symbolic import SymbolicModel

__all__ = [
    "CondensedProblem",
    "ball_lift_function",
    "hat_basis",
    "point_function",
    "point_value_function",
    "rnea_pair_function",
    "rnea_split_functions",
]


def point_function(model: RobotModel, name: str = "throwopt_point") -> ca.Function:
    """``f(z) -> (y, dy/dz)`` with ``z = [q; dq; ddq]`` and
    ``y = [tau_loaded; tau_free; v_ball; n_pocket; a_ball]`` (base frame; the classical
    acceleration of the ball's centre; ``tau_loaded`` with the ball's mass)."""
    z, outputs = point_outputs(model)
    y = ca.vertcat(*outputs)
    return ca.Function(
        name, [z], [ca.densify(y), ca.densify(ca.jacobian(y, z))], ["z"], ["y", "dy_dz"]
    )


def point_value_function(point: ca.Function, name: str = "throwopt_point_value") -> ca.Function:
    """``f(z) -> y``: the outputs of ``point`` (:func:`point_function`, an SX function) without
    their Jacobian (the evaluations of a line search need no Jacobian)."""
    z = ca.SX.sym("z", point.size1_in(0))
    return ca.Function(name, [z], [point(z)[0]], ["z"], ["y"])


def rnea_split_functions(pair: ca.Function) -> tuple[ca.Function, ca.Function]:
    """``z -> tau with the ball`` and ``z -> tau without``: the halves of ``pair``
    (:func:`rnea_pair_function`, an SX function), each computing only its own RNEA."""
    z = ca.SX.sym("z", pair.size1_in(0))
    nq = pair.size1_in(0) // 3
    tau = pair(z)
    return (
        ca.Function(f"{pair.name()}_loaded", [z], [tau[:nq]], ["z"], ["tau"]),
        ca.Function(f"{pair.name()}_free", [z], [tau[nq:]], ["z"], ["tau"]),
    )


def ball_lift_function(model: RobotModel, name: str = "throwopt_ball_lift") -> ca.Function:
    """``(q, tau, [p_R; v_R]) -> s``: how far the ball, released at ``p_R`` with ``v_R`` (base
    frame) and ``tau`` seconds in free flight, is off the pocket at ``q`` along the pocket's
    normal [m] (the release check's, :meth:`~throwopt.planner.samples.PlanSampler.release_problem`)."""
    q = ca.SX.sym("q", model.nq)
    tau = ca.SX.sym("tau")
    released = ca.SX.sym("released", 6)
    R, p = SymbolicModel(model.pin_model).frame_placement(q, model.ball_frame_id)
    n = R @ ca.DM(model.arm.pocket_normal_local)
    ball = released[:3] + released[3:] * tau
    ball[2] -= 0.5 * GRAVITY_MPS2 * tau * tau
    lift = ca.dot(ball - p, n)
    return ca.Function(name, [q, tau, released], [lift], ["q", "tau", "released"], ["lift"])


def rnea_pair_function(model: RobotModel, name: str = "throwopt_rnea_pair") -> ca.Function:
    """``z = [q; dq; ddq] -> [tau with the ball; tau without]`` (the 1 ms samples' torques)."""
    nq = model.nq
    z = ca.SX.sym("z", 3 * nq)
    q, dq, ddq = z[:nq], z[nq : 2 * nq], z[2 * nq :]
    loaded = SymbolicModel(model.loaded_model()).rnea(q, dq, ddq)
    free = SymbolicModel(model.pin_model).rnea(q, dq, ddq)
    return ca.Function(name, [z], [ca.vertcat(loaded, free)], ["z"], ["tau"])


def hat_basis(
    n_frames: int,
    release: int,
    throw_knot_frames: int,
    brake_knot_frames: int,
    start_knot_frames: int = 0,
) -> np.ndarray:
    """``(n_frames, n_basis)`` piecewise-linear hat functions of the frame index, one family on
    frames ``[0, release)`` and one on ``[release, n_frames)`` (zero outside their segment).

    The first ``start_knot_frames`` frames get a knot each (then every ``throw_knot_frames``):
    from a fast start the first frames' accelerations must be free on their own."""
    columns = []
    for first, last, spacing in (
        (0, release - 1, throw_knot_frames),
        (release, n_frames - 1, brake_knot_frames),
    ):
        if last < first:
            continue
        lead = min(start_knot_frames, last - first) if first == 0 else 0
        rest_first = first + lead
        count = (
            max(2, int(math.ceil((last - rest_first) / spacing)) + 1) if last > rest_first else 1
        )
        knots = np.concatenate(
            [np.arange(first, rest_first, dtype=float), np.linspace(rest_first, last, count)]
        )
        frames = np.arange(n_frames, dtype=float)
        inside = (frames >= first) & (frames <= last)
        for i, knot in enumerate(knots):
            left = knots[i - 1] if i > 0 else None
            right = knots[i + 1] if i + 1 < len(knots) else None
            col = np.zeros(n_frames)
            for j in np.nonzero(inside)[0]:
                f = frames[j]
                if f <= knot:
                    col[j] = 1.0 if left is None else max(0.0, (f - left) / (knot - left))
                else:
                    col[j] = 1.0 if right is None else max(0.0, (right - f) / (right - knot))
            columns.append(col)
    return np.stack(columns, axis=1)


class CondensedProblem:
    """The condensed throw problem for one discretisation: the cost residuals and every
    constraint row as functions of the frame accelerations, and their Jacobians wrt the
    reduced unknowns ``theta`` (the hat amplitudes of :attr:`basis`).

    Built once per ``(model, settings)``. While a solve runs, ``_work`` (a
    :class:`~throwopt.planner.clock.WorkClock`, else ``None``) is charged each evaluation.
    """

    def __init__(
        self,
        model: RobotModel,
        settings: OcpSettings,
        point: CompiledFunction | None,
        *,
        throw_knot_frames: int,
        brake_knot_frames: int,
        start_knot_frames: int,
        compiled_kernel: bool = True,
        point_value: CompiledFunction | None = None,
    ):
        self.model = model
        self.settings = settings
        nq = self.nq = model.nq
        N, R = self.N, self.R = settings.n_frames, settings.n_throw
        h = self.h = settings.period_s
        if not (1 <= R < N):
            raise ValueError(f"n_throw={R} must be in [1, {N - 1}]")
        if point is None:
            symbolic = point_function(model)
            point = compile_function(symbolic)
            if point_value is None and compiled_kernel and point.compiled:
                point_value = compile_function(point_value_function(symbolic))
        self.compiled = point.compiled
        self._point = BufferedFunction(point.function.map(3 * N))
        P = 3 * N
        self.point_frame = np.repeat(np.arange(N), 3)
        self.point_offset = np.tile(np.array([0.0, h / 2, h]), N)
        Cq, Cv = np.zeros((P, N)), np.zeros((P, N))
        for p in range(P):
            k, s = self.point_frame[p], self.point_offset[p]
            j = np.arange(k)
            Cq[p, :k] = h * h * (k - j - 0.5) + s * h
            Cv[p, :k] = h
            Cq[p, k] = s * s / 2
            Cv[p, k] = s
        E = np.zeros((P, N))
        E[np.arange(P), self.point_frame] = 1.0
        Nq, Nv = np.zeros((N + 1, N)), np.zeros((N + 1, N))
        for k in range(N + 1):
            j = np.arange(k)
            Nq[k, :k] = h * h * (k - j - 0.5)
            Nv[k, :k] = h
        # the carried frames' points where the pull-away is bounded (OcpSettings.hold_every_point):
        # every point up to the last carried frame's middle, or each carried frame's start but
        # the last's
        self.hold_points = (
            np.arange(3 * R - 1) if settings.hold_every_point else 3 * np.arange(R - 1)
        )
        self.basis = hat_basis(N, R, throw_knot_frames, brake_knot_frames, start_knot_frames)
        nb = self.basis.shape[1]
        self.n_unknowns = nb * nq
        # point states and node states as linear functions of theta (nb, nq), per joint
        self._Gq, self._Gv, self._Ga = Cq @ self.basis, Cv @ self.basis, E @ self.basis
        self._Lq, self._Lv = Nq @ self.basis, Nv @ self.basis
        self.tau_limit = np.asarray(model.max_tau_nm) * settings.tau_margin
        self.dq_limit = np.asarray(model.max_dq_rad_s) * settings.dq_margin
        self.q_lo = np.asarray(model.min_q_rad) + settings.q_margin_rad
        self.q_hi = np.asarray(model.max_q_rad) - settings.q_margin_rad
        self._q_mid = (self.q_hi + self.q_lo) / 2
        self._q_half = (self.q_hi - self.q_lo) / 2
        self._gravity = np.array([0.0, 0.0, -GRAVITY_MPS2])
        w = settings.weights
        self._effort_scale = math.sqrt(w.effort * h) / np.asarray(model.max_tau_nm)
        vel_w = np.where(np.arange(N + 1) < R, w.throw_velocity, w.brake_velocity)
        self._vel_scale = np.sqrt(vel_w * h)[:, None] / np.asarray(model.max_dq_rad_s)[None, :]
        self._vel_scale[0] = 0.0  # fixed start
        self._vel_scale[N] = 0.0  # at rest by constraint
        self._work: WorkClock | None = None  # the solve's work clock, while it runs
        # constant parts of the Jacobians
        self._G = np.stack([self._Gq, self._Gv, self._Ga], axis=1)  # (P, 3, nb)
        eye = np.eye(nq)
        J_q = (self._Lq[1:, None, :, None] * eye[None, :, None, :]).reshape(N * nq, nb * nq)
        J_q = J_q / np.tile(self._q_half, N)[:, None]
        Jv_all = self._Lv[:, None, :, None] * eye[None, :, None, :]  # (N+1, nq, nb, nq)
        J_dq = Jv_all[1:N].reshape((N - 1) * nq, nb * nq) / np.tile(self.dq_limit, N - 1)[:, None]
        J_rest = Jv_all[N].reshape(nq, nb * nq) / self.dq_limit[:, None]
        self._C_linear = np.vstack([J_q, J_dq, J_rest])
        self._Jr_vel = (Jv_all * self._vel_scale[:, :, None, None]).reshape((N + 1) * nq, nb * nq)
        self._tau_lim_rows = np.tile(self.tau_limit, P)[:, None]
        self._mid_rows = (np.arange(N)[:, None] * 3 * nq + nq + np.arange(nq)[None, :]).reshape(-1)
        self._effort_rows = np.tile(self._effort_scale, N)[:, None]
        self._n_tau_residuals = N * nq
        self._lo, self._hi = self._bounds()
        self._equality = self._lo == self._hi  # the rows held at one value
        self._equality.flags.writeable = False
        self._s2 = self.point_offset * self.point_offset / 2
        self._frame: tuple[bytes, np.ndarray] | None = None
        self._kernel = self._problem_kernel(point, point_value) if compiled_kernel else None

    def _problem_kernel(
        self, point: CompiledFunction, point_value: CompiledFunction | None
    ) -> ProblemKernel | None:
        """The compiled evaluation and chain rule for this discretisation (``None`` without a
        compiler, or when the point function runs in CasADi's VM: the numpy code then runs).
        With ``point_value`` (:func:`point_value_function`, compiled) an evaluation without
        Jacobians skips them."""
        dll = load_problem_kernel()
        if dll is None or not point.compiled or point.library is None:
            return None
        value = None
        if point_value is not None and point_value.compiled and point_value.library is not None:
            value = (point_value.library, point_value.function.name())
        found = compiled_point_parts(self.model)
        parts = (
            None
            if found is None
            else tuple(
                (f.library, f.function.name())
                for f in (found.carried, found.carried_value, found.braking, found.braking_value)
                if f.library is not None
            )
        )
        return ProblemKernel(
            dll,
            self,
            point.library,
            point.function.name(),
            point.function.size1_out(0),
            value,
            parts,
        )

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The scaled bounds of every constraint row, in the order of :meth:`evaluate`'s ``c``
        (they depend on the discretisation only); read-only."""
        nq, N, P, st, g0 = self.nq, self.N, 3 * self.N, self.settings, GRAVITY_MPS2
        n_hold, inf = len(self.hold_points), np.inf
        lows = [
            np.full(P * nq, -1.0),
            np.full(n_hold, -st.hold_max_mps2 / g0),
            np.array([st.push_min_mps2 / g0]),
            np.zeros(3),
            np.array([0.0, 0.0, 0.5]),
            np.array([-inf]),
            np.full(N * nq, -1.0),
            np.full((N - 1) * nq, -1.0),
            np.zeros(nq),
        ]
        highs = [
            np.full(P * nq, 1.0),
            np.full(n_hold, inf),
            np.array([inf]),
            np.zeros(3),
            np.array([0.0, 0.0, inf]),
            np.array([-st.separation_min_mps2 / g0]),
            np.full(N * nq, 1.0),
            np.full((N - 1) * nq, 1.0),
            np.zeros(nq),
        ]
        lo, hi = np.concatenate(lows), np.concatenate(highs)
        lo.flags.writeable = hi.flags.writeable = False
        return lo, hi

    def _new_jacobian(self) -> np.ndarray:
        """A new constraint Jacobian, its constant rows (the node positions and velocities)
        already in place."""
        C = np.empty((self._lo.size, self.n_unknowns))
        C[-self._C_linear.shape[0] :] = self._C_linear
        return C

    def jacobian_buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """New arrays for an evaluation's Jacobians ``(C, Jr)`` (:meth:`add_jacobians`'s
        ``into``), their constant rows already in place: a solver that keeps a few and
        fills them in turn spares allocating and copying them per evaluation."""
        Jr = np.empty((self._n_tau_residuals + self._Jr_vel.shape[0], self.n_unknowns))
        Jr[self._n_tau_residuals :] = self._Jr_vel
        return self._new_jacobian(), Jr

    def _release_frame(self, v_target: np.ndarray) -> np.ndarray:
        """``[e1; e2; d]`` as rows: two unit vectors across ``v_target``
        (:func:`~throwopt.planner.ocp.direction_basis`, ``e1`` horizontal) and ``d`` along it;
        kept for the last ``v_target`` (read-only)."""
        key = v_target.tobytes()
        if self._frame is None or self._frame[0] != key:
            d = v_target / np.linalg.norm(v_target)
            frame = np.stack([*direction_basis(v_target), d])
            frame.flags.writeable = False
            self._frame = (key, frame)
        return self._frame[1]

    # ------------------------------------------------------------------ evaluation
    def rollout(self, a: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """Node states ``(N + 1, 2 nq)`` from the start state and the frame accelerations."""
        nq, h = self.nq, self.h
        dq = np.vstack([x0[nq:], x0[nq:] + h * np.cumsum(a, axis=0)])
        q = np.empty_like(dq)
        q[0] = x0[:nq]
        q[1:] = x0[:nq] + np.cumsum(h * dq[:-1] + h * h / 2 * a, axis=0)
        return np.hstack([q, dq])

    def evaluate(
        self,
        a: np.ndarray,
        x0: np.ndarray,
        v_target: np.ndarray,
        *,
        jacobians: bool = True,
        into: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> dict:
        """Cost residuals and every constraint row (value, scaled bounds), and optionally their
        Jacobians wrt the unknowns ``theta`` (flattened ``(nb, nq)``; written into ``into``
        when given, see :meth:`add_jacobians`)."""
        if self._work is not None:
            self._work.charge(self._work.costs.evaluate_s)
        if self._kernel is not None:
            return self._evaluate_compiled(a, x0, v_target, jacobians, into)
        nq, N, R = self.nq, self.N, self.R
        X = self.rollout(a, x0)
        P = 3 * N
        s = self.point_offset[:, None]
        Px = np.repeat(X[:-1], 3, axis=0)  # each frame's start state at its three points
        Pq, Pv = Px[:, :nq], Px[:, nq:]
        Pa = np.repeat(a, 3, axis=0)
        z = np.empty((P, 3 * nq))
        z[:, :nq] = Pq + s * Pv + self._s2[:, None] * Pa
        z[:, nq : 2 * nq] = Pv + s * Pa
        z[:, 2 * nq :] = Pa
        y_raw, jac_raw = self._point.raw(z)  # column-major: y_raw.reshape(P, ny) is y
        y = y_raw.reshape(P, -1)
        tau = np.concatenate([y[: 3 * R, :nq], y[3 * R :, nq : 2 * nq]])
        iv, in_, ia = 2 * nq, 2 * nq + 3, 2 * nq + 6
        frame = self._release_frame(v_target)
        e1, e2, d = frame
        acc_rel = y[:, ia : ia + 3] - self._gravity
        normal = y[:, in_ : in_ + 3]
        g0 = GRAVITY_MPS2
        hold_pts = self.hold_points
        push_pt, rel_pt = 3 * (R - 1) + 2, 3 * R
        c = np.empty(self._lo.size)
        n_tau, n_hold = P * nq, len(hold_pts)
        c[:n_tau] = (tau / self.tau_limit).reshape(-1)
        i = n_tau + n_hold
        c[n_tau:i] = np.einsum("pi,pi->p", acc_rel[hold_pts], normal[hold_pts]) / g0
        c[i] = acc_rel[push_pt] @ d / g0
        c[i + 1 : i + 4] = y[rel_pt, iv : iv + 3] - v_target
        n_rel = normal[rel_pt]
        c[i + 4], c[i + 5], c[i + 6] = n_rel @ e1, n_rel @ e2, n_rel @ d
        c[i + 7] = acc_rel[rel_pt] @ d / g0
        i += 8
        c[i : i + N * nq] = ((X[1:, :nq] - self._q_mid) / self._q_half).reshape(-1)
        i += N * nq
        c[i : i + (N - 1) * nq] = (X[1:N, nq:] / self.dq_limit).reshape(-1)
        c[i + (N - 1) * nq :] = X[N, nq:] / self.dq_limit
        r = np.empty(self._n_tau_residuals + (N + 1) * nq)
        r[: self._n_tau_residuals] = (tau[1::3] * self._effort_scale).reshape(-1)
        r[self._n_tau_residuals :] = (X[:, nq:] * self._vel_scale).reshape(-1)
        out = {
            "X": X,
            "c": c,
            "lo": self._lo,
            "hi": self._hi,
            "r": r,
            "cost": float(r @ r),
        }
        out["_point"] = (jac_raw, acc_rel, normal, frame, y)
        if jacobians:
            self.add_jacobians(out)
        return out

    def _evaluate_compiled(
        self,
        a: np.ndarray,
        x0: np.ndarray,
        v_target: np.ndarray,
        jacobians: bool,
        into: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> dict:
        """:meth:`evaluate` by the compiled kernel (the same rows, to rounding)."""
        kernel = self._kernel
        if kernel is None:
            raise RuntimeError("no compiled kernel: evaluate() runs the numpy code")
        frame = self._release_frame(v_target)
        X, c, r, y, jac_raw, measures = kernel.evaluate(a, x0, v_target, frame, jacobians=jacobians)
        out = {
            "X": X,
            "c": c,
            "lo": self._lo,
            "hi": self._hi,
            "r": r,
            "cost": float(r @ r),
            # violation() and _l1() of these rows, summed in C
            "violation": float(measures[0]),
            "l1": float(measures[1]),
            "_point": (jac_raw, None, None, frame, y),
            # without the point Jacobians (skipped): what add_jacobians evaluates them at
            "_at": (a, x0, v_target),
        }
        if jacobians:
            self.add_jacobians(out, into)
        return out

    def add_jacobians(self, out: dict, into: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
        """Add the Jacobians ``C`` (constraint rows) and ``Jr`` (residuals) wrt the unknowns to
        an evaluation (from the point function's Jacobians it already holds). With the compiled
        kernel they are written into ``into`` when given (arrays of :meth:`jacobian_buffers`,
        which the evaluation then holds: the caller must not fill them again while it uses the
        evaluation's Jacobians), else into new arrays."""
        if "C" in out:
            return out
        if self._work is not None:
            self._work.charge(self._work.costs.jacobians_s)
        jac_raw, acc_rel, normal, frame, y = out["_point"]
        if self._kernel is not None:
            if jac_raw is None:
                # evaluated without them (a line search's trial): the point function once more
                a_at, x0_at, v_at = out["_at"]
                _, _, _, y, jac_raw, _ = self._kernel.evaluate(a_at, x0_at, v_at, frame)
                out["_point"] = (jac_raw, None, None, frame, y)
            C, Jr = self.jacobian_buffers() if into is None else into
            self._kernel.jacobian(y, jac_raw, frame, C, Jr[: self._n_tau_residuals], checked=False)
            out["C"], out["Jr"] = C, Jr
            return out
        d = frame[2]
        nq, N, R = self.nq, self.N, self.R
        P = 3 * N
        ny = jac_raw.size // (P * 3 * nq)
        iv, in_, ia = 2 * nq, 2 * nq + 3, 2 * nq + 6
        g0 = GRAVITY_MPS2
        hold_pts = self.hold_points
        push_pt, rel_pt = 3 * (R - 1) + 2, 3 * R
        nb = self.basis.shape[1]
        # the (ny, P 3nq) Jacobian's column-major data: column 3nq p + j holds d y / d z_j at
        # point p
        jac = jac_raw.reshape(P, 3 * nq, ny).transpose(0, 2, 1)  # (P, ny, 3nq)
        G = self._G

        def chain(pts: np.ndarray, jz: np.ndarray) -> np.ndarray:
            # d(rows)/d(theta[b, j]) = sum_m jz[p, i, m, j] G[p, m, b], m over (q, dq, ddq)
            m_rows = jz.shape[1]
            J = jz.reshape(len(pts), m_rows, 3, nq).transpose(0, 1, 3, 2)  # (p, i, j, m)
            out_ = J.reshape(len(pts), m_rows * nq, 3) @ G[pts]  # (p, i*j, nb)
            out_ = out_.reshape(len(pts), m_rows, nq, nb).transpose(0, 1, 3, 2)
            return out_.reshape(len(pts) * m_rows, nb * nq)

        split = 3 * R  # points before it carry the ball
        jtau = np.concatenate([jac[:split, :nq], jac[split:, nq : 2 * nq]])
        J_tau = chain(np.arange(P), jtau)  # (P nq, nb nq) in N m
        jn = jac[:, in_ : in_ + 3]
        jacc = jac[:, ia : ia + 3]
        jhold = np.einsum("pi,pij->pj", normal[hold_pts], jacc[hold_pts]) + np.einsum(
            "pi,pij->pj", acc_rel[hold_pts], jn[hold_pts]
        )
        # the release point's rows: ball velocity (3), the normal across and along the target
        # direction (3), the separation (1); the push point's one row
        j_rel = np.empty((7, 3 * nq))
        j_rel[:3] = jac[rel_pt, iv : iv + 3]
        j_rel[3:6] = frame @ jn[rel_pt]
        j_rel[6] = d @ jacc[rel_pt] / g0
        C = self._new_jacobian()
        n_tau, n_hold = P * nq, len(hold_pts)
        np.divide(J_tau, self._tau_lim_rows, out=C[:n_tau])
        i = n_tau + n_hold
        C[n_tau:i] = chain(hold_pts, jhold[:, None, :])
        C[n_tau:i] /= g0
        C[i] = chain(np.array([push_pt]), (d @ jacc[push_pt])[None, None, :])
        C[i] /= g0
        C[i + 1 : i + 8] = chain(np.array([rel_pt]), j_rel[None])
        out["C"] = C
        Jr_tau = J_tau[self._mid_rows] * self._effort_rows
        out["Jr"] = np.vstack([Jr_tau, self._Jr_vel])
        return out

    @staticmethod
    def violation(ev: dict) -> float:
        """Largest scaled violation of any constraint row (the compiled kernel's, computed with
        the rows, when it made ``ev``)."""
        if "violation" in ev:
            return ev["violation"]
        c, lo, hi = ev["c"], ev["lo"], ev["hi"]
        return float(max(np.max(lo - c, initial=0.0), np.max(c - hi, initial=0.0)))

    @staticmethod
    def _l1(ev: dict) -> float:
        """The rows' scaled violations summed (the compiled kernel's, when it made ``ev``)."""
        if "l1" in ev:
            return ev["l1"]
        c, lo, hi = ev["c"], ev["lo"], ev["hi"]
        return float(np.sum(np.maximum(lo - c, 0.0)) + np.sum(np.maximum(c - hi, 0.0)))
