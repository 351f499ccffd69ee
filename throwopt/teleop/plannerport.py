"""How the teleop client asks for plans: the planner port protocol and two ports.

A port takes a :class:`~throwopt.planner.request.PlanRequest` and gives a :class:`PendingPlan`
that the client polls, never blocking, until the plan is due. :class:`InProcessPlannerPort`
solves at once (lock-step simulation); :class:`ThreadedPlannerPort` solves on a worker thread
(the teleop service, the real-time loop).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from throwopt.errors import ThrowoptError
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus
from throwopt.teleop.clock import Clock

__all__ = [
    "InProcessPlannerPort",
    "PendingPlan",
    "PlanReply",
    "PlannerFunction",
    "PlannerPort",
    "ThreadedPlannerPort",
]

#: A planner as a function: ``(request, deadline_s) -> Plan`` (e.g. ``ZenohPlanner``).
PlannerFunction = Callable[[PlanRequest, float], Plan]


@dataclass(frozen=True, slots=True)
class PlanReply:
    """A planner's answer and when it arrived (client clock) [s]. Also a resolved
    :class:`PendingPlan`: ``poll`` returns it once ``now_s >= arrived_s``."""

    plan: Plan
    arrived_s: float

    @classmethod
    def ready(cls, plan: Plan, *, arrived_s: float) -> PlanReply:
        return cls(plan, float(arrived_s))

    def poll(self, now_s: float) -> PlanReply | None:
        return self if now_s >= self.arrived_s - 1e-12 else None

    def cancel(self) -> None:
        return None


class PendingPlan(Protocol):
    """A plan request in flight."""

    def poll(self, now_s: float) -> PlanReply | None:
        """The reply if it has arrived by ``now_s``, else ``None`` (never blocks)."""
        ...

    def cancel(self) -> None:
        """The client no longer wants the answer."""
        ...


class PlannerPort(Protocol):
    """How the client asks for plans."""

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float) -> PendingPlan:
        """Send ``request`` at ``now_s``; the answer is wanted within ``deadline_s`` [s]."""
        ...


class InProcessPlannerPort:
    """Solves synchronously in ``submit`` (lock-step simulation).

    The reply's arrival time is ``now_s`` plus the measured wall-clock solve time, or plus
    ``latency_s`` when given (deterministic runs).

    Args:
        solve: The planner function.
        latency_s: Fixed latency to report instead of the measured one [s].
    """

    def __init__(self, solve: PlannerFunction, *, latency_s: float | None = None) -> None:
        self.solve = solve
        self.latency_s = latency_s
        self.last_solve_s = math.nan

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float) -> PendingPlan:
        start = time.perf_counter()
        plan = self.solve(request, deadline_s)
        self.last_solve_s = time.perf_counter() - start
        latency = self.last_solve_s if self.latency_s is None else self.latency_s
        return PlanReply.ready(plan, arrived_s=now_s + latency)


class _ThreadedPending:
    def __init__(self) -> None:
        self.reply: PlanReply | None = None
        self.cancelled = False
        self.lock = threading.Lock()

    def poll(self, now_s: float) -> PlanReply | None:
        with self.lock:
            return self.reply

    def cancel(self) -> None:
        with self.lock:
            self.cancelled = True


class ThreadedPlannerPort:
    """Solves on a worker thread so the real-time loop never blocks (teleop service).

    Args:
        solve: The planner function (e.g. :class:`throwopt.net.planclient.ZenohPlanner`).
        clock: Stamps the arrival of each reply.
    """

    def __init__(self, solve: PlannerFunction, clock: Clock) -> None:
        self.solve = solve
        self.clock = clock

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float) -> PendingPlan:
        pending = _ThreadedPending()

        def work() -> None:
            try:
                plan = self.solve(request, deadline_s)
            except ThrowoptError as exc:
                plan = Plan(
                    status=PlanStatus.FAILED,
                    message=f"planner port: {exc}",
                    solve_time_ms=math.nan,
                    request=request,
                    joint_names=(),
                    urdf="",
                    ball_frame="",
                )
            arrived = self.clock.now_s()
            with pending.lock:
                if not pending.cancelled:
                    pending.reply = PlanReply(plan, arrived)

        threading.Thread(target=work, name="plan-request", daemon=True).start()
        return pending
