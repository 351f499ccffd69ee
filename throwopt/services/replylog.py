"""What the planner service tells its log about its replies: each error reply and each late
reply as a warning (the first few per kind in each summary interval, so that a flood does not
drown the log), and a periodic summary.

The summary (:meth:`ReplyLog.summary`), every ``summary_interval_s`` (10 s) while queries come:
queries received, plan replies, error replies by code, replies sent after the request's
deadline, and the solve time's median and maximum over the interval. It is a warning when the
interval had an error or late reply (it then also says how many of those were not logged one by
one), else an info line.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from throwopt.errors import ConfigError

__all__ = ["LATE", "ReplyLog", "ServiceStats"]

#: The kind of a reply sent after its request's deadline (beside the error codes).
LATE = "late"


@dataclass(frozen=True, slots=True)
class ServiceStats:
    """Counters of a running service.

    Attributes:
        received: Queries received.
        plan_replies: Answered with a plan reply.
        error_replies: Answered with an error reply.
        by_code: Error replies per :class:`~throwopt.net.wire.ErrorCode` value.
        reply_failures: Replies Zenoh refused to send.
        late_replies: Replies (counted above too) sent after the request's ``timeout_ms`` had
            passed since it arrived: its querier had most likely stopped waiting (Zenoh sends
            such a reply without an error).
    """

    received: int
    plan_replies: int
    error_replies: int
    by_code: dict[str, int]
    reply_failures: int
    late_replies: int = 0


class ReplyLog:
    """Error and late replies, logged with a bound per interval, and the interval's summary.

    Thread-safe (the Zenoh callback and the workers report). Time is ``now_s()`` [s].

    Args:
        logger: Where the lines go.
        name: The service's name, in the summary.
        first_per_kind: Error replies of one code (or late replies) logged one by one per
            interval; the rest are counted in the summary.
        summary_interval_s: The summary's interval [s].
        now_s: The clock [s] (monotonic).
    """

    def __init__(
        self,
        logger: logging.Logger,
        *,
        name: str = "",
        first_per_kind: int = 5,
        summary_interval_s: float = 10.0,
        now_s: Callable[[], float] = time.monotonic,
    ) -> None:
        if first_per_kind < 0:
            raise ConfigError(f"first_per_kind={first_per_kind} must be >= 0")
        if not (math.isfinite(summary_interval_s) and summary_interval_s > 0.0):
            raise ConfigError(f"summary_interval_s={summary_interval_s} must be > 0 s")
        self.logger = logger
        self.name = name
        self.first_per_kind = first_per_kind
        self.summary_interval_s = float(summary_interval_s)
        self._now_s = now_s
        self._lock = threading.Lock()
        self._since_s = now_s()
        self._queries = 0
        self._plans = 0
        self._kinds: Counter[str] = Counter()
        self._solve_ms: list[float] = []

    def query(self) -> None:
        """A query arrived."""
        with self._lock:
            self._queries += 1

    def plan(self) -> None:
        """A plan reply was sent."""
        with self._lock:
            self._plans += 1

    def solved(self, solve_ms: float) -> None:
        """A solve ran for ``solve_ms`` [ms] (its plan's ``solve_time_ms``)."""
        if math.isfinite(solve_ms):
            with self._lock:
                self._solve_ms.append(float(solve_ms))

    def error(self, code: str, message: str) -> None:
        """An error reply with ``code`` was sent."""
        if self._counted(code):
            self.logger.warning("%s: error reply %s: %s", self.name, code, message)

    def late(
        self, *, total_ms: float, queued_ms: float, serve_ms: float, timeout_ms: float
    ) -> None:
        """A reply went out ``total_ms`` [ms] after its request arrived, later than its
        ``timeout_ms``: it waited ``queued_ms`` for a worker, which took ``serve_ms`` (the
        solve, checking and encoding)."""
        if self._counted(LATE):
            self.logger.warning(
                "%s: late reply, %.1f ms after its arrival (its timeout_ms %.1f): queued %.1f ms, "
                "solve and encode %.1f ms",
                self.name,
                total_ms,
                timeout_ms,
                queued_ms,
                serve_ms,
            )

    def _counted(self, kind: str) -> bool:
        """Count one ``kind``; whether it is still to be logged one by one."""
        with self._lock:
            self._kinds[kind] += 1
            return self._kinds[kind] <= self.first_per_kind

    def summary(self, *, force: bool = False) -> tuple[int, str] | None:
        """The summary (its log level and line) if the interval is over (or ``force``) and had
        a query or a reply; the next interval starts. ``None`` if nothing is due."""
        now_s = self._now_s()
        with self._lock:
            elapsed_s = now_s - self._since_s
            if not force and elapsed_s < self.summary_interval_s:
                return None
            queries, plans, kinds, solve_ms = (
                self._queries,
                self._plans,
                self._kinds,
                self._solve_ms,
            )
            self._since_s = now_s
            self._queries, self._plans = 0, 0
            self._kinds, self._solve_ms = Counter(), []
        if not (queries or plans or kinds):
            return None
        errors = {k: n for k, n in sorted(kinds.items()) if k != LATE}
        text = (
            f"{self.name}: last {elapsed_s:.1f} s: {queries} queries, {plans} plan replies, "
            f"{sum(errors.values())} error replies"
        )
        if errors:
            text += " (" + ", ".join(f"{k} {n}" for k, n in errors.items()) + ")"
        text += f", {kinds[LATE]} late replies"
        if solve_ms:
            text += (
                f", solve p50 {float(np.median(solve_ms)):.1f} ms, max {max(solve_ms):.1f} ms "
                f"(n={len(solve_ms)})"
            )
        unlogged = sum(max(0, n - self.first_per_kind) for n in kinds.values())
        if unlogged:
            text += f"; {unlogged} of those not logged one by one"
        return (logging.WARNING if kinds else logging.INFO), text

    def log_summary(self, *, force: bool = False) -> bool:
        """Log :meth:`summary` if one is due; returns whether one was logged."""
        due = self.summary(force=force)
        if due is None:
            return False
        self.logger.log(due[0], "%s", due[1])
        return True
