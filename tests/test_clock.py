"""Clocks, the rate limiter and the real-time setup: lock-step on fake time, no timed asserts.

The real clock's waiting logic is driven by an injected time source and sleep (``SimulatedOS``)
so that its spin margin, its refusal to sleep a negative time and its oversleep accounting are
checked exactly; how fast the real machine wakes up is a benchmark (``throwopt bench teleop``),
not a test.
"""

from __future__ import annotations

import gc
import logging
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from throwopt.errors import ConfigError
from throwopt.teleop import clock as clock_module
from throwopt.teleop.clock import (
    DEFAULT_SPIN_S,
    Clock,
    FakeClock,
    MonotonicClock,
    RateLimiter,
    RealtimeSettings,
    realtime_section,
)


class SimulatedOS:
    """A time source [s] that costs ``read_cost_s`` per read, and an OS sleep that overshoots
    by ``oversleep_s``; it records every sleep request."""

    def __init__(self, start_s: float = 100.0, *, read_cost_s: float = 1e-6, oversleep_s=0.0):
        self.t_s = start_s
        self.read_cost_s = read_cost_s
        self.oversleep_s = oversleep_s
        self.sleeps: list[float] = []
        self.reads = 0

    def time(self) -> float:
        self.reads += 1
        self.t_s += self.read_cost_s
        return self.t_s

    def sleep(self, duration_s: float) -> None:
        if duration_s < 0.0:
            raise ValueError(f"sleep length must be non-negative, got {duration_s}")
        self.sleeps.append(duration_s)
        self.t_s += duration_s + self.oversleep_s


def _clock(os_: SimulatedOS, spin_s: float) -> MonotonicClock:
    return MonotonicClock(spin_s, time_fn=os_.time, sleep_fn=os_.sleep)


# ------------------------------------------------------------------------------ FakeClock
def test_fake_clock_moves_only_when_told_and_never_back() -> None:
    clock = FakeClock(1.0)
    assert clock.now_s() == 1.0
    clock.advance(0.25)
    assert clock.now_s() == pytest.approx(1.25, abs=1e-15)
    clock.sleep_until(1.0)  # in the past: no change
    assert clock.now_s() == pytest.approx(1.25, abs=1e-15)
    clock.sleep_until(2.0)
    assert clock.now_s() == 2.0
    with pytest.raises(ConfigError):
        clock.set(1.5)
    with pytest.raises(ConfigError):
        clock.advance(-0.1)


def test_both_clocks_satisfy_the_protocol() -> None:
    assert isinstance(FakeClock(), Clock)
    assert isinstance(MonotonicClock(), Clock)


# ------------------------------------------------------------------------- MonotonicClock
def test_monotonic_clock_sleeps_until_the_spin_margin_then_spins_to_the_target() -> None:
    os_ = SimulatedOS(read_cost_s=2e-6)
    clock = _clock(os_, spin_s=0.001)
    target = os_.t_s + 0.010
    clock.sleep_until(target)
    assert len(os_.sleeps) == 1
    # the OS sleep ends spin_s before the target (less the one clock read it cost)
    assert os_.sleeps[0] == pytest.approx(0.009, abs=3e-6)
    # then ~1 ms of spinning at 2 us a read: about 500 reads, ending at or just past the target
    assert os_.reads > 400, f"spun only {os_.reads} reads"
    assert target <= os_.t_s < target + 2.1e-6
    assert 0.0 <= clock.last_wake_error_s < 2.1e-6
    assert clock.wait_count == 1 and clock.overslept_count == 0


def test_a_target_inside_the_spin_margin_is_spun_without_an_os_sleep() -> None:
    os_ = SimulatedOS(read_cost_s=1e-5)
    clock = _clock(os_, spin_s=0.002)
    target = os_.t_s + 0.0015
    clock.sleep_until(target)
    assert os_.sleeps == []
    assert os_.t_s >= target


def test_a_past_target_returns_at_once_without_sleeping_or_spinning() -> None:
    os_ = SimulatedOS()
    clock = _clock(os_, spin_s=0.001)
    clock.sleep_until(os_.t_s - 0.5)
    assert os_.sleeps == []
    assert os_.reads == 1
    assert clock.wait_count == 0 and clock.last_wake_error_s == 0.0


def test_spin_zero_is_a_plain_os_sleep() -> None:
    os_ = SimulatedOS(read_cost_s=1e-6)
    clock = _clock(os_, spin_s=0.0)
    target = os_.t_s + 0.004
    clock.sleep_until(target)
    assert os_.sleeps == [pytest.approx(0.004, abs=2e-6)]
    assert os_.reads <= 3  # no spinning loop


