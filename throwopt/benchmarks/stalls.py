"""Machine stalls during a benchmark, seen by a sleeping probe process.

On a shared virtual machine the whole guest is sometimes not run for tens of milliseconds (measured
on a 2-core VM: a C loop reading the clock, pinned to one vCPU, lost 480-610 ms in
10 s, with gaps up to 60-130 ms; two such loops on the two vCPUs see most of their long gaps at
the same instants). A round trip that such a stall falls into is long whatever the code does.
:class:`StallProbe` runs a separate process that sleeps ``period_s`` at a time and reports each
wake-up later than ``threshold_s`` past its due time: an interval in which the machine did not
run a process that asked to be run (a sleeper is woken ahead of busy threads, so the load of the
benchmark itself delays it by far less than the threshold). It costs a few per cent of one core.

A benchmark records each query's interval on the same clock (``time.monotonic``, which is
``CLOCK_MONOTONIC`` in every process) and :func:`touched` tells which ones a stall overlapped, so
that it can report the figures of the untouched queries beside those of all of them: the part
of the tail that is the machine's, not the code's.

``python -m throwopt.benchmarks.stalls PERIOD_S THRESHOLD_S`` is the probe; it prints ``ready``,
then one line ``START_S DURATION_S`` per stall, until it is terminated.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import IO

__all__ = ["Stall", "StallProbe", "stall_summary", "touched"]


@dataclass(frozen=True, slots=True)
class Stall:
    """An interval [s, ``time.monotonic``] in which the probe was due to run and did not."""

    start_s: float
    duration_s: float

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


class StallProbe:
    """The probe process, as a context manager; :attr:`stalls` once it has stopped.

    Args:
        period_s: How long the probe sleeps at a time [s].
        threshold_s: A wake-up later than this past its due time is a stall [s].
    """

    def __init__(self, period_s: float = 0.002, threshold_s: float = 0.004) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s={period_s} must be a positive number")
        if not (math.isfinite(threshold_s) and threshold_s > 0.0):
            raise ValueError(f"threshold_s={threshold_s} must be a positive number")
        self.period_s = period_s
        self.threshold_s = threshold_s
        self.stalls: list[Stall] = []
        self.started_s = self.stopped_s = math.nan
        self._process: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None
        self._lines: list[str] = []

    @property
    def pid(self) -> int | None:
        """The probe process's pid while it runs."""
        return None if self._process is None else self._process.pid

    def start(self) -> None:
        """Start the probe and wait until it runs."""
        if self._process is not None:
            raise RuntimeError("the probe is already running")
        process = subprocess.Popen(
            [sys.executable, "-m", __name__, repr(self.period_s), repr(self.threshold_s)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert process.stdout is not None  # Popen with stdout=PIPE
        line = process.stdout.readline()
        if line.strip() != "ready":
            process.kill()
            process.communicate()
            raise RuntimeError(f"the stall probe did not start (it printed {line!r})")
        self._process = process
        self._lines = []
        # read as it writes: a pipe nobody reads fills up (64 KiB) and blocks the probe
        self._reader = threading.Thread(
            target=self._read, args=(process.stdout,), name="stall-probe-reader", daemon=True
        )
        self._reader.start()
        self.started_s = time.monotonic()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            self._lines.append(line)

    def stop(self) -> list[Stall]:
        """Stop the probe (by its pid) and collect what it saw; lines it left unfinished are
        skipped."""
        process, self._process = self._process, None
        if process is None:
            return self.stalls
        self.stopped_s = time.monotonic()
        process.terminate()
        try:
            process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        if self._reader is not None:
            self._reader.join(timeout=5.0)
        stalls = []
        for line in self._lines:
            try:
                start, duration = (float(v) for v in line.split())
            except ValueError:
                continue  # cut off by the stop
            stalls.append(Stall(start, duration))
        self.stalls = stalls
        return stalls

    def __enter__(self) -> StallProbe:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()


def touched(intervals: Sequence[tuple[float, float]], stalls: Sequence[Stall]) -> list[bool]:
    """For each ``(start_s, end_s)`` interval, whether a stall overlapped it."""
    return [any(s.start_s < end and start < s.end_s for s in stalls) for start, end in intervals]


def stall_summary(stalls: Sequence[Stall], duration_s: float) -> dict[str, float | int]:
    """``count``, ``total_ms``, ``max_ms`` and the ``share`` of ``duration_s`` stalled."""
    total_s = sum(s.duration_s for s in stalls)
    return {
        "count": len(stalls),
        "total_ms": 1e3 * total_s,
        "max_ms": 1e3 * max((s.duration_s for s in stalls), default=0.0),
        "share": total_s / duration_s if duration_s > 0.0 else 0.0,
    }


def _probe(period_s: float, threshold_s: float) -> None:
    print("ready", flush=True)
    while True:
        due = time.monotonic() + period_s
        time.sleep(period_s)
        late = time.monotonic() - due
        if late > threshold_s:
            print(f"{due!r} {late!r}", flush=True)


if __name__ == "__main__":
    try:
        _probe(float(sys.argv[1]), float(sys.argv[2]))
    except KeyboardInterrupt:
        pass
