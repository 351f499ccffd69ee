"""Monotonic clocks (real and fake) and a loop rate limiter that warns when late.

Logic in throwopt takes ``now_s`` or a :class:`Clock`; only a program's ``main()`` builds a
:class:`MonotonicClock`. Tests drive a :class:`FakeClock`, which advances only when told (or when
a rate limiter "sleeps" on it), so a loop runs in lock-step without any real waiting.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Protocol, runtime_checkable

from throwopt.errors import ConfigError

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["Clock", "FakeClock", "MonotonicClock", "RateLimiter"]


@runtime_checkable
class Clock(Protocol):
    """A monotonic time source [s] that can wait until a given time."""

    def now_s(self) -> float:
        """Current time [s] (arbitrary origin, never goes back)."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return when ``now_s() >= t_s`` (immediately if that time has passed)."""
        ...


class MonotonicClock:
    """The machine's monotonic clock (``time.perf_counter``).

    ``sleep_until`` sleeps with the OS until ``spin_s`` before the target, then busy-waits, so a
    100 Hz loop wakes within tens of microseconds of its tick instead of the OS timer slack.

    Args:
        spin_s: Final stretch spent busy-waiting [s] (0 disables spinning).
    """

    def __init__(self, spin_s: float = 0.0005) -> None:
        if not (math.isfinite(spin_s) and spin_s >= 0.0):
            raise ConfigError(f"spin_s={spin_s} must be a finite number >= 0 s")
        self.spin_s = spin_s

    def now_s(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t_s: float) -> None:
        remaining = t_s - time.perf_counter()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.perf_counter() < t_s:
            pass


class FakeClock:
    """A clock that moves only when told: ``advance``, ``set`` or ``sleep_until``.

    Args:
        start_s: Initial time [s].
    """

    def __init__(self, start_s: float = 0.0) -> None:
        if not math.isfinite(start_s):
            raise ConfigError(f"start_s={start_s} must be finite")
        self._now_s = float(start_s)

    def now_s(self) -> float:
        return self._now_s

    def advance(self, duration_s: float) -> None:
        """Move time forward by ``duration_s`` [s] (>= 0)."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ConfigError(f"duration_s={duration_s} must be finite and >= 0 s")
        self._now_s += float(duration_s)

    def set(self, t_s: float) -> None:
        """Jump to ``t_s`` [s]; refuses to go back (the clock is monotonic)."""
        if not (math.isfinite(t_s) and t_s >= self._now_s):
            raise ConfigError(f"t_s={t_s} must be finite and >= the current {self._now_s} s")
        self._now_s = float(t_s)

    def sleep_until(self, t_s: float) -> None:
        if t_s > self._now_s:
            self._now_s = float(t_s)


class RateLimiter:
    """Paces a loop at ``rate_hz`` on a clock, counting (and logging) late iterations.

    Call :meth:`sleep` at the end of each iteration. Ticks are on a fixed grid
    ``start + k / rate_hz``; an iteration that ends after its next tick plus ``tolerance_s`` is
    *late*: it is counted and logged (at most once per ``warn_interval_s``). A loop late by more
    than a whole period skips the missed ticks and re-anchors on the grid instead of bursting.

    Args:
        rate_hz: Loop rate [Hz] (> 0).
        clock: Where time comes from (default: :class:`MonotonicClock`).
        tolerance_s: Lateness that is not counted [s].
        warn_interval_s: Minimum time between two "late" log messages [s].
        name: Loop name used in log messages.
    """

    def __init__(
        self,
        rate_hz: float,
        clock: Clock | None = None,
        *,
        tolerance_s: float = 0.0005,
        warn_interval_s: float = 1.0,
        name: str = "loop",
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ConfigError(f"rate_hz={rate_hz} must be a finite number > 0 Hz")
        if not (math.isfinite(tolerance_s) and tolerance_s >= 0.0):
            raise ConfigError(f"tolerance_s={tolerance_s} must be finite and >= 0 s")
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.tolerance_s = tolerance_s
        self.warn_interval_s = warn_interval_s
        self.name = name
        self.tick_count = 0
        self.late_count = 0
        self.skipped_ticks = 0
        self.max_lateness_s = 0.0
        self.last_lateness_s = 0.0
        self._next_tick_s = self.clock.now_s() + self.period_s
        self._last_warning_s = -math.inf

    @property
    def next_tick_s(self) -> float:
        """The time [s] at which the next iteration should start."""
        return self._next_tick_s

    def remaining_s(self) -> float:
        """Time left until the next tick [s] (negative when already late)."""
        return self._next_tick_s - self.clock.now_s()

    def reset(self) -> None:
        """Re-anchor the grid on now (next tick one period from now)."""
        self._next_tick_s = self.clock.now_s() + self.period_s

    def sleep(self) -> float:
        """Wait for the next tick; return the lateness of this iteration [s] (0 if on time)."""
        now = self.clock.now_s()
        lateness = now - self._next_tick_s
        self.tick_count += 1
        self.last_lateness_s = max(lateness, 0.0)
        if lateness > self.tolerance_s:
            self.late_count += 1
            self.max_lateness_s = max(self.max_lateness_s, lateness)
            if now - self._last_warning_s >= self.warn_interval_s:
                self._last_warning_s = now
                logger.warning(
                    "%s is late by %.2f ms at %.1f Hz (%d late of %d)",
                    self.name,
                    lateness * 1e3,
                    self.rate_hz,
                    self.late_count,
                    self.tick_count,
                )
        if lateness > self.period_s:
            missed = int(lateness // self.period_s)
            self.skipped_ticks += missed
            self._next_tick_s += missed * self.period_s
        self.clock.sleep_until(self._next_tick_s)
        self._next_tick_s += self.period_s
        return self.last_lateness_s
