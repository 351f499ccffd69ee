"""The stall probe beside the Zenoh benchmark (throwopt.benchmarks.stalls)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from throwopt.benchmarks.stalls import Stall, StallProbe, stall_summary, touched


def test_touched_is_overlap_of_open_intervals():
    stalls = [Stall(1.0, 0.5), Stall(3.0, 0.01)]
    intervals = [
        (0.0, 0.9),  # before
        (0.9, 1.1),  # into the first
        (1.2, 1.3),  # inside it
        (1.5, 2.0),  # starts where it ends: not touched
        (0.5, 1.0),  # ends where it starts: not touched
        (2.9, 3.2),  # around the second
        (4.0, 5.0),  # after both
    ]
    assert touched(intervals, stalls) == [False, True, True, False, False, True, False]
    assert touched(intervals, []) == [False] * len(intervals)


def test_stall_summary():
    summary = stall_summary([Stall(0.0, 0.010), Stall(1.0, 0.030)], duration_s=2.0)
    assert summary["count"] == 2
    assert summary["total_ms"] == pytest.approx(40.0)
    assert summary["max_ms"] == pytest.approx(30.0)
    assert summary["share"] == pytest.approx(0.02)
    assert stall_summary([], 1.0) == {"count": 0, "total_ms": 0.0, "max_ms": 0.0, "share": 0.0}


@pytest.mark.slow
def test_the_probe_sees_a_process_that_is_not_run():
    """Stopping the probe process (SIGSTOP) for 150 ms is what a stalled machine does to it:
    it must report one stall at least that long, inside the stopped interval."""
    with StallProbe() as probe:
        pid = probe.pid
        assert pid is not None
        time.sleep(0.05)
        stopped_s = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.15)
        os.kill(pid, signal.SIGCONT)
        resumed_s = time.monotonic()
        time.sleep(0.05)
    assert probe.pid is None
    # (the machine may stall on its own as well: only the stalls around the stop count here)
    long = [
        s
        for s in probe.stalls
        if s.duration_s >= 0.12 and s.start_s < resumed_s and stopped_s - 0.01 < s.end_s
    ]
    assert len(long) == 1, probe.stalls
    # the probe was due at most one period before it was stopped, and ran again once resumed
    assert stopped_s - probe.period_s - 0.005 <= long[0].start_s <= stopped_s + 0.01
    assert resumed_s - 0.01 <= long[0].end_s <= resumed_s + 0.1
    assert touched([(stopped_s, resumed_s)], probe.stalls) == [True]


@pytest.mark.slow
def test_probe_arguments_and_restart():
    with pytest.raises(ValueError, match="period_s"):
        StallProbe(period_s=0.0)
    with pytest.raises(ValueError, match="threshold_s"):
        StallProbe(threshold_s=float("nan"))
    probe = StallProbe()
    assert probe.stop() == []  # never started: nothing, no error
    probe.start()
    try:
        with pytest.raises(RuntimeError, match="already running"):
            probe.start()
    finally:
        probe.stop()
    assert probe.pid is None


@pytest.mark.slow
def test_the_probe_keeps_measuring_past_a_full_pipe():
    """The probe's lines were read only at stop: after 64 KiB (~1600 stalls) it blocked on
    its pipe and measured nothing more. Every wake-up counts as a stall here (a threshold of
    1 ns), ~40 bytes a line, some 2000 a second."""
    with StallProbe(period_s=0.0005, threshold_s=1e-9) as probe:
        time.sleep(2.5)
    assert len(probe.stalls) > 3000, len(probe.stalls)
    # in time order and inside the run
    starts = [s.start_s for s in probe.stalls]
    assert starts == sorted(starts)
    # (the probe runs on for a moment after stop() has noted the time and signalled it)
    assert probe.started_s - 1.0 < starts[0] and starts[-1] < probe.stopped_s + 0.5
