"""``throwopt demo`` end to end in a short mode: planner and teleop as separate processes over
Zenoh on 127.0.0.1, the experiment planned over Zenoh, the report; and Ctrl-C stops every child."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from service_doubles import cli_popen

pytestmark = [pytest.mark.timeout(150), pytest.mark.slow]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie counts as gone
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _demo(out: Path, *extra: str) -> subprocess.Popen[str]:
    return cli_popen(
        [
            "demo",
            "--out",
            str(out),
            "--planner-factory",
            "demo_planner:DoublePlanner",
            "--planner-latency-ms",
            "2",
            *extra,
        ],
        merge_stderr=True,
        preexec_fn=_as_in_a_terminal,
    )


def _as_in_a_terminal() -> None:
    """Ctrl-C reaches the demo as in a terminal: a shell starts background jobs (``nohup pytest
    &``) with SIGINT ignored, the children inherit that, and Python then raises no
    KeyboardInterrupt (the demo would run to its end)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _pids(text: str) -> list[int]:
    return [int(p) for p in re.findall(r"pid (\d+)", text)]


def test_demo_short_mode_leaves_a_report_and_no_process(tmp_path) -> None:
    out = tmp_path / "demo-out"
    start = time.monotonic()
    demo = _demo(out, "--live-s", "4", "--trials", "1", "--recorded", "1")
    try:
        stdout, _ = demo.communicate(timeout=140)
    finally:
        if demo.poll() is None:
            demo.kill()
    elapsed = time.monotonic() - start
    assert demo.returncode == 0, stdout[-3000:]
    assert "[1/4] planner service" in stdout and "[4/4] report" in stdout
    assert "summary" in stdout and "report:" in stdout
    pids = _pids(stdout)
    assert len(pids) == 3, stdout  # the live run's planner service, the teleop client, the
    # experiment's planner service
    assert not any(_alive(p) for p in pids), "a child outlived the demo"
    report = (out / "report.md").read_text()
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 4, pngs
    for png in pngs:
        assert png.stat().st_size > 10_000, png
        assert f"]({png.name})" in report
    assert "## The live run" in report
    # what became of the live throws, in the numbers the client counted
    live = json.loads((out / "demo.json").read_text())["live"]["counters"]
    assert (
        f"{live['throws_detected']} throw(s) detected, {live['plans_accepted']} plan(s) "
        f"accepted. Of the plan requests, {live['plans_late']} were not back" in report
    )
    assert "planned over Zenoh by a second planner service (pid" in report
    # the live run is a check of its own: its share in the headline and the checks
    demo_json = json.loads((out / "demo.json").read_text())
    throws, accepted = live["throws_detected"], live["plans_accepted"]
    share = min(accepted, throws) / throws if throws else None
    check = demo_json["live"]["check"]
    assert check["value"] == share and check["holds"] is (share is not None and share >= 0.9)
    headline = (
        f"live run: {min(accepted, throws)} of {throws} detected throws assisted"
        if throws
        else "live run: no throw detected, none assisted"
    )
    assert headline in stdout, stdout[-3000:]
    assert "| live_throws_assisted |" in report
    experiment_holds = all(c["holds"] for c in demo_json["summary"]["checks"].values())
    all_hold = "checks: all hold" in stdout
    assert all_hold is (experiment_holds and check["holds"]), stdout[-2000:]
    if not check["holds"]:
        assert re.search(r"checks not holding: .*live_throws_assisted", stdout), stdout[-2000:]
    # the live run's two programs asked for real-time priority; the report says what they got
    from test_realtime import _os_allows_fifo

    got = demo_json["live"]["realtime"]
    allowed = _os_allows_fifo(30)
    assert got["teleop"]["mode"] == got["planner"]["mode"] == "auto"
    assert got["teleop"]["priority"] == (30 if allowed else None), got
    assert got["planner"]["priority"] == (20 if allowed else None), got
    assert demo_json["live"]["cpu_s"]["teleop"] > 0.0
    assert demo_json["live"]["cpu_s"]["planner"] > 0.0
    assert "Scheduling: the teleop client ran at " in report
    print(f"short demo in {elapsed:.1f} s")


def test_ctrl_c_stops_every_child(tmp_path) -> None:
    demo = _demo(tmp_path / "out", "--live-s", "30", "--trials", "1", "--recorded", "0")
    seen = ""
    try:
        deadline = time.monotonic() + 90
        assert demo.stdout is not None
        while time.monotonic() < deadline:
            line = demo.stdout.readline()
            seen += line
            if "[2/4] teleop client" in line or not line:
                break
        pids = _pids(seen)
        assert len(pids) == 2, seen
        demo.send_signal(signal.SIGINT)
        rest, _ = demo.communicate(timeout=40)
    finally:
        if demo.poll() is None:
            demo.kill()
    assert demo.returncode == 130, seen + rest
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids), f"children {pids} still running after Ctrl-C"