def test_an_os_sleep_that_overshoots_is_counted_and_its_error_kept() -> None:
    os_ = SimulatedOS(oversleep_s=0.003)  # the OS wakes 3 ms late: past the 1 ms margin
    clock = _clock(os_, spin_s=0.001)
    target = os_.t_s + 0.010
    clock.sleep_until(target)
    assert clock.overslept_count == 1
    assert clock.last_wake_error_s == pytest.approx(0.002, abs=5e-6)
    # an overshoot inside the margin is absorbed by the spin: not counted
    os_.oversleep_s = 0.0005
    clock.sleep_until(os_.t_s + 0.010)
    assert clock.overslept_count == 1 and clock.wait_count == 2
    assert clock.last_wake_error_s < 2e-6


@settings(max_examples=200, deadline=None)
@given(
    remaining_s=st.floats(-0.05, 0.05),
    spin_s=st.floats(0.0, 0.005),
    oversleep_s=st.floats(0.0, 0.01),
)
def test_the_clock_never_sleeps_a_negative_time_and_never_returns_early(
    remaining_s: float, spin_s: float, oversleep_s: float
) -> None:
    os_ = SimulatedOS(read_cost_s=5e-5, oversleep_s=oversleep_s)
    clock = _clock(os_, spin_s=spin_s)
    target = os_.t_s + remaining_s
    clock.sleep_until(target)  # SimulatedOS.sleep raises on a negative length
    assert all(d > 0.0 for d in os_.sleeps), os_.sleeps
    assert len(os_.sleeps) <= 1
    assert os_.t_s >= target
    assert clock.last_wake_error_s >= 0.0


def test_the_default_spin_margin_and_bad_margins() -> None:
    assert MonotonicClock().spin_s == DEFAULT_SPIN_S == 0.001
    for bad in (-1e-3, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="spin_s"):
            MonotonicClock(bad)


def test_the_real_clock_never_returns_before_its_target() -> None:
    clock = MonotonicClock()
    target = clock.now_s() + 0.002
    clock.sleep_until(target)
    assert clock.now_s() >= target  # order only: how late it wakes is a benchmark


# ---------------------------------------------------------------------------- RateLimiter
def test_rate_limiter_paces_on_a_fixed_grid() -> None:
    clock = FakeClock(0.0)
    limiter = RateLimiter(100.0, clock)
    for k in range(1, 51):
        clock.advance(0.003)  # work takes 3 ms
        assert limiter.sleep() == 0.0
        assert clock.now_s() == pytest.approx(0.01 * k, abs=1e-12)
        assert limiter.last_work_s == pytest.approx(0.003, abs=1e-12)
        assert limiter.last_wake_error_s == 0.0
    assert limiter.late_count == 0
    assert limiter.tick_count == 50


def test_rate_limiter_counts_and_logs_late_iterations(caplog: pytest.LogCaptureFixture) -> None:
    clock = FakeClock(0.0)
    limiter = RateLimiter(100.0, clock, tolerance_s=0.0005, name="test loop")
    clock.advance(0.004)
    limiter.sleep()  # on time, now at 0.01
    clock.advance(0.012)  # this iteration ends 2 ms after its tick at 0.02
    with caplog.at_level(logging.WARNING, logger="throwopt.teleop.clock"):
        lateness = limiter.sleep()
    assert lateness == pytest.approx(0.002, abs=1e-12)
    assert limiter.late_count == 1
    assert limiter.last_work_s == pytest.approx(0.012, abs=1e-12)
    assert any("test loop is late" in r.getMessage() for r in caplog.records)
    # the next tick stays on the grid: 0.03
    assert limiter.next_tick_s == pytest.approx(0.03, abs=1e-12)
    # late by more than a whole period: the missed ticks are skipped, not burst
    clock.advance(0.035)  # now 0.057, tick was 0.03
    limiter.sleep()
    assert limiter.skipped_ticks == 2
    assert clock.now_s() == pytest.approx(0.057, abs=1e-12)  # runs at once...
    assert limiter.next_tick_s == pytest.approx(0.06, abs=1e-12)  # ...then back on the grid
    assert limiter.max_lateness_s == pytest.approx(0.027, abs=1e-12)


def test_lateness_within_tolerance_is_not_counted_and_warnings_are_rate_limited(
    caplog: pytest.LogCaptureFixture,
) -> None:
    clock = FakeClock(0.0)
    limiter = RateLimiter(100.0, clock, tolerance_s=0.001, warn_interval_s=1.0, name="w")
    clock.advance(0.0109)  # 0.9 ms late: tolerated
    limiter.sleep()
    assert limiter.late_count == 0 and limiter.last_lateness_s == pytest.approx(9e-4, abs=1e-12)
    with caplog.at_level(logging.WARNING, logger="throwopt.teleop.clock"):
        for _ in range(20):  # 20 late iterations within 0.4 s: one warning
            clock.advance(0.015)
            limiter.sleep()
    assert limiter.late_count == 20
    assert sum("w is late" in r.getMessage() for r in caplog.records) == 1


