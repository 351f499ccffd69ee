"""A plan request in flight: when its plan is due, and what became of it.

The client has at most one request in flight, a throw's plan or a re-plan of the running one
(:class:`PlanInFlight`). A plan asked for at a tick starts at the first tick at least
``ClientConfig.deadline_s`` after the request is sent (:func:`start_horizon_s`), and must have
arrived, usable, by then (:meth:`PlanInFlight.arrived_plan`); what became of it is a
:class:`PlanOutcome`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import StrEnum

from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.plannerport import PendingPlan
from throwopt.teleop.predictor import MAX_PREDICTION_S

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["MAX_TICK_LATE_S", "PlanInFlight", "PlanOutcome", "count_outcome", "start_horizon_s"]

#: A tick that runs this late when it would ask for a plan asks for none [s]: the throw's start
#: has moved on by ten ticks (a throw's plan starts ~50 ms before the hand's peak), and its
#: start-state prediction would integrate all that time inside the late tick, making the next
#: ticks later still.
MAX_TICK_LATE_S = 0.1


class PlanOutcome(StrEnum):
    """What became of one plan request."""

    ACCEPTED = "accepted"
    LATE = "late"
    FAILED = "failed"
    REJECTED = "rejected"


@dataclass(frozen=True, slots=True)
class PlanInFlight:
    """A plan request sent and not yet taken.

    Attributes:
        pending: The port's handle of it.
        request: The request sent (its plan is checked against it).
        due_s: When its plan starts, if taken (client clock) [s].
        continues: For a re-plan, the running plan it continues and the frame it starts at;
            ``None`` for a throw's plan.
        join_until_s: The last tick at which its plan may still be taken, joining at its frame
            for that tick (``ClientConfig.late_join_ticks``; client clock) [s]; ``None``: only
            at ``due_s``, and only if it arrived by then.
    """

    pending: PendingPlan
    request: PlanRequest
    due_s: float
    continues: tuple[Plan, int] | None = None
    join_until_s: float | None = None

    def is_due(self, now_s: float) -> bool:
        """Whether its plan is due at the tick at ``now_s`` [s]."""
        return now_s >= self.due_s - 1e-9

    def is_waiting(self, now_s: float) -> bool:
        """Whether, at the tick at ``now_s`` [s] (due), its answer has not come and a later
        tick may still take it (``join_until_s``)."""
        if self.join_until_s is None or now_s >= self.join_until_s - 1e-9:
            return False
        return self.pending.poll(now_s) is None

    def arrived_plan(self, now_s: float) -> tuple[Plan | None, PlanOutcome, str]:
        """The usable plan it brought by its due time (with ``join_until_s``: by the tick at
        ``now_s`` [s]); else ``None``, with :attr:`PlanOutcome.LATE` (not back by then:
        cancelled) or ``FAILED`` and why."""
        reply = self.pending.poll(now_s)
        by_s = self.due_s if self.join_until_s is None else max(now_s, self.due_s)
        if reply is None or (self.join_until_s is None and reply.arrived_s > by_s + 1e-9):
            self.pending.cancel()
            message = f"late: due at {self.due_s:.3f} s, " + (
                "not arrived" if reply is None else f"arrived at {reply.arrived_s:.4f} s"
            )
            return None, PlanOutcome.LATE, message
        if not reply.plan.status.is_usable:
            return None, PlanOutcome.FAILED, f"{reply.plan.status.value}: {reply.plan.message}"
        return reply.plan, PlanOutcome.ACCEPTED, ""


def start_horizon_s(now_s: float, clock_now_s: float, config: ClientConfig) -> float | None:
    """How long after the tick at ``now_s`` [s] a plan asked for now, at ``clock_now_s`` [s],
    starts [s]: at the first tick at least ``deadline_s`` from *now* (a tick that runs late,
    from motor I/O or a stalled machine, must not eat the planner's budget); ``None`` when the
    tick ran so late that the throw is over (:data:`MAX_TICK_LATE_S`)."""
    behind_s = max(0.0, clock_now_s - now_s)
    ticks = max(1, math.ceil((config.deadline_s + behind_s) / config.period_s - 1e-9))
    horizon_s = ticks * config.period_s
    if behind_s > MAX_TICK_LATE_S or horizon_s > MAX_PREDICTION_S:  # that throw is gone
        logger.warning(
            "throw at %.3f s: the tick ran %.3f s late; no plan asked for", now_s, behind_s
        )
        return None
    return horizon_s


def count_outcome(counters: ClientCounters, kind: str, outcome: PlanOutcome) -> None:
    """One more in ``ClientCounters.<kind>_<outcome>`` (``kind``: plans or replans)."""
    name = f"{kind}_{outcome.value}"
    setattr(counters, name, getattr(counters, name) + 1)
