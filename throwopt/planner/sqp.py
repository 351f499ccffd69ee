"""The fast path: the condensed throw problem (:mod:`throwopt.planner.condensed`) solved by
Gauss-Newton SQP in a reduced space around a warm start.

The problem is the one of :mod:`throwopt.planner.ocp` (same constraints, same cost, same
discretisation, same margins); only the way it is solved differs.

**Gauss-Newton SQP.** The cost is a sum of squares (mid-frame torques over their limits,
velocities over theirs), so its Gauss-Newton Hessian ``2 J^T J`` is positive semi-definite with no
second derivatives. Each iteration linearises the constraints, keeps the rows that can become
active (within ``working_margin`` of a bound, plus every equality; rows a step violates are added
and the QP solved again), solves one dense convex QP (:mod:`throwopt.planner.denseqp`) and takes
a backtracking line search on an l1 merit function.

**Chord steps.** A full step whose rows the curvature left violated (by at most
``chord_max_violation``) is corrected by chord steps before anything else: the rows the QP held at
a bound, and the rows now violated, put on their bounds to first order with the same Jacobian (one
small linear solve and an evaluation without Jacobians, instead of a new Jacobian and QP). A full
step the line search would reject is corrected the same way first (a second-order correction).

It stops when every constraint holds within ``feasibility_tol`` (each row in its own scale:
torques as fractions of their limit, ball velocity in m/s, the normal's components, pocket
accelerations in g, positions over their half-range, velocities over their limit) and the QP step
would improve the cost by less than ``optimality_tol`` of it. The result is then checked sample by
sample like every other plan; the planner falls back to IPOPT when this path fails.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from throwopt.compiled import CompiledFunction
from throwopt.planner.clock import WorkClock
from throwopt.planner.condensed import CondensedProblem
from throwopt.planner.denseqp import (
    QP_MIN_ROWS,
    DenseQp,
    DirectQp,
    Whitening,
    load_direct_qp,
    next_qp_rows,
    whitening,
)
from throwopt.planner.ocp import OcpSettings
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)

__all__ = ["CondensedThrow", "SqpOptions", "SqpResult"]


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
        feasibility_tol: Largest constraint violation accepted, in each row's own scale:
            1e-3 is 0.1 % of a torque limit (the plan keeps ``tau_margin`` = 3 %), 1 mm/s of
            release velocity, 0.001 g of pull-away. On ``bench plan`` 1e-3 instead of 1e-5
            took 2.8 to 2.3 iterations on average and left the release within 0.03 % in speed
            and 0.015 deg in direction (``docs/planner.md``).
        acceptable_tol: When the iterations stop before ``feasibility_tol`` (the deadline, the
            iteration limit, a failed line search), a violation up to this still counts as
            converged. The planner's check of every 1 ms sample against the real limits
            follows either way.
        optimality_tol: Stop when the QP step would improve the cost by less than this fraction.
        working_margin: Inequality rows within this (scaled) distance of a bound enter the QP.
        regularisation: Added to the Gauss-Newton Hessian's diagonal (scaled unknowns).
        accel_scale_rad_s2: Scale of the unknowns (hat amplitudes) in the QP.
        throw_knot_frames, brake_knot_frames: Knot spacing of the hat basis [frames].
        start_knot_frames: The first frames that get a knot each (``hat_basis``).
        recover_shares: When the linearised constraints have no step that removes every
            violation, the QP is solved again asking each violated row to recover only this
            share of its violation, tried in order (largest first). With the start knots,
            this is for mid-throw starts whose warm start breaks the first frames' rows: on
            60 detection-like starts without a deadline both together converged 36 against 25
            in 16 frames, 54 against 53 in 20, none only without them (``docs/planner.md``).
        compiled_kernel: The evaluation of the rows and the constraint Jacobian's chain rule in
            compiled C (:mod:`throwopt.planner.kernel`; numpy without a compiler, or with
            ``False``).
        chord_steps: After a full step that leaves rows violated by more than
            ``feasibility_tol`` but at most ``chord_max_violation``, up to this many *chord*
            steps (:meth:`CondensedThrow._chord`): the last QP's active rows held at their
            bounds with the last Jacobian, one small linear solve instead of a new Jacobian and
            QP. 0 turns them off.
        chord_max_violation: The largest violation (scaled) a chord step starts from.
        direct_qp: DAQP called directly (:class:`~throwopt.planner.denseqp.DirectQp`: the
            working set's rows as they are) instead of through CasADi's ``conic`` at padded
            sizes (:class:`~throwopt.planner.denseqp.DenseQp`; also without a compiler).
    """

    max_iterations: int = 10
    max_optimising_iterations: int = 2
    project_first_above: float = float("inf")
    feasibility_tol: float = 1e-3
    acceptable_tol: float = 1e-3
    optimality_tol: float = 2e-2
    working_margin: float = 0.35
    regularisation: float = 1e-6
    accel_scale_rad_s2: float = 100.0
    throw_knot_frames: int = 3
    brake_knot_frames: int = 5
    start_knot_frames: int = 2
    recover_shares: tuple[float, ...] = (0.5, 0.2, 0.05)
    compiled_kernel: bool = True
    chord_steps: int = 2
    chord_max_violation: float = 0.05
    direct_qp: bool = True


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


