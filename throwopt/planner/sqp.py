"""The fast path: the throw OCP condensed onto the frame accelerations, solved by Gauss-Newton SQP
in a reduced space around a warm start.

The problem is the one of :mod:`throwopt.planner.ocp` (same constraints, same cost, same
discretisation, same margins); only the way it is solved differs.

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

**Gauss-Newton SQP.** The cost is a sum of squares (mid-frame torques over their limits,
velocities over theirs), so its Gauss-Newton Hessian ``2 J^T J`` is positive semi-definite with no
second derivatives. Each iteration linearises the constraints, keeps the rows that can become
active (within ``working_margin`` of a bound, plus every equality; rows a step violates are added
and the QP solved again), solves one dense convex QP (qpOASES, in the CasADi wheel) and takes a
backtracking line search on an l1 merit function.

It stops when every constraint holds within ``feasibility_tol`` (each row in its own scale:
torques as fractions of their limit, ball velocity in m/s, the normal's components, pocket
accelerations in g, positions over their half-range, velocities over their limit) and the QP step
would improve the cost by less than ``optimality_tol`` of it. The result is then checked sample by
sample like every other plan; the planner falls back to IPOPT when this path fails.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from throwopt.compiled import BufferedFunction, CompiledFunction, compile_function
from throwopt.planner.ocp import OcpSettings, direction_basis
from throwopt.robot.config import GRAVITY_MPS2
from throwopt.robot.model import RobotModel
from throwopt.robot.symbolic import SymbolicModel

logger = logging.getLogger(__name__)

__all__ = [
    "CondensedThrow",
    "SqpOptions",
    "SqpResult",
    "hat_basis",
    "point_function",
    "rnea_pair_function",
]


def point_function(model: RobotModel, name: str = "throwopt_point") -> ca.Function:
    """``f(z) -> (y, dy/dz)`` with ``z = [q; dq; ddq]`` and
    ``y = [tau_loaded; tau_free; v_ball; n_pocket; a_ball]`` (base frame; the classical
    acceleration of the ball's centre; ``tau_loaded`` with the ball's mass)."""
    nq = model.nq
    z = ca.SX.sym("z", 3 * nq)
    q, dq, ddq = z[:nq], z[nq : 2 * nq], z[2 * nq :]
    loaded = SymbolicModel(model.loaded_model())
    free = SymbolicModel(model.pin_model)
    R, _ = free.frame_placement(q, model.ball_frame_id)
    v, _ = free.frame_velocity(q, dq, model.ball_frame_id)
    acc = free.frame_classical_acceleration(q, dq, ddq, model.ball_frame_id)
    n = R @ ca.DM(model.arm.pocket_normal_local)
    y = ca.vertcat(loaded.rnea(q, dq, ddq), free.rnea(q, dq, ddq), v, n, acc)
    return ca.Function(
        name, [z], [ca.densify(y), ca.densify(ca.jacobian(y, z))], ["z"], ["y", "dy_dz"]
    )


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


@dataclass(frozen=True, slots=True)
class SqpOptions:
    """Iteration control of the reduced Gauss-Newton SQP.

    Attributes:
        max_iterations: SQP iterations before giving up.
        max_optimising_iterations: Iterations that may still trade cost for feasibility; from
            then on only projection steps (the cost of the warm start's neighbourhood is kept:
            measured within a few per cent of the full-space optimum, ``tests/test_sqp.py``).
        project_first_above: A warm start violating some row by more than this (scaled) gets
            projection steps only: it is made feasible first, its cost left as it is.
        feasibility_tol: Largest constraint violation accepted, in each row's own scale.
        acceptable_tol: When the iterations stop before ``feasibility_tol`` (the deadline, the
            iteration limit, a failed line search), a violation up to this still counts as
            converged: 1e-3 is 0.1 % of a torque limit (the plan keeps ``tau_margin`` = 3 %),
            1 mm/s of release velocity, 0.001 g of pull-away. The planner's check of every 1 ms
            sample against the real limits follows either way.
        optimality_tol: Stop when the QP step would improve the cost by less than this fraction.
        working_margin: Inequality rows within this (scaled) distance of a bound enter the QP.
        regularisation: Added to the Gauss-Newton Hessian's diagonal (scaled unknowns).
        accel_scale_rad_s2: Scale of the unknowns (hat amplitudes) in the QP.
        throw_knot_frames, brake_knot_frames: Knot spacing of the hat basis [frames].
        start_knot_frames: The first frames that get a knot each (``hat_basis``).
        recover_shares: When the linearised constraints have no step that removes every
            violation, the QP is solved again asking each violated row to recover only this
            share of its violation, tried in order (largest first).
    """

    max_iterations: int = 10
    max_optimising_iterations: int = 2
    project_first_above: float = float("inf")
    feasibility_tol: float = 1e-5
    acceptable_tol: float = 1e-3
    optimality_tol: float = 2e-2
    working_margin: float = 0.35
    regularisation: float = 1e-6
    accel_scale_rad_s2: float = 100.0
    throw_knot_frames: int = 3
    brake_knot_frames: int = 5
    start_knot_frames: int = 2
    recover_shares: tuple[float, ...] = (0.5, 0.2, 0.05)


@dataclass(frozen=True, slots=True)
class SqpResult:
    """What one solve produced.

    Attributes:
        accelerations: ``(N, nq)`` frame accelerations [rad/s^2].
        states: ``(N + 1, 2 nq)`` node states ``(q, dq)``.
        success: Converged within tolerances.
        iterations: SQP iterations taken.
        violation: Largest scaled constraint violation at the end.
        cost: Cost at the end.
        message: Why it stopped.
    """

    accelerations: np.ndarray
    states: np.ndarray
    success: bool
    iterations: int
    violation: float
    cost: float
    message: str


@dataclass(frozen=True, slots=True)
class WorkCosts:
    """What each step of a solve costs on a :class:`WorkClock` [s].

    The defaults are a least-squares fit of the solving thread's CPU time on this project's
    2-core VM (``docs/planner.md``, "Whose clock the deadline counts"): 270 solves of 90 logged
    mid-throw requests, median 6.3 ms, the fit within 0.4 ms at the median and 1.1 ms at the
    p90.

    Attributes:
        evaluate_s: One evaluation of the cost and every constraint row.
        jacobians_s: Their Jacobians.
        qp_s, qp_row_s: One dense QP: a fixed part and a part per (padded) row.
        check_s: The planner's check of a trajectory on its 1 ms samples.
        solve_s: The rest of one request (validation, warm start, the plan's assembly).
    """

    evaluate_s: float = 0.42e-3
    jacobians_s: float = 0.27e-3
    qp_s: float = 0.30e-3
    qp_row_s: float = 1.7e-6
    check_s: float = 0.44e-3
    solve_s: float = 0.44e-3


class WorkClock:
    """A clock that only advances by the work charged to it (``WorkCosts``), for a solve
    budget that is the same on every machine and run (``PlannerConfig.budget_clock="work"``):
    the SQP charges each evaluation, Jacobian and QP as it does them. Call it for the time [s].
    """

    def __init__(self, costs: WorkCosts | None = None) -> None:
        self.costs = costs if costs is not None else WorkCosts()
        self._t_s = 0.0

    def __call__(self) -> float:
        return self._t_s

    def charge(self, seconds: float) -> None:
        """Advance by ``seconds`` [s] of work."""
        self._t_s += seconds


class CondensedThrow:
    """The condensed throw problem for one discretisation, and its SQP solver.

    Built once per ``(model, settings)``; :meth:`solve` is then called per request. Not
    thread-safe (it keeps QP solvers; the planner is one per worker).
    """

    def __init__(
        self,
        model: RobotModel,
        settings: OcpSettings,
        point: CompiledFunction | None = None,
        options: SqpOptions | None = None,
    ):
        self.model = model
        self.settings = settings
        self.options = opts = options or SqpOptions()
        nq = self.nq = model.nq
        N, R = self.N, self.R = settings.n_frames, settings.n_throw
        h = self.h = settings.period_s
        if not (1 <= R < N):
            raise ValueError(f"n_throw={R} must be in [1, {N - 1}]")
        point = point or compile_function(point_function(model))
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
        self.basis = hat_basis(
            N, R, opts.throw_knot_frames, opts.brake_knot_frames, opts.start_knot_frames
        )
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
        self._qps: dict[int, _DenseQp] = {}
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
        # the velocity residuals are linear: their part of the Gauss-Newton Hessian is constant
        Jv_s = self._Jr_vel * opts.accel_scale_rad_s2
        self._H_constant = 2.0 * Jv_s.T @ Jv_s + opts.regularisation * np.eye(nb * nq)
        self._n_tau_residuals = N * nq
        self._lo, self._hi = self._bounds()
        self._s2 = self.point_offset * self.point_offset / 2
        self._frame: tuple[bytes, np.ndarray] | None = None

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
        self, a: np.ndarray, x0: np.ndarray, v_target: np.ndarray, *, jacobians: bool = True
    ) -> dict:
        """Cost residuals and every constraint row (value, scaled bounds), and optionally their
        Jacobians wrt the unknowns ``theta`` (flattened ``(nb, nq)``)."""
        if self._work is not None:
            self._work.charge(self._work.costs.evaluate_s)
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
            "tau": tau,
        }
        out["_point"] = (jac_raw, acc_rel, normal, frame)
        if jacobians:
            self.add_jacobians(out)
        return out

    def add_jacobians(self, out: dict) -> dict:
        """Add the Jacobians ``C`` (constraint rows) and ``Jr`` (residuals) wrt the unknowns to
        an evaluation (from the point function's Jacobians it already holds)."""
        if "C" in out:
            return out
        if self._work is not None:
            self._work.charge(self._work.costs.jacobians_s)
        jac_raw, acc_rel, normal, frame = out["_point"]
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

    # ------------------------------------------------------------------ solving
    def prepare(self) -> None:
        """Create the QP solvers of every working-set size now (the first solve of each size
        would otherwise pay for it)."""
        total = self.N * self.nq * 4 + self.R + 8 + (2 * self.N - 1) * self.nq + self.nq
        cap = _QP_MIN_ROWS
        while True:
            self._qp_solver(cap)
            if cap >= total:
                break
            cap = _next_cap(cap)

    def _qp_solver(self, rows: int) -> _DenseQp:
        cap = _QP_MIN_ROWS
        while cap < rows:
            cap = _next_cap(cap)
        if cap not in self._qps:
            self._qps[cap] = _DenseQp(self.n_unknowns, cap)
        return self._qps[cap]

    def _solve_qp(
        self, H: np.ndarray, g: np.ndarray, C: np.ndarray, lba: np.ndarray, uba: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        qp = self._qp_solver(C.shape[0])
        if self._work is not None:
            costs = self._work.costs
            self._work.charge(costs.qp_s + costs.qp_row_s * qp.rows)
        return qp.solve(H, g, C, lba, uba)

    @staticmethod
    def violation(ev: dict) -> float:
        """Largest scaled violation of any constraint row."""
        c, lo, hi = ev["c"], ev["lo"], ev["hi"]
        return float(max(np.max(lo - c, initial=0.0), np.max(c - hi, initial=0.0)))

    @staticmethod
    def _l1(ev: dict) -> float:
        c, lo, hi = ev["c"], ev["lo"], ev["hi"]
        return float(np.sum(np.maximum(lo - c, 0.0)) + np.sum(np.maximum(c - hi, 0.0)))

    def solve(
        self,
        a_init: np.ndarray,
        x0: np.ndarray,
        v_target: np.ndarray,
        *,
        deadline_s: float | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> SqpResult:
        """Solve from the accelerations ``a_init`` ``(N, nq)`` for the start state ``x0``.

        Two phases: Gauss-Newton SQP steps (cost and linearised constraints, l1-merit line
        search) while a step still promises to improve the cost by more than
        ``optimality_tol``; then projection steps (the smallest step, in the Gauss-Newton
        metric, onto the linearised constraints: Newton's method on the constraints, which
        converges quadratically) until every row holds within ``feasibility_tol``. Finally
        the rest at the end, a linear equation, is made exact on the last frame.

        ``deadline_s`` is an instant of ``clock`` (default ``time.perf_counter``, the wall
        clock) after which it gives up; a :class:`WorkClock` is charged the solve's work.
        """
        self._work = clock if isinstance(clock, WorkClock) else None
        try:
            return self._solve(a_init, x0, v_target, deadline_s, clock)
        finally:
            self._work = None

    def _solve(
        self,
        a_init: np.ndarray,
        x0: np.ndarray,
        v_target: np.ndarray,
        deadline_s: float | None,
        clock: Callable[[], float],
    ) -> SqpResult:
        opts = self.options
        nq, nb = self.nq, self.basis.shape[1]
        scale = opts.accel_scale_rad_s2
        a = np.array(a_init, dtype=float).reshape(self.N, nq)
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        v_target = np.asarray(v_target, dtype=float).reshape(-1)
        ev = self.evaluate(a, x0, v_target)
        equality = ev["lo"] == ev["hi"]
        mu = 1.0
        level = 0  # the last share level that gave a step (see _share_ladder)
        # far from feasible (a warm start bent onto a very different start): restore first
        optimising = self.violation(ev) <= opts.project_first_above
        message = "iteration limit"
        iteration = 0
        for iteration in range(1, opts.max_iterations + 1):
            if _is_past(deadline_s, clock):
                message = "deadline"
                break
            C = ev["C"] * scale
            Jr = ev["Jr"] * scale
            Jt = Jr[: self._n_tau_residuals]
            H = 2.0 * Jt.T @ Jt + self._H_constant
            grad = 2.0 * Jr.T @ ev["r"] if optimising else np.zeros(self.n_unknowns)
            c, lo, hi = ev["c"], ev["lo"], ev["hi"]
            keep = equality | (np.minimum(c - lo, hi - c) < opts.working_margin)
            # the share of every violation the step must remove: all of it (level 0) unless the
            # linearisation cannot, then the largest of recover_shares it can (the zero step
            # keeps every row where it is, so a small share is always feasible), a step then
            # judged by the violation alone. An infeasible QP costs as much as a solved one, so
            # each iteration starts one level above the last one that worked.
            solved, level = self._share_ladder(
                H, grad, C, c, lo, hi, keep, max(level - 1, 0), deadline_s, clock
            )
            relaxed = solved is not None and level > 0
            if solved is None and _is_past(deadline_s, clock):
                message = "deadline"
                break
            if solved is None:
                # not even that: leave the violated inequality rows out of this QP (they stay in
                # the merit function) and let the others lead
                violated = ~equality & ((c < lo) | (c > hi))
                if violated.any():
                    solved = self._working_set_qp(
                        H,
                        grad,
                        C,
                        c,
                        np.where(violated, -np.inf, lo),
                        np.where(violated, np.inf, hi),
                        keep & ~violated,
                    )
            if solved is None:
                message = "QP failed"
                break
            step, lam = solved
            da = self.basis @ (step.reshape(nb, nq) * scale)
            viol = self._l1(ev)
            # else: a projection step, judged by the violation alone
            use_merit = optimising and not relaxed
            merit = slope = 0.0
            if use_merit:
                mu = max(mu, 1.1 * lam)
                predicted = float(grad @ step + 0.5 * step @ H @ step)
                merit = ev["cost"] + mu * viol
                slope = min(predicted - mu * viol, 0.0)
                small = -predicted <= opts.optimality_tol * max(ev["cost"], 1e-12)
                if small or iteration >= opts.max_optimising_iterations:
                    optimising = False
            t = 1.0
            trial = None
            while t > 1e-3:
                candidate = self.evaluate(a + t * da, x0, v_target, jacobians=False)
                l1 = self._l1(candidate)
                if use_merit:
                    accepted = candidate["cost"] + mu * l1 <= merit + 1e-4 * t * slope
                else:
                    accepted = l1 <= (1.0 - 1e-4 * t) * viol or l1 == 0.0
                if accepted:
                    trial = candidate
                    break
                t *= 0.5
                if _is_past(deadline_s, clock):
                    break  # no time for more trials: the loop below stops at "deadline"
            if trial is None and _is_past(deadline_s, clock):
                message = "deadline"
                break
            if trial is None:
                if use_merit:
                    optimising = False  # the cost is as good as this metric gets: restore
                    continue
                message = "line search failed"
                break
            a = a + t * da
            ev = trial
            if not optimising and self.violation(ev) <= opts.feasibility_tol:
                a, X = self._exact_rest(a, x0)
                return SqpResult(a, X, True, iteration, self.violation(ev), ev["cost"], "converged")
            self.add_jacobians(ev)
        violation = self.violation(ev)
        if violation <= opts.acceptable_tol:
            # stopped short of feasibility_tol but within the margins the limits keep (the
            # plan is then checked sample by sample against the real limits, as every plan)
            a, X = self._exact_rest(a, x0)
            return SqpResult(
                a, X, True, iteration, violation, ev["cost"], f"{message}, within acceptable_tol"
            )
        return SqpResult(a, ev["X"], False, iteration, violation, ev["cost"], message)

    def _working_set_qp(
        self,
        H: np.ndarray,
        grad: np.ndarray,
        C: np.ndarray,
        c: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        keep: np.ndarray,
    ) -> tuple[np.ndarray, float] | None:
        """The QP on the rows in ``keep``; rows left out that the step would violate join and
        it is solved again (at most twice)."""
        keep = keep.copy()
        tol = self.options.feasibility_tol
        for _ in range(3):
            solved = self._solve_qp(H, grad, C[keep], (lo - c)[keep], (hi - c)[keep])
            if solved is None:
                return None
            lin = c + C @ solved[0]
            missed = ~keep & ((lin < lo - tol) | (lin > hi + tol))
            if not missed.any():
                return solved
            keep |= missed
        return solved

    def _share_ladder(
        self,
        H: np.ndarray,
        grad: np.ndarray,
        C: np.ndarray,
        c: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        keep: np.ndarray,
        first: int,
        deadline_s: float | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> tuple[tuple[np.ndarray, float] | None, int]:
        """The QP with each violated row asked to recover a share of its violation: level 0
        all of it (the plain working-set QP), level ``k`` ``recover_shares[k - 1]``; the rows
        that hold stay within their bounds. Tries the levels from ``first`` down; returns the
        first solution and its level (``None`` and ``first`` when none is feasible, or when
        ``deadline_s``, an instant of ``clock``, passes between two levels)."""
        below, above = c < lo, c > hi
        rows = keep | below | above
        shares = (1.0, *self.options.recover_shares)
        for level in range(min(first, len(shares) - 1), len(shares)):
            if level == 0:
                solved = self._working_set_qp(H, grad, C, c, lo, hi, keep)
            else:
                share = shares[level]
                lo_r = np.where(below, c + share * (lo - c), lo)
                hi_r = np.where(above, c - share * (c - hi), hi)
                solved = self._working_set_qp(H, grad, C, c, lo_r, hi_r, rows)
            if solved is not None:
                return solved, level
            if _is_past(deadline_s, clock):
                break
        return None, first

    def _exact_rest(self, a: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Remove the last frame's residual velocity (``<= acceptable_tol`` of the limit, a
        change of the last acceleration by at most ``acceptable_tol dq_max / h``) so the plan
        ends exactly at rest; the accelerations and their roll-out."""
        a = a.copy()
        a[-1] -= self.rollout(a, x0)[-1, self.nq :] / self.h
        return a, self.rollout(a, x0)


#: The smallest dense QP (rows). The sizes above it are 25 % apart (:func:`_next_cap`): a working
#: set is padded to the next size, and a DAQP solve costs about in proportion to its rows, padded
#: ones included (powers of two padded a third on average; on the mid-throw requests that fail,
#: the QPs took 12 % longer that way).
_QP_MIN_ROWS = 64


def _next_cap(cap: int) -> int:
    """The QP size after ``cap``: 25 % more, rounded up to a multiple of 16."""
    return int(math.ceil(cap * 1.25 / 16.0)) * 16


def _is_past(deadline_s: float | None, clock: Callable[[], float] = time.perf_counter) -> bool:
    """Whether the ``clock`` instant ``deadline_s`` has passed (never for None)."""
    return deadline_s is not None and clock() > deadline_s


class _DenseQp:
    """A dense QP solver (DAQP, a dual active-set method, by default; qpOASES prints a licence
    banner per instance) on a dense QP of a fixed size (``n`` unknowns, ``rows`` constraint rows; fewer
    rows are padded with free ones), called through the buffer API."""

    _BIG = 1e20

    def __init__(
        self, n: int, rows: int, solver: str = "daqp", *, iter_limit: int | None = None
    ) -> None:
        self.n, self.rows = n, rows
        daqp: dict[str, float | int] = {"primal_tol": 1e-9}
        if iter_limit is not None:
            daqp["iter_limit"] = int(iter_limit)
        self.function = ca.conic(
            f"throw_qp_{rows}",
            solver,
            {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(rows, n)},
            {"error_on_fail": False}
            | ({"printLevel": "none"} if solver == "qpoases" else {"daqp": daqp}),
        )
        f = self.function
        self._buf, self._eval = f.buffer()
        self._in = {f.name_in(i): np.zeros(f.nnz_in(i)) for i in range(f.n_in())}
        self._out = {f.name_out(i): np.zeros(f.nnz_out(i)) for i in range(f.n_out())}
        self._in["lbx"][:] = -self._BIG
        self._in["ubx"][:] = self._BIG
        for i in range(f.n_in()):
            self._buf.set_arg(i, memoryview(self._in[f.name_in(i)]))  # type: ignore[call-arg, arg-type]
        for i in range(f.n_out()):
            self._buf.set_res(i, memoryview(self._out[f.name_out(i)]))  # type: ignore[call-arg, arg-type]

    def solve(
        self, H: np.ndarray, g: np.ndarray, C: np.ndarray, lba: np.ndarray, uba: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        m = C.shape[0]
        big = self._BIG
        self._in["h"][:] = H.T.reshape(-1)
        self._in["g"][:] = g
        a = self._in["a"].reshape(self.n, self.rows)  # column-major (rows, n), as a view
        a[:, :m] = C.T
        a[:, m:] = 0.0
        lo = self._in["lba"]
        hi = self._in["uba"]
        lo[:] = -big
        hi[:] = big
        lo[:m] = np.where(np.isinf(lba), -big, lba)
        hi[:m] = np.where(np.isinf(uba), big, uba)
        self._eval()
        if not self._buf.stats()["success"]:
            # infeasible, or stopped at the iteration limit: then DAQP leaves x = 0 and lam_a
            # unset, and a zero step that happens to keep every row would pass the check below
            return None
        x = self._out["x"].copy()
        if not np.all(np.isfinite(x)):
            return None
        # and judge the answer by its feasibility too (DAQP's own tolerance is relative)
        lin = C @ x
        tol = 1e-6 * (1.0 + float(np.max(np.abs(lin), initial=0.0)))
        if np.any(lin < lba - tol) or np.any(lin > uba + tol):
            return None
        lam = float(np.max(np.abs(self._out["lam_a"][:m]), initial=0.0))
        return x, lam
