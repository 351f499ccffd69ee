"""The teleop program's status line and plan lines, and the planner service's reply log: each
number in the text is the number it stands for."""

from __future__ import annotations

import logging
import math
import re

import pytest

from throwopt.services.replylog import ReplyLog
from throwopt.services.statusline import (
    QueryLog,
    QueryRecord,
    plan_line,
    query_numbers,
    status_line,
)
from throwopt.teleop.counters import ClientCounters

STATUS = re.compile(
    r"teleop +(?P<elapsed>[\d.]+) s: ticks (?P<ticks>\d+) \((?P<late_ticks>\d+) late\), throws "
    r"(?P<throws>\d+), plans (?P<accepted>\d+) accepted / (?P<late>\d+) late / (?P<failed>\d+) "
    r"failed / (?P<rejected>\d+) rejected(?:, re-plans (?P<replans_taken>\d+) of "
    r"(?P<replans>\d+) taken)?, last plan: (?P<last>.*), alpha (?P<alpha>[-\d.]+)$"
)


def parse_status(line: str) -> dict[str, str]:
    """The fields of one status line (fails on a line of another shape)."""
    match = STATUS.match(line)
    assert match is not None, f"not a status line: {line!r}"
    return match.groupdict()


def test_the_status_line_says_each_counter_and_the_last_query() -> None:
    counters = ClientCounters(
        ticks=1201,
        throws_detected=7,
        plans_accepted=5,
        plans_late=3,
        plans_failed=2,
        plans_rejected=1,
        replans_requested=4,
        replans_accepted=3,
    )
    last = QueryRecord(
        10.0, 10.0, roundtrip_ms=7.75, solve_ms=5.25, status="ok", got_reply=True, server="p"
    )
    line = status_line(
        elapsed_s=12.04, counters=counters, late_ticks=13, alpha=0.625, last_query=last
    )
    fields = parse_status(line)
    assert fields == {
        "elapsed": "12.0",
        "ticks": "1201",
        "late_ticks": "13",
        "throws": "7",
        "accepted": "5",
        "late": "3",
        "failed": "2",
        "rejected": "1",
        "replans_taken": "3",
        "replans": "4",
        "last": "solve 5.2 ms, round trip 7.8 ms of 10.0 ms (ok)",
        "alpha": "0.62",
    }, line


@pytest.mark.parametrize(
    ("record", "says"),
    [
        (None, "none yet"),
        (QueryRecord(1.0, 12.5, roundtrip_ms=12.9, status="timeout"), "no reply within 12.5 ms"),
        (
            QueryRecord(
                1.0, 10.0, roundtrip_ms=3.5, status="timeout", got_reply=True, is_error_reply=True
            ),
            "error reply after 3.5 ms of 10.0 ms",
        ),
    ],
)
def test_the_status_line_says_what_the_last_query_brought(record, says) -> None:
    line = status_line(
        elapsed_s=1.0, counters=ClientCounters(), late_ticks=0, alpha=math.nan, last_query=record
    )
    fields = parse_status(line)
    assert fields["last"] == says and fields["alpha"] == "-"
    assert fields["replans"] is None, "no re-plan part before a re-plan was asked for"


def test_a_manual_client_has_no_plan_part() -> None:
    line = status_line(
        elapsed_s=1.0,
        counters=ClientCounters(ticks=3),
        late_ticks=0,
        alpha=0.0,
        last_query=None,
        mode="manual",
    )
    assert "last plan" not in line and line.endswith("alpha 0.00")


def test_a_plan_line_splits_the_round_trip_into_solve_and_queue_and_transport() -> None:
    record = QueryRecord(
        2.0,
        10.0,
        roundtrip_ms=13.5,
        solve_ms=8.25,
        status="ok",
        got_reply=True,
        server="planner-a",
    )
    line = plan_line("plan", "late", "late: due at 2.020 s, arrived at 2.0215 s", record)
    assert line == (
        "plan late (due at 2.020 s, arrived at 2.0215 s): ok reply from planner-a: round trip "
        "13.5 ms = solve 8.2 ms + queue and transport 5.2 ms, deadline 10.0 ms"
    )
    numbers = [float(v) for v in re.findall(r"([\d.]+) ms", line.split(": ", 1)[1])]
    assert numbers[0] == pytest.approx(numbers[1] + numbers[2], abs=0.11)