class CondensedThrow(CondensedProblem):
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
        point_value: CompiledFunction | None = None,
    ):
        self.options = opts = options or SqpOptions()
        super().__init__(
            model,
            settings,
            point,
            point_value=point_value,
            throw_knot_frames=opts.throw_knot_frames,
            brake_knot_frames=opts.brake_knot_frames,
            start_knot_frames=opts.start_knot_frames,
            compiled_kernel=opts.compiled_kernel,
        )
        # the velocity residuals are linear: their part of the Gauss-Newton Hessian is constant
        Jv_s = self._Jr_vel * opts.accel_scale_rad_s2
        self._H_constant = 2.0 * Jv_s.T @ Jv_s + opts.regularisation * np.eye(self.n_unknowns)
        self._qps: dict[int, DenseQp] = {}
        #: the last working-set QP's step and its rows' linearisation there
        self._qp_lin: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        dll = load_direct_qp() if opts.direct_qp else None
        self._direct_qp = None if dll is None else DirectQp(dll, self.n_unknowns)
        #: two sets of Jacobian arrays the solve fills in turn (the iteration's, and the next
        #: iteration's evaluation): none is allocated per evaluation
        self._jacobian_sets: list[tuple[np.ndarray, np.ndarray]] = []
        self._jacobians_filled = 0
        #: the rows the solve's last direct QP ended active on (DirectQp.active_rows codes, by
        #: row of ``evaluate``'s ``c``): the next QP of the same solve starts from them
        self._active: np.ndarray | None = None

    # ------------------------------------------------------------------ solving
    def prepare(self) -> None:
        """Create the QP solvers of every working-set size now (the first solve of each size
        would otherwise pay for it); none with the direct QP, which has no fixed sizes."""
        if self._direct_qp is not None:
            return
        total = self.N * self.nq * 4 + self.R + 8 + (2 * self.N - 1) * self.nq + self.nq
        cap = QP_MIN_ROWS
        while True:
            self._qp_solver(cap)
            if cap >= total:
                break
            cap = next_qp_rows(cap)

    def _qp_solver(self, rows: int) -> DenseQp:
        cap = _padded_rows(rows)
        if cap not in self._qps:
            self._qps[cap] = DenseQp(self.n_unknowns, cap)
        return self._qps[cap]

    def _next_jacobians(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept Jacobian arrays to fill next: the two sets in turn, so the set the current
        iteration works with is never the one being filled."""
        if not self._jacobian_sets:
            self._jacobian_sets = [self.jacobian_buffers(), self.jacobian_buffers()]
        self._jacobians_filled += 1
        return self._jacobian_sets[self._jacobians_filled % 2]

    def _inverse_factor(self, H: np.ndarray) -> Whitening | None:
        """``W`` with ``H^-1 = W W^T`` (:func:`~throwopt.planner.denseqp.whitening`; the direct
        QP's, kept for the iteration's ``H``)."""
        if self._direct_qp is not None:
            return self._direct_qp.factor(H)
        return whitening(H)

    def _solve_qp(
        self,
        H: np.ndarray,
        g: np.ndarray,
        C: np.ndarray,
        lba: np.ndarray,
        uba: np.ndarray,
        rows: np.ndarray,
    ) -> tuple[np.ndarray, float] | None:
        """The QP on the constraint rows ``rows`` (indices into ``evaluate``'s ``c``; ``C``,
        ``lba``, ``uba`` theirs). The direct QP starts from the rows the solve's last QP ended
        active on (the same optimum: only DAQP's iterations differ; the solve's first QP
        starts cold)."""
        if self._work is not None:
            # priced at the padded size either way: a work-clock budget is the same with both
            costs = self._work.costs
            self._work.charge(costs.qp_s + costs.qp_row_s * _padded_rows(C.shape[0]))
        qp = self._direct_qp
        if qp is None:
            return self._qp_solver(C.shape[0]).solve(H, g, C, lba, uba)
        start = None if self._active is None else self._active[rows]
        solved = qp.solve(H, g, C, lba, uba, start)
        if solved is not None:
            if self._active is None:
                self._active = np.zeros(self._lo.size, dtype=np.intc)
            else:
                self._active[:] = 0
            self._active[rows] = qp.active_rows(rows.size)
        return solved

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
        self._active = None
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
        ev = self.evaluate(a, x0, v_target, into=self._next_jacobians())
        equality = self._equality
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
            # the QP's unknowns are theta / scale: its Hessian, gradient and rows are scaled
            # by the rows' selection (the Jacobians themselves are not copied)
            C = ev["C"]
            Jt = ev["Jr"][: self._n_tau_residuals]
            H = (2.0 * scale * scale) * (Jt.T @ Jt) + self._H_constant
            H.flags.writeable = False  # this iteration's: its QPs and chord steps share a factor
            grad = (
                (2.0 * scale) * (ev["Jr"].T @ ev["r"]) if optimising else np.zeros(self.n_unknowns)
            )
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
            # Armijo on the merit (cost + mu l1) for an optimising step, else on the violation
            test = (mu, merit, slope) if use_merit else None
            # the rows the full step's QP holds at a bound, to first order
            kept_step, kept_rows = self._qp_lin
            rows_at_step = (
                kept_rows if kept_step is step and kept_rows is not None else c + C @ (step * scale)
            )
            t = 1.0
            trial = None
            while t > 1e-3:
                a_trial = a + t * da
                candidate = self.evaluate(a_trial, x0, v_target, jacobians=False)
                accepted = _accepts(self._l1(candidate), candidate["cost"], t, test, viol)
                if not accepted and t == 1.0 and not relaxed:
                    # a full step the curvature of the rows spoiled: corrected by chord steps
                    # (a second-order correction) before the step is shortened
                    a_trial, candidate = self._chord(
                        a_trial, candidate, H, C, rows_at_step, x0, v_target
                    )
                    accepted = _accepts(self._l1(candidate), candidate["cost"], t, test, viol)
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
            a = a_trial
            ev = trial
            if not optimising and t == 1.0 and not relaxed:
                a, ev = self._chord(a, ev, H, C, rows_at_step, x0, v_target)
            if not optimising and self.violation(ev) <= opts.feasibility_tol:
                a, X = _exact_rest(a, ev["X"], nq, self.h)
                return SqpResult(a, X, True, iteration, self.violation(ev), ev["cost"], "converged")
            self.add_jacobians(ev, self._next_jacobians())
        violation = self.violation(ev)
        if violation <= opts.acceptable_tol:
            # stopped short of feasibility_tol but within the margins the limits keep (the
            # plan is then checked sample by sample against the real limits, as every plan)
            a, X = _exact_rest(a, ev["X"], nq, self.h)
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
        it is solved again (at most twice). ``C`` is the rows' Jacobian wrt theta, the QP's
        unknowns are theta over ``accel_scale_rad_s2``."""
        keep = keep.copy()
        tol = self.options.feasibility_tol
        scale = self.options.accel_scale_rad_s2
        for _ in range(3):
            rows = np.flatnonzero(keep)
            A = C.take(rows, axis=0)
            A *= scale
            c_rows = c.take(rows)
            solved = self._solve_qp(
                H, grad, A, lo.take(rows) - c_rows, hi.take(rows) - c_rows, rows
            )
            if solved is None:
                return None
            lin = c + C @ (solved[0] * scale)
            self._qp_lin = (solved[0], lin)  # the step's rows, to first order (_solve's too)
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

    def _chord(
        self,
        a: np.ndarray,
        ev: dict,
        H: np.ndarray,
        C: np.ndarray,
        predicted: np.ndarray,
        x0: np.ndarray,
        v_target: np.ndarray,
    ) -> tuple[np.ndarray, dict]:
        """Chord steps after a full step: Newton's method on the rows the step's QP held at a
        bound (``predicted``, the rows' linearisation at the step, within 1e-7 of ``lo`` or
        ``hi``; every equality) and on the rows now violated, with the QP's Jacobian ``C``
        instead of a new one. Each is the smallest step in the metric ``H`` that puts those
        rows on their bounds, to first order: ``s = H^-1 A^T (A H^-1 A^T)^-1 b``. A chord step
        is kept only when it lowers the l1 violation; the accelerations and their evaluation
        (without Jacobians when a chord step was kept)."""
        opts = self.options
        violation = self.violation(ev)
        if opts.chord_steps <= 0 or not (
            opts.feasibility_tol < violation <= opts.chord_max_violation
        ):
            return a, ev
        lo, hi = ev["lo"], ev["hi"]
        nq, nb, scale = self.nq, self.basis.shape[1], opts.accel_scale_rad_s2
        at_lo = np.abs(predicted - lo) <= 1e-7
        at_hi = np.abs(predicted - hi) <= 1e-7
        # H^-1 = W W^T (H is positive definite: ``regularisation``), the factor the QP of this
        # iteration already made
        W = self._inverse_factor(H)
        if W is None:
            return a, ev
        l1 = self._l1(ev)
        for _ in range(opts.chord_steps):
            c = ev["c"]
            below, above = c < lo, c > hi
            rows = np.flatnonzero(at_lo | at_hi | below | above)
            if not rows.size:
                break
            to_lo = (below | (at_lo & ~above)).take(rows)
            target = np.where(to_lo, lo.take(rows), hi.take(rows))
            A = C.take(rows, axis=0)
            A *= scale
            AW = W.rows(A, out=A)
            K = AW @ AW.T  # A H^-1 A^T
            # dependent rows (more than the unknowns, or the same bound twice): a ridge of 1e-10
            # of K's mean diagonal gives their least-norm share instead of a singular solve
            K.flat[:: rows.size + 1] += 1e-10 * float(np.trace(K)) / rows.size
            s = W.times(AW.T @ np.linalg.solve(K, target - c.take(rows)))
            trial_a = a + self.basis @ (s.reshape(nb, nq) * scale)
            trial = self.evaluate(trial_a, x0, v_target, jacobians=False)
            trial_l1 = self._l1(trial)
            if not trial_l1 < l1:
                break
            a, ev, l1 = trial_a, trial, trial_l1
            if self.violation(ev) <= opts.feasibility_tol:
                break
        return a, ev


def _accepts(
    l1: float, cost: float, t: float, merit: tuple[float, float, float] | None, viol: float
) -> bool:
    """Whether the line search takes a candidate (its l1 violation and cost) at step length
    ``t``: Armijo on the l1 merit when ``merit`` is ``(mu, merit at the start, its slope)``,
    else (a projection step) on the l1 violation ``viol`` at the start."""
    if merit is not None:
        mu, start, slope = merit
        return bool(cost + mu * l1 <= start + 1e-4 * t * slope)
    return l1 <= (1.0 - 1e-4 * t) * viol or l1 == 0.0


def _exact_rest(a: np.ndarray, X: np.ndarray, nq: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Remove the last frame's residual velocity (``<= acceptable_tol`` of the limit, a change
    of the last acceleration by at most ``acceptable_tol dq_max / h``) so the plan ends exactly
    at rest; the accelerations ``a`` ``(N, nq)`` and their roll-out (from ``X``, the roll-out of
    ``a``: its evaluation's), with frames of ``h`` [s]."""
    a = a.copy()
    X = X.copy()
    change = -X[-1, nq:] / h
    a[-1] += change
    # only the last node moves: by h^2/2 in position, h in velocity per unit of change
    X[-1, :nq] += 0.5 * h * h * change
    X[-1, nq:] = 0.0
    return a, X


def _padded_rows(rows: int) -> int:
    """The fixed QP size a working set of ``rows`` rows is padded to (:class:`DenseQp`)."""
    cap = QP_MIN_ROWS
    while cap < rows:
        cap = next_qp_rows(cap)
    return cap


def _is_past(deadline_s: float | None, clock: Callable[[], float] = time.perf_counter) -> bool:
    """Whether the ``clock`` instant ``deadline_s`` has passed (never for None)."""
    return deadline_s is not None and clock() > deadline_s
