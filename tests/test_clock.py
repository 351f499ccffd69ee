"""Clocks and the rate limiter: lock-step on a fake clock, one short real-clock check."""

from __future__ import annotations

import logging

import pytest

from throwopt.clock import FakeClock, MonotonicClock, RateLimiter
from throwopt.errors import ConfigError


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


def test_rate_limiter_paces_on_a_fixed_grid() -> None:
    clock = FakeClock(0.0)
    limiter = RateLimiter(100.0, clock)
    for k in range(1, 51):
        clock.advance(0.003)  # work takes 3 ms
        assert limiter.sleep() == 0.0
        assert clock.now_s() == pytest.approx(0.01 * k, abs=1e-12)
    assert limiter.late_count == 0
    assert limiter.tick_count == 50


def test_rate_limiter_counts_and_logs_late_iterations(caplog: pytest.LogCaptureFixture) -> None:
    clock = FakeClock(0.0)
    limiter = RateLimiter(100.0, clock, tolerance_s=0.0005, name="test loop")
    clock.advance(0.004)
    limiter.sleep()  # on time, now at 0.01
    clock.advance(0.012)  # this iteration ends 2 ms after its tick at 0.02
    with caplog.at_level(logging.WARNING, logger="throwopt.clock"):
        lateness = limiter.sleep()
    assert lateness == pytest.approx(0.002, abs=1e-12)
    assert limiter.late_count == 1
    assert any("test loop is late" in r.getMessage() for r in caplog.records)
    # the next tick stays on the grid: 0.03
    assert limiter.next_tick_s == pytest.approx(0.03, abs=1e-12)
    # late by more than a whole period: the missed ticks are skipped, not burst
    clock.advance(0.035)  # now 0.057, tick was 0.03
    limiter.sleep()
    assert limiter.skipped_ticks == 2
    assert clock.now_s() == pytest.approx(0.057, abs=1e-12)  # runs at once...
    assert limiter.next_tick_s == pytest.approx(0.06, abs=1e-12)  # ...then back on the grid


def test_rate_limiter_rejects_bad_rates() -> None:
    for rate in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError):
            RateLimiter(rate, FakeClock())


def test_monotonic_clock_sleeps_until_the_target() -> None:
    clock = MonotonicClock(spin_s=0.0005)
    start = clock.now_s()
    target = start + 0.003
    clock.sleep_until(target)
    end = clock.now_s()
    assert end >= target
    assert end - target < 0.002, f"woke {1e3 * (end - target):.3f} ms late"
