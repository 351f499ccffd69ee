"""The clocks of a solve: what its deadline counts (the wall clock, the solving thread's CPU
time, or a work clock priced per step of the fast path), and its solve time."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["BUDGET_CLOCKS", "WorkClock", "WorkCosts", "elapsed_ms"]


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


#: The clocks a solve's deadline may count (``PlannerConfig.budget_clock``) [s]; ``"work"``
#: is a fresh :class:`WorkClock` per solve.
BUDGET_CLOCKS: dict[str, Callable[[], float] | None] = {
    "wall": time.perf_counter,
    "thread": time.thread_time,
    "work": None,
}


def elapsed_ms(started: float) -> float:
    """Wall time since ``started`` (a ``time.perf_counter()`` instant) [ms]."""
    return (time.perf_counter() - started) * 1e3
