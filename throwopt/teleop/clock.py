"""Monotonic clocks (real and fake), a loop rate limiter that warns when late, real-time setup.

Logic in throwopt takes ``now_s`` or a :class:`Clock`; only a program's ``main()`` builds a
:class:`MonotonicClock`. Tests drive a :class:`FakeClock`, which advances only when told (or when
a rate limiter "sleeps" on it), so a loop runs in lock-step without any real waiting.

How the real clock waits (measured on a shared 2-core VM whose vCPUs stall, 100 Hz, empty
loop, 5 runs of 5 s each, medians of the period error ``|t_k - t_{k-1} - 10 ms|``):

============================  ========  ========  =======
wait                          p50 [ms]  p90 [ms]  p99 [ms]
============================  ========  ========  =======
``time.sleep`` only           0.019     0.19      25
absolute ``clock_nanosleep``  0.030     0.73      17
sleep + 0.5 ms spin           0.001     0.011     13
sleep + 1 ms spin (default)   0.001     0.020     11
sleep + 2 ms spin             0.001     0.009     10
1 ms spin + SCHED_FIFO,
pinned CPU, GC frozen         0.001     0.006     9.6
============================  ========  ========  =======

The spin removes the OS timer's wake-up error (tens of microseconds typically, up to about a
millisecond under load). The p99 is set by something no setting in the guest reaches: a process
that does nothing but read the clock in a loop sees both vCPUs stopped together for 1-60 ms,
6-15 % of the time (the hypervisor deschedules the VM). On such a machine no pacing gets the p99
below a few milliseconds; ``throwopt bench teleop`` measures that floor next to the loop.

:func:`realtime_section` can pin the loop thread and make it ``SCHED_FIFO``; in the teleop bench
on this VM that did not lower the p99 and tripled the motor-reply timeouts (the loop's thread,
spinning at real-time priority, pre-empts whatever shares its CPU), so by default it only
freezes the GC.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from throwopt.errors import ConfigError

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "DEFAULT_SPIN_S",
    "Clock",
    "FakeClock",
    "MonotonicClock",
    "RateLimiter",
    "RealtimeSettings",
    "RealtimeStatus",
    "realtime_section",
]

DEFAULT_SPIN_S = 0.001
"""Default busy-wait before each deadline [s]: longer than the OS sleep's usual wake-up error
(which a shorter margin sometimes missed under load), 10 % of a core at 100 Hz."""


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
    """The machine's monotonic clock (``time.perf_counter``, CLOCK_MONOTONIC on Linux).

    ``sleep_until`` is a hybrid wait: it sleeps with the OS until ``spin_s`` before the target,
    then busy-waits on the clock, so a loop wakes within microseconds of its tick instead of
    the OS timer's wake-up error. The spin holds the CPU (and the GIL: another Python thread
    waits at most ``spin_s`` for it) for ``spin_s`` per wait. If the OS sleep itself returns
    after the target (the spin margin was too short, or the machine stalled), that wait is
    counted in :attr:`overslept_count`.

    Args:
        spin_s: Final stretch spent busy-waiting [s] (0: OS sleep only).
        time_fn: The time source [s] (default ``time.perf_counter``; injectable for tests).
        sleep_fn: The OS sleep, taking a duration [s] (default ``time.sleep``).

    Attributes:
        wait_count: Calls of :meth:`sleep_until` with a target still ahead.
        overslept_count: Of those, the ones whose OS sleep returned after the target.
        last_wake_error_s: How long after its target the last wait returned [s] (>= 0).
    """

    def __init__(
        self,
        spin_s: float = DEFAULT_SPIN_S,
        *,
        time_fn: Callable[[], float] = time.perf_counter,
        sleep_fn: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(spin_s) and spin_s >= 0.0):
            raise ConfigError(f"spin_s={spin_s} must be a finite number >= 0 s")
        self.spin_s = float(spin_s)
        self._time = time_fn
        self._sleep = sleep_fn
        self.wait_count = 0
        self.overslept_count = 0
        self.last_wake_error_s = 0.0

    def now_s(self) -> float:
        return self._time()

    def sleep_until(self, t_s: float) -> None:
        remaining_s = t_s - self._time()
        if remaining_s <= 0.0:
            self.last_wake_error_s = 0.0
            return  # already due: no sleep (never a negative one)
        self.wait_count += 1
        if remaining_s > self.spin_s:
            self._sleep(remaining_s - self.spin_s)
            now = self._time()
            if now >= t_s:
                self.overslept_count += 1
                self.last_wake_error_s = now - t_s
                return
        now = self._time()
        while now < t_s:
            now = self._time()
        self.last_wake_error_s = now - t_s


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

    Each call also splits the iteration's time in two, so a caller can tell its own cost from
    the machine's: :attr:`last_work_s`, from the previous return of :meth:`sleep` (or
    :meth:`reset`) to this call, and :attr:`last_wake_error_s`, how long after the tick the
    clock handed control back.

    Args:
        rate_hz: Loop rate [Hz] (> 0).
        clock: Where time comes from (default: :class:`MonotonicClock` with
            :data:`DEFAULT_SPIN_S`).
        tolerance_s: Lateness that is not counted [s] (>= 0).
        warn_interval_s: Minimum time between two "late" log messages [s] (>= 0).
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
        if not (warn_interval_s >= 0.0):
            raise ConfigError(f"warn_interval_s={warn_interval_s} must be >= 0 s")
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
        self.last_work_s = 0.0
        self.last_wake_error_s = 0.0
        self._last_return_s = self.clock.now_s()
        self._next_tick_s = self._last_return_s + self.period_s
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
        self._last_return_s = self.clock.now_s()
        self._next_tick_s = self._last_return_s + self.period_s

    def sleep(self) -> float:
        """Wait for the next tick; return the lateness of this iteration [s] (0 if on time)."""
        now = self.clock.now_s()
        self.last_work_s = now - self._last_return_s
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
        target = self._next_tick_s
        self.clock.sleep_until(target)
        self._last_return_s = self.clock.now_s()
        self.last_wake_error_s = max(self._last_return_s - target, 0.0)
        self._next_tick_s += self.period_s
        return self.last_lateness_s


# ------------------------------------------------------------------------------ real-time setup
@dataclass(frozen=True, slots=True)
class RealtimeSettings:
    """What :func:`realtime_section` asks the OS for, for the calling thread.

    Attributes:
        cpus: CPUs to pin the calling thread to (``None``: leave the affinity alone).
        fifo_priority: ``SCHED_FIFO`` priority 1..99 (``None``: keep the normal scheduler).
            Usually needs root or ``CAP_SYS_NICE``; refused requests are logged, not raised.
        freeze_gc: Collect once and move every live object to the permanent generation
            (``gc.freeze``), so later collections do not walk the loaded model.
        disable_gc: Also turn the cyclic collector off for the section (for short, measured
            runs; a long-running service leaks reference cycles with it off).
    """

    cpus: tuple[int, ...] | None = None
    fifo_priority: int | None = None
    freeze_gc: bool = True
    disable_gc: bool = False

    def __post_init__(self) -> None:
        if self.cpus is not None and (
            not self.cpus or any(not isinstance(c, int) or c < 0 for c in self.cpus)
        ):
            raise ConfigError(f"cpus={self.cpus} must be a non-empty tuple of CPU numbers >= 0")
        if self.fifo_priority is not None and not 1 <= self.fifo_priority <= 99:
            raise ConfigError(f"fifo_priority={self.fifo_priority} must be in 1..99")


@dataclass(frozen=True, slots=True)
class RealtimeStatus:
    """What :func:`realtime_section` got.

    Attributes:
        cpus: The thread's CPUs during the section.
        fifo_priority: The ``SCHED_FIFO`` priority in force (``None``: the normal scheduler).
        is_gc_frozen: Whether ``gc.freeze`` ran.
        is_gc_disabled: Whether the collector was off during the section.
        refused: One message per request the OS refused (the section runs without it).
    """

    cpus: tuple[int, ...] | None
    fifo_priority: int | None
    is_gc_frozen: bool
    is_gc_disabled: bool
    refused: tuple[str, ...]


@contextlib.contextmanager
def realtime_section(settings: RealtimeSettings | None = None) -> Iterator[RealtimeStatus]:
    """Apply ``settings`` to the calling thread for a ``with`` block, then undo them.

    Affinity and scheduler are per thread on Linux (``pid 0`` is the calling thread), so only
    the loop's thread is affected. A request the OS refuses (``PermissionError``, or no such
    call on this platform) is logged at WARNING and listed in :attr:`RealtimeStatus.refused`.
    """
    settings = settings if settings is not None else RealtimeSettings()
    refused: list[str] = []
    undo: list[Callable[[], None]] = []
    cpus: tuple[int, ...] | None = None
    fifo: int | None = None
    try:
        if settings.cpus is not None:
            try:
                previous_cpus = os.sched_getaffinity(0)
                os.sched_setaffinity(0, set(settings.cpus))
                undo.append(lambda: os.sched_setaffinity(0, previous_cpus))
            except (PermissionError, OSError, AttributeError) as exc:
                refused.append(f"sched_setaffinity({settings.cpus}): {exc}")
        with contextlib.suppress(AttributeError, OSError):
            cpus = tuple(sorted(os.sched_getaffinity(0)))
        if settings.fifo_priority is not None:
            try:
                policy = os.sched_getscheduler(0)
                param = os.sched_getparam(0)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(settings.fifo_priority))
                undo.append(lambda: os.sched_setscheduler(0, policy, param))
                fifo = settings.fifo_priority
            except (PermissionError, OSError, AttributeError) as exc:
                refused.append(f"SCHED_FIFO priority {settings.fifo_priority}: {exc}")
        if settings.freeze_gc:
            gc.collect()
            gc.freeze()
            undo.append(gc.unfreeze)
        if settings.disable_gc and gc.isenabled():
            gc.disable()
            undo.append(gc.enable)
        for message in refused:
            logger.warning("real-time setup refused, running without it: %s", message)
        yield RealtimeStatus(
            cpus=cpus,
            fifo_priority=fifo,
            is_gc_frozen=settings.freeze_gc,
            is_gc_disabled=not gc.isenabled(),
            refused=tuple(refused),
        )
    finally:
        for action in reversed(undo):
            try:
                action()
            except OSError as exc:
                logger.warning("could not undo a real-time setting: %s", exc)
