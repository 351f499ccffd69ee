"""The planner service's waiting requests: a short lane and a long one.

A request with a deadline longer than ``long_request_ms`` (or none: the planner's 10 s default)
is *long*. Any worker takes the oldest short request first; a long one only while fewer than
``long_workers`` workers are solving long requests, so that long solves cannot hold every worker
while a teleop client's 10 ms requests wait and expire unanswered. Each lane holds at most
``capacity`` requests (long requests piling up must not fill the short lane's room), and none
once closed.

A new request wakes one waiting worker: the one that took a request last (last in, first out).
Requests that come one at a time are then all solved by the same worker, whose planner's
arrays are still in the CPU's caches; the other worker stays idle for a request that arrives
while the first is busy. One shared condition woke both and the two took lone requests in turn
(``tests/test_planner_service.py``). In one process, 600 mid-throw requests of
``bench plan`` solved by one planner against two in turn: thread CPU time 1.7 % less on
average, p99 2.99 against 3.33 ms. Through the service (``bench plan --via zenoh``, five runs
alternated with the shared condition) no difference stood out of the machine's spread from run
to run.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass

import zenoh

from throwopt.planner.request import PlanRequest

__all__ = ["Arrival", "QueuedRequest", "RequestLanes"]


@dataclass(frozen=True, slots=True)
class Arrival:
    """When a query reached the service and was queued (``time.monotonic()`` [s]), the thread
    CPU time of decoding it [ms], and the plan reply version it asked for."""

    received_s: float
    queued_s: float
    intake_cpu_ms: float
    plan_version: int = 1


#: A request waiting for a worker: its query, the decoded request and its arrival.
QueuedRequest = tuple[zenoh.Query, PlanRequest, Arrival]


class RequestLanes:
    """The waiting requests, in a short lane and a long one (see the module's docstring).

    Args:
        capacity: The most requests each lane holds.
        long_workers: The most workers solving long requests at once.
        long_request_ms: A request with a longer ``timeout_ms`` (or none) is long [ms].
    """

    def __init__(self, capacity: int, long_workers: int, long_request_ms: float) -> None:
        self.capacity = capacity
        self.long_workers = long_workers
        self.long_request_ms = long_request_ms
        self._short: deque[QueuedRequest] = deque()
        self._long: deque[QueuedRequest] = deque()
        self._long_running = 0
        self._is_closed = False
        self._lock = threading.Lock()
        #: worker -> the condition it waits on, for the workers waiting now
        self._waiting: dict[int, threading.Condition] = {}
        #: worker -> when it last took a request (time.monotonic() [s])
        self._last_taken: dict[int, float] = {}

    def is_long(self, request: PlanRequest) -> bool:
        return request.timeout_ms is None or request.timeout_ms > self.long_request_ms

    def put(self, item: QueuedRequest) -> str | None:
        """Queue ``item``; ``None``, or why not: ``"full"`` (its lane holds ``capacity``) or
        ``"closed"`` (:meth:`drain` was called)."""
        with self._lock:
            if self._is_closed:
                return "closed"
            lane = self._long if self.is_long(item[1]) else self._short
            if len(lane) >= self.capacity:
                return "full"
            lane.append(item)
            self._wake_one()
            return None

    def get(self, timeout_s: float, worker: int = 0) -> tuple[QueuedRequest, bool] | None:
        """The next request ``worker`` may take and whether it is long (call :meth:`done` when
        a long one is solved); ``None`` if there is none within ``timeout_s`` [s]."""
        with self._lock:
            deadline_s = time.monotonic() + timeout_s
            while True:
                taken = self._take()
                if taken is not None:
                    self._last_taken[worker] = time.monotonic()
                    return taken
                left_s = deadline_s - time.monotonic()
                if left_s <= 0.0:
                    return None
                wakeup = threading.Condition(self._lock)
                self._waiting[worker] = wakeup
                try:
                    wakeup.wait(left_s)
                finally:
                    if self._waiting.get(worker) is wakeup:
                        del self._waiting[worker]

    def done(self) -> None:
        """A long request's solve has ended."""
        with self._lock:
            self._long_running -= 1
            if self._long:
                self._wake_one()

    def _take(self) -> tuple[QueuedRequest, bool] | None:
        if self._short:
            return self._short.popleft(), False
        if self._long and self._long_running < self.long_workers:
            self._long_running += 1
            return self._long.popleft(), True
        return None

    def _wake_one(self) -> None:
        """Wake the waiting worker that took a request last (with the lock held)."""
        if not self._waiting:
            return
        worker = max(self._waiting, key=lambda w: self._last_taken.get(w, -math.inf))
        self._waiting.pop(worker).notify()

    def drain(self) -> list[QueuedRequest]:
        """Close the lanes and take every waiting request."""
        with self._lock:
            self._is_closed = True
            items = [*self._short, *self._long]
            self._short.clear()
            self._long.clear()
            return items
