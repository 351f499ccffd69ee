"""What the teleop program tells its operator: a status line every second and one line per plan
that was not taken, with the numbers of its query.

:class:`QueryLog` keeps the last few plan queries as the client's planner port saw them (sent
when, deadline, round trip, the service's solve time, what came back); :func:`status_line` and
:func:`plan_line` turn them and the client's counters into text. The numbers a query can carry:

* ``deadline_ms``: how long the client waits for the reply (the request's ``timeout_ms``);
* ``roundtrip_ms``: from sending the query to decoding its reply, or to giving up;
* ``solve_ms``: the service's solve time, carried by a plan reply (``solve_time_ms``); an error
  reply and a missing reply carry none;
* round trip less solve: the time the request waited in the service's queue plus the transport
  and decoding both ways (the plan reply does not carry the queue time: the service logs it for
  each reply it sends after the request's deadline, see :mod:`throwopt.services.replylog`).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

from throwopt.teleop.counters import ClientCounters

__all__ = ["QueryLog", "QueryRecord", "plan_line", "status_line"]


@dataclass(frozen=True, slots=True)
class QueryRecord:
    """One plan query as the client saw it.

    Attributes:
        sent_s: When it was sent (client clock) [s].
        deadline_ms: How long the client waited for it at most [ms].
        roundtrip_ms: Sending to decoding its reply or giving up [ms]; NaN while open.
        solve_ms: The service's solve time from a plan reply [ms]; NaN without one.
        status: The plan status it gave (``""`` while open).
        got_reply: Whether anything answered in time.
        is_error_reply: Whether the service answered with an error reply.
        server: Who answered (``""`` if nobody did).
        message: The plan's message (the service's error message for an error reply).
    """

    sent_s: float
    deadline_ms: float
    roundtrip_ms: float = math.nan
    solve_ms: float = math.nan
    status: str = ""
    got_reply: bool = False
    is_error_reply: bool = False
    server: str = ""
    message: str = ""

    @property
    def is_open(self) -> bool:
        """Whether the query has not ended yet."""
        return not self.status


class QueryLog:
    """The last ``size`` plan queries (thread-safe: the port's threads write, the loop reads)."""

    def __init__(self, size: int = 8) -> None:
        self._records: deque[QueryRecord] = deque(maxlen=size)
        self._lock = threading.Lock()

    def sent(self, record: QueryRecord) -> None:
        """A query was sent (``record`` is open)."""
        with self._lock:
            self._records.append(record)

    def ended(self, record: QueryRecord) -> None:
        """The query sent at ``record.sent_s`` ended as ``record`` says."""
        with self._lock:
            for index, old in enumerate(self._records):
                if old.sent_s == record.sent_s and old.is_open:
                    self._records[index] = record
                    return
            self._records.append(record)

    def sent_before(self, t_s: float) -> QueryRecord | None:
        """The last query sent before ``t_s`` [s] (the plan falling due at the tick ``t_s``:
        the client has one request in flight, and a retry is sent after its tick began)."""
        with self._lock:
            for record in reversed(self._records):
                if record.sent_s < t_s:
                    return record
        return None

    def last_ended(self) -> QueryRecord | None:
        """The most recent query that has ended."""
        with self._lock:
            for record in reversed(self._records):
                if not record.is_open:
                    return record
        return None


def _ms(value: float) -> str:
    return f"{value:.1f} ms" if math.isfinite(value) else "-"


def query_numbers(record: QueryRecord | None) -> str:
    """A query's numbers in words: what came back, solve, queue and transport, deadline."""
    if record is None:
        return "no query on record"
    deadline = f"deadline {_ms(record.deadline_ms)}"
    if record.is_open:
        return f"no reply yet (query still open), {deadline}"
    if not record.got_reply:
        return f"no reply, gave up after {_ms(record.roundtrip_ms)}, {deadline}"
    source = f" from {record.server}" if record.server else ""
    if record.is_error_reply:
        return (
            f"error reply{source} after {_ms(record.roundtrip_ms)} ({record.message}), {deadline}"
        )
    rest_ms = record.roundtrip_ms - record.solve_ms
    return (
        f"{record.status} reply{source}: round trip {_ms(record.roundtrip_ms)} = solve "
        f"{_ms(record.solve_ms)} + queue and transport {_ms(rest_ms)}, {deadline}"
    )


def plan_line(kind: str, outcome: str, message: str, record: QueryRecord | None) -> str:
    """One line on a plan (``kind``: ``"plan"`` or ``"re-plan"``) that was not taken: its
    ``outcome`` (late, failed, rejected), the client's ``message`` and the query's numbers."""
    if message.startswith(f"{outcome}: "):
        message = message[len(outcome) + 2 :]
    why = f" ({message})" if message else ""
    return f"{kind} {outcome}{why}: {query_numbers(record)}"


def status_line(
    *,
    elapsed_s: float,
    counters: ClientCounters,
    late_ticks: int,
    alpha: float,
    last_query: QueryRecord | None,
    mode: str = "assist",
) -> str:
    """The operator's status line: ticks, late ticks, throws, plans accepted/late/failed, the
    last query's solve time against its deadline, and alpha."""
    c = counters
    text = (
        f"teleop {elapsed_s:6.1f} s: ticks {c.ticks} ({late_ticks} late), throws "
        f"{c.throws_detected}, plans {c.plans_accepted} accepted / {c.plans_late} late / "
        f"{c.plans_failed} failed / {c.plans_rejected} rejected"
    )
    if c.replans_requested:
        text += f", re-plans {c.replans_accepted} of {c.replans_requested} taken"
    if mode == "assist":
        text += ", last plan: " + _last_query(last_query)
    alpha_text = f"{alpha:.2f}" if math.isfinite(alpha) else "-"
    return f"{text}, alpha {alpha_text}"


def _last_query(record: QueryRecord | None) -> str:
    if record is None:
        return "none yet"
    deadline = _ms(record.deadline_ms)
    if not record.got_reply:
        return f"no reply within {deadline}"
    if record.is_error_reply:
        return f"error reply after {_ms(record.roundtrip_ms)} of {deadline}"
    return (
        f"solve {_ms(record.solve_ms)}, round trip {_ms(record.roundtrip_ms)} of {deadline} "
        f"({record.status})"
    )
