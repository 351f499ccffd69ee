"""How the teleop client asks for plans: the planner port protocol and two ports.

A port takes a :class:`~throwopt.planner.request.PlanRequest` and gives a :class:`PendingPlan`
that the client polls, never blocking, until the plan is due. :class:`InProcessPlannerPort`
solves at once (lock-step simulation); :class:`ThreadedPlannerPort` solves on worker threads
(the teleop service, the real-time loop).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from throwopt.errors import ThrowoptError
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus
from throwopt.teleop.clock import Clock

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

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
    """Solves on worker threads so the real-time loop never blocks (teleop service).

    ``submit`` only hands the request to a waiting worker (a queue put): the tick does not wait
    for a thread to start (0.2-0.4 ms each on a loaded 2-core machine). One worker is started
    with the port; another is started only when every worker is busy (a query that went
    unanswered still waits out its deadline), and a worker with nothing to do for
    ``idle_exit_s`` ends. Workers started after the process got real-time priority inherit it.

    Args:
        solve: The planner function (e.g. :class:`throwopt.net.planclient.ZenohPlanner`).
        clock: Stamps the arrival of each reply.
        idle_exit_s: How long a worker without a request lives on [s].
    """

    def __init__(self, solve: PlannerFunction, clock: Clock, *, idle_exit_s: float = 30.0) -> None:
        if not (math.isfinite(idle_exit_s) and idle_exit_s > 0.0):
            raise ValueError(f"idle_exit_s={idle_exit_s} must be a finite number > 0 s")
        self.solve = solve
        self.clock = clock
        self.idle_exit_s = float(idle_exit_s)
        self._jobs: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._idle = 1  # workers waiting for a job that no submit has claimed
        self._start_worker()

    def _start_worker(self) -> None:
        name = f"plan-request-{id(self):x}"  # one port's workers told from another's
        threading.Thread(target=self._serve, name=name, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                job = self._jobs.get(timeout=self.idle_exit_s)
            except queue.Empty:
                with self._lock:
                    if self._idle > 0:
                        self._idle -= 1
                        return
                continue  # a submit claimed this worker: its job is on the way
            job()  # it counts this worker idle again before it hands the reply on

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float) -> PendingPlan:
        pending = _ThreadedPending()
        submitted_s = time.monotonic()

        def work() -> None:
            started_s = time.monotonic()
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
            with self._lock:  # idle before the reply is seen: the next submit finds it
                self._idle += 1
            with pending.lock:
                if not pending.cancelled:
                    pending.reply = PlanReply(plan, arrived)
            logger.debug(
                "plan request: a worker took it %.2f ms after the submit, the plan was ready "
                "for the tick %.2f ms after it",
                1e3 * (started_s - submitted_s),
                1e3 * (time.monotonic() - submitted_s),
            )

        with self._lock:
            is_idle = self._idle > 0
            if is_idle:
                self._idle -= 1
        self._jobs.put(work)
        if not is_idle:
            self._start_worker()
        return pending
