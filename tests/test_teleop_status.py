"""What the operator reads: the teleop program's status lines and plan lines from a real run
against a slow planner service, and the service's own lines on the replies it sent late."""

from __future__ import annotations

import dataclasses
import json
import logging
import re

import pytest
from service_doubles import (
    FAILED_AZIMUTH_DEG,
    FakePlanner,
    ServiceProcess,
    endpoint,
    free_port,
    in_process_planner,
    planner_process,
    wait_until_served,
)
from test_statusline import parse_status

from throwopt.net.planclient import ZenohPlanner
from throwopt.net.transport import PLAN_KEY
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import PlanStatus
from throwopt.teleop.config import ClientConfig

pytestmark = pytest.mark.timeout(180)

#: The slow planner's delay before each solve [ms]: longer than the client's 10 ms deadline.
DELAY_MS = 40.0
_CLIENT = ClientConfig()
#: The longest a plan's reply is awaited [ms]: the deadline, rounded up to the due tick, and the
#: ticks a late plan may still join at.
WAIT_LIMIT_MS = 1e3 * (_CLIENT.deadline_s + (1 + _CLIENT.late_join_ticks) * _CLIENT.period_s)


@pytest.mark.slow
def test_a_live_run_says_its_counts_every_second_and_each_late_plan_with_its_numbers(
    tmp_path,
) -> None:
    planner_port = free_port()
    planner = planner_process(planner_port, "--test-delay-ms", f"{DELAY_MS:g}")
    teleop = None
    try:
        planner.wait_event("ready", 60.0)
        summary_path = tmp_path / "summary.json"
        teleop = ServiceProcess(
            [
                "teleop",
                "--source",
                "synthetic",
                "--seed",
                "11",
                "--duration",
                "7",
                "--connect",
                endpoint(planner_port),
                "--listen",
                endpoint(free_port()),
                "--warm-up-s",
                "3",
                "--summary-json",
                str(summary_path),
            ]
        )
        teleop.wait_event("stopped", 120.0)
        # it ends by itself after its "stopped" line (a SIGTERM now could land in its exit);
        # 3: a motor fault (a stalled machine starves the simulated motors): the lines still
        # say the counts
        assert teleop.process.wait(timeout=60.0) in (0, 3)
    finally:
        if teleop is not None:
            teleop.kill()
        code = planner.terminate()
    assert code == 0
    summary = json.loads(summary_path.read_text())
    counters = summary["counters"]
    lines = [line.rstrip("\n") for line in teleop.stderr]
    statuses = [parse_status(line) for line in lines if line.startswith("teleop ")]
    # one line a second of the 7 s run, and the last counts at the end
    assert 7 <= len(statuses) <= 9, "\n".join(lines[-30:])
    elapsed = [float(s["elapsed"]) for s in statuses]
    assert elapsed[0] == 0.0 and all(
        b - a >= 0.99 for a, b in zip(elapsed[:-2], elapsed[1:-1], strict=True)
    )
    last = statuses[-1]
    assert int(last["ticks"]) == counters["ticks"] == summary["ticks"]
    assert int(last["late_ticks"]) == summary["late_ticks"]
    assert int(last["throws"]) == counters["throws_detected"]
    assert int(last["late"]) == counters["plans_late"]
    for field, name in (("accepted", "accepted"), ("failed", "failed"), ("rejected", "rejected")):
        assert int(last[field]) == counters[f"plans_{name}"]
    ticks = [int(s["ticks"]) for s in statuses]
    assert ticks == sorted(ticks)
    # every late plan is one line with the deadline it had; its query got no reply in time
    late = [line for line in lines if "throwopt.services.teleop: plan late" in line]
    assert len(late) == counters["plans_late"], "\n".join(lines)
    for line in late:
        deadline = re.search(r"deadline ([\d.]+) ms$", line)
        assert deadline is not None, line
        # the reply is awaited until the plan's due tick (at most a tick after the 10 ms
        # deadline) and the late-join tick after it (ClientConfig.late_join_ticks)
        assert 0.0 < float(deadline.group(1)) <= WAIT_LIMIT_MS + 1e-9, line
        assert "no reply" in line, line
    # the service said each reply it sent after its deadline, with the solve's time
    service_lines = "".join(planner.stderr)
    serve = [float(v) for v in re.findall(r"solve and encode ([\d.]+) ms", service_lines)]
    assert len(serve) >= min(5, counters["plans_late"]), service_lines
    assert all(v >= DELAY_MS for v in serve), service_lines


@pytest.mark.slow
def test_a_late_reply_is_logged_with_its_queue_and_solve_times(caplog) -> None:
    caplog.set_level(logging.WARNING, logger="throwopt.services.planner")
    with in_process_planner(FakePlanner, workers=1, test_delay_s=DELAY_MS / 1e3) as (_, client):
        planner = ZenohPlanner(client, timeout_s=1.0)
        wait_until_served(planner)
        request = PlanRequest(10.0, 20.0, 5.0, timeout_ms=10.0)
        assert planner.plan(request, timeout_s=0.5).status is PlanStatus.TIMEOUT
    lines = [r.getMessage() for r in caplog.records if "late reply" in r.getMessage()]
    assert len(lines) == 1, [r.getMessage() for r in caplog.records]
    match = re.search(
        r"late reply, ([\d.]+) ms after its arrival \(its timeout_ms 10.0\): queued ([\d.]+) "
        r"ms, solve and encode ([\d.]+) ms",
        lines[0],
    )
    assert match is not None, lines[0]
    total_ms, queued_ms, serve_ms = map(float, match.groups())
    assert serve_ms >= DELAY_MS and total_ms == pytest.approx(queued_ms + serve_ms, abs=0.11)
    assert any(": error reply planner_timeout: " in r.getMessage() for r in caplog.records)


@pytest.mark.slow
def test_the_service_logs_each_error_reply_with_its_code_and_sums_them_at_the_end(caplog) -> None:
    caplog.set_level(logging.WARNING, logger="throwopt.services.planner")
    failed = PlanRequest(FAILED_AZIMUTH_DEG, 20.0, 5.0, timeout_ms=500.0)
    with in_process_planner(FakePlanner, first_per_kind=2) as (service, client):
        planner = ZenohPlanner(client, timeout_s=1.0)
        wait_until_served(planner)
        for _ in range(3):
            assert planner.plan(failed).status is PlanStatus.FAILED
        replies = list(client.get(PLAN_KEY, payload=b"{not json", timeout=2.0))
        assert len(replies) == 1 and replies[0].err is not None
        assert planner.plan(dataclasses.replace(failed, azimuth_deg=5.0)).status.is_usable
    messages = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    failed_lines = [m for m in messages if ": error reply planner_failed: " in m]
    assert len(failed_lines) == 2, messages  # the first two, the third only in the summary
    assert any(": error reply malformed: " in m for m in messages), messages
    summary = [m for m in messages if " queries, " in m]
    assert len(summary) == 1, messages
    assert "4 error replies (malformed 1, planner_failed 3)" in summary[0], summary[0]
    assert "; 1 of those not logged one by one" in summary[0]
    assert service.stats.by_code == {"malformed": 1, "planner_failed": 3}