def test_plan_lines_without_a_plan_reply_say_what_is_known() -> None:
    missing = QueryRecord(1.0, 9.5, roundtrip_ms=11.0, status="timeout")
    assert query_numbers(missing) == "no reply, gave up after 11.0 ms, deadline 9.5 ms"
    error = QueryRecord(
        1.0,
        10.0,
        roundtrip_ms=4.0,
        status="timeout",
        got_reply=True,
        is_error_reply=True,
        server="p",
        message="planner_timeout: no plan within 8 ms",
    )
    assert query_numbers(error) == (
        "error reply from p after 4.0 ms (planner_timeout: no plan within 8 ms), deadline 10.0 ms"
    )
    assert (
        query_numbers(QueryRecord(1.0, 10.0)) == "no reply yet (query still open), deadline 10.0 ms"
    )
    assert plan_line("re-plan", "failed", "", None) == "re-plan failed: no query on record"


def test_the_query_log_finds_the_plan_due_not_the_retry_sent_in_its_tick() -> None:
    log = QueryLog(size=3)
    log.sent(QueryRecord(1.00, 10.0))
    assert log.last_ended() is None
    log.ended(QueryRecord(1.00, 10.0, roundtrip_ms=11.0, status="timeout"))
    log.sent(QueryRecord(1.025, 10.0))  # the retry, sent during the tick at 1.02 s
    due = log.sent_before(1.02)
    assert due is not None and due.sent_s == 1.00 and due.roundtrip_ms == 11.0
    assert log.last_ended() is due
    assert log.sent_before(1.00) is None
    for k in range(4):  # the oldest go
        log.sent(QueryRecord(2.0 + k, 10.0))
    assert log.sent_before(1.5) is None


class FakeClock:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