def test_the_limiter_reports_the_clocks_wake_error_apart_from_the_work() -> None:
    os_ = SimulatedOS(read_cost_s=1e-7, oversleep_s=0.004)  # a machine that wakes 4 ms late
    clock = _clock(os_, spin_s=0.001)
    limiter = RateLimiter(100.0, clock)
    os_.t_s += 0.002  # 2 ms of work
    limiter.sleep()
    assert limiter.last_work_s == pytest.approx(0.002, abs=1e-6)
    assert limiter.last_wake_error_s == pytest.approx(0.003, abs=1e-6)  # 4 ms - 1 ms spin
    assert limiter.late_count == 0  # the OS's lateness is not the iteration's


def test_reset_reanchors_the_grid_and_the_work_timer() -> None:
    clock = FakeClock(0.0)
    limiter = RateLimiter(50.0, clock)
    clock.advance(1.0)
    limiter.reset()
    assert limiter.next_tick_s == pytest.approx(1.02, abs=1e-12)
    assert limiter.remaining_s() == pytest.approx(0.02, abs=1e-12)
    clock.advance(0.005)
    assert limiter.sleep() == 0.0
    assert limiter.last_work_s == pytest.approx(0.005, abs=1e-12)
    assert limiter.skipped_ticks == 0


def test_rate_limiter_rejects_bad_settings() -> None:
    for rate in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="rate_hz"):
            RateLimiter(rate, FakeClock())
    with pytest.raises(ConfigError, match="tolerance_s"):
        RateLimiter(100.0, FakeClock(), tolerance_s=-1e-3)
    with pytest.raises(ConfigError, match="warn_interval_s"):
        RateLimiter(100.0, FakeClock(), warn_interval_s=float("nan"))


def test_rate_limiter_defaults_to_the_spinning_monotonic_clock() -> None:
    limiter = RateLimiter(100.0)
    assert isinstance(limiter.clock, MonotonicClock)
    assert limiter.clock.spin_s == DEFAULT_SPIN_S


# ------------------------------------------------------------------------- real-time setup
def test_realtime_section_freezes_and_disables_gc_then_restores() -> None:
    was_enabled = gc.isenabled()
    frozen_before = gc.get_freeze_count()
    try:
        gc.enable()
        with realtime_section(RealtimeSettings(freeze_gc=True, disable_gc=True)) as status:
            assert not gc.isenabled()
            assert gc.get_freeze_count() > 0
            assert status.is_gc_frozen and status.is_gc_disabled
            assert status.refused == () and status.fifo_priority is None
        assert gc.isenabled()
        assert gc.get_freeze_count() <= frozen_before
    finally:
        if not was_enabled:
            gc.disable()


def test_refused_fifo_and_affinity_are_logged_and_the_section_still_runs(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(clock_module.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(clock_module.os, "sched_setaffinity", refuse)
    ran = False
    with caplog.at_level(logging.WARNING, logger="throwopt.teleop.clock"):
        with realtime_section(
            RealtimeSettings(cpus=(0,), fifo_priority=50, freeze_gc=False)
        ) as status:
            ran = True
    assert ran
    assert status.fifo_priority is None
    assert len(status.refused) == 2
    assert any("SCHED_FIFO" in m for m in status.refused)
    assert any("sched_setaffinity" in m for m in status.refused)
    assert sum("refused" in r.getMessage() for r in caplog.records) == 2


def test_granted_fifo_is_undone_after_the_section(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[int, int]] = []
    monkeypatch.setattr(clock_module.os, "sched_getscheduler", lambda pid: os.SCHED_OTHER)
    monkeypatch.setattr(clock_module.os, "sched_getparam", lambda pid: os.sched_param(0))
    monkeypatch.setattr(
        clock_module.os,
        "sched_setscheduler",
        lambda pid, policy, param: calls.append((policy, param.sched_priority)),
    )
    with realtime_section(RealtimeSettings(fifo_priority=42, freeze_gc=False)) as status:
        assert status.fifo_priority == 42
        assert calls == [(os.SCHED_FIFO, 42)]
    assert calls == [(os.SCHED_FIFO, 42), (os.SCHED_OTHER, 0)]


def test_pinning_to_the_current_cpus_is_reported_and_restored() -> None:
    cpus = tuple(sorted(os.sched_getaffinity(0)))
    with realtime_section(RealtimeSettings(cpus=cpus[:1], freeze_gc=False)) as status:
        assert status.cpus == cpus[:1]
        assert tuple(sorted(os.sched_getaffinity(0))) == cpus[:1]
    assert tuple(sorted(os.sched_getaffinity(0))) == cpus


def test_bad_realtime_settings_are_refused() -> None:
    with pytest.raises(ConfigError, match="fifo_priority"):
        RealtimeSettings(fifo_priority=0)
    with pytest.raises(ConfigError, match="fifo_priority"):
        RealtimeSettings(fifo_priority=100)
    with pytest.raises(ConfigError, match="cpus"):
        RealtimeSettings(cpus=())
    with pytest.raises(ConfigError, match="cpus"):
        RealtimeSettings(cpus=(-1,))