def test_the_reply_log_logs_the_first_errors_of_each_code_then_sums_them(caplog) -> None:
    caplog.set_level(logging.INFO, logger="test.replylog")
    clock = FakeClock()
    replies = ReplyLog(
        logging.getLogger("test.replylog"),
        name="p1",
        first_per_kind=2,
        summary_interval_s=10.0,
        now_s=clock,
    )
    solves = [4.0, 9.0, 5.0, 6.0, 30.0]
    for _ in range(7):
        replies.query()
    for solve_ms in solves:
        replies.solved(solve_ms)
    replies.solved(math.nan)  # not a number: not a solve time
    for _ in range(2):
        replies.plan()
    for k in range(4):
        replies.error("busy", f"busy {k}")
    replies.error("planner_timeout", "no plan within 8 ms")
    replies.late(total_ms=12.25, queued_ms=2.0, serve_ms=10.25, timeout_ms=10.0)
    one_by_one = [r.getMessage() for r in caplog.records]
    assert one_by_one == [
        "p1: error reply busy: busy 0",
        "p1: error reply busy: busy 1",
        "p1: error reply planner_timeout: no plan within 8 ms",
        "p1: late reply, 12.2 ms after its arrival (its timeout_ms 10.0): queued 2.0 ms, "
        "solve and encode 10.2 ms",
    ]
    assert all(r.levelno == logging.WARNING for r in caplog.records)
    clock.t_s += 9.9
    assert replies.summary() is None, "the interval is not over"
    clock.t_s += 0.2
    level, text = replies.summary()
    assert level == logging.WARNING
    median = sorted(solves)[len(solves) // 2]
    assert text == (
        "p1: last 10.1 s: 7 queries, 2 plan replies, 5 error replies (busy 4, planner_timeout 1)"
        f", 1 late replies, solve p50 {median:.1f} ms, max {max(solves):.1f} ms (n=5); 2 of "
        "those not logged one by one"
    )
    # the next interval starts afresh: its first errors are logged again
    caplog.clear()
    replies.query()
    replies.error("busy", "busy again")
    assert [r.getMessage() for r in caplog.records] == ["p1: error reply busy: busy again"]
    clock.t_s += 10.0
    level, text = replies.summary()
    assert text.startswith("p1: last 10.0 s: 1 queries, 0 plan replies, 1 error replies (busy 1)")


def test_a_quiet_interval_is_info_and_an_empty_one_says_nothing() -> None:
    clock = FakeClock()
    replies = ReplyLog(logging.getLogger("test.replylog"), name="p", now_s=clock)
    replies.query()
    replies.plan()
    replies.solved(3.0)
    clock.t_s += 10.0
    level, text = replies.summary()
    assert level == logging.INFO and "0 error replies, 0 late replies" in text
    clock.t_s += 10.0
    assert replies.summary() is None
    assert replies.summary(force=True) is None
    assert not replies.log_summary(force=True)


class _Publisher:
    """Takes the ticks and statuses a :class:`TeleopService` publishes."""

    def __init__(self) -> None:
        self.ticks = 0

    def tick(self, report: object) -> None:
        self.ticks += 1

    def status(self, state: str, **details: object) -> None:
        pass


class _Client:
    """What :class:`TeleopService` reads of its client between ticks."""

    def __init__(self) -> None:
        from throwopt.teleop.config import ClientConfig

        self.counters = ClientCounters()
        self.config = ClientConfig()
        self.is_mocap_lost = False
        self.is_safe_state = False


class _Clock:
    def __init__(self) -> None:
        self.t_s = 50.0

    def now_s(self) -> float:
        return self.t_s

    def sleep_until(self, t_s: float) -> None:
        self.t_s = max(self.t_s, t_s)


def test_the_service_logs_the_due_plans_query_and_says_its_line_each_interval(caplog) -> None:
    from throwopt.services.teleop import TeleopService
    from throwopt.teleop.client import TickReport
    from throwopt.teleop.inflight import PlanOutcome

    caplog.set_level(logging.WARNING, logger="throwopt.services.teleop")
    queries = QueryLog()
    queries.sent(QueryRecord(50.00, 10.0))
    queries.ended(
        QueryRecord(50.00, 10.0, roundtrip_ms=14.0, solve_ms=9.5, status="ok", got_reply=True)
    )
    queries.sent(QueryRecord(50.0205, 10.0))  # the retry, sent in the tick at 50.02 s
    said: list[str] = []
    client = _Client()
    service = TeleopService(
        client,  # type: ignore[arg-type]
        _Publisher(),  # type: ignore[arg-type]
        _Clock(),
        say=said.append,
        status_line_s=0.5,
        queries=queries,
    )
    for k in range(120):
        t_s = 50.0 + 0.01 * k
        client.counters.ticks += 1
        outcome = PlanOutcome.LATE if k == 2 else None
        message = "late: due at 50.020 s, arrived at 50.0241 s" if k == 2 else ""
        service._on_tick(
            TickReport(t_s=t_s, output=None, plan_outcome=outcome, plan_message=message)
        )
    lines = [r.getMessage() for r in caplog.records]
    assert lines == [
        "plan late (due at 50.020 s, arrived at 50.0241 s): ok reply: round trip 14.0 ms = solve "
        "9.5 ms + queue and transport 4.5 ms, deadline 10.0 ms"
    ]
    assert [parse_status(line)["ticks"] for line in said] == ["1", "51", "101"]
    assert [parse_status(line)["elapsed"] for line in said] == ["0.0", "0.5", "1.0"]
    assert parse_status(said[-1])["last"] == "solve 9.5 ms, round trip 14.0 ms of 10.0 ms (ok)"
