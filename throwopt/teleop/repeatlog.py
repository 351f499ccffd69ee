"""A condition that may repeat every tick, logged the first time and then as a count."""

from __future__ import annotations

import logging
import math

__all__ = ["RepeatLog"]


class RepeatLog:
    """A condition that may repeat every tick: the first time is logged, the later times are
    counted and logged as a count at most every ``interval_s`` [s] (tick time), and
    :meth:`flush` logs the count in all.

    Args:
        what: What the condition is (the start of each line).
        interval_s: The shortest time between two count lines [s].
        level: The lines' logging level.
        logger: Where they go (the owner's logger).
    """

    def __init__(self, what: str, interval_s: float, level: int, logger: logging.Logger) -> None:
        self.logger = logger
        self.what = what
        self.interval_s = float(interval_s)
        self.level = level
        self.total = 0
        self._unlogged = 0
        self._logged_s = -math.inf
        self._detail = ""

    def hit(self, now_s: float, detail: str) -> None:
        """One more time at ``now_s`` [s]; ``detail`` says what it was."""
        self.total += 1
        self._detail = detail
        if self.total == 1:
            self.logger.log(
                self.level,
                "%s (%s); repeats are counted and logged at most every %g s",
                self.what,
                detail,
                self.interval_s,
            )
            self._logged_s = now_s
            return
        self._unlogged += 1
        if now_s - self._logged_s >= self.interval_s:
            self.logger.log(
                self.level,
                "%s: %d more time(s) in the last %.1f s, %d in all (the last: %s)",
                self.what,
                self._unlogged,
                now_s - self._logged_s,
                self.total,
                detail,
            )
            self._unlogged = 0
            self._logged_s = now_s

    def flush(self) -> None:
        """Log the count in all, if there was more than the first time."""
        if self.total > 1:
            self.logger.log(
                self.level,
                "%s: %d time(s) in all, %d since the last count (the last: %s)",
                self.what,
                self.total,
                self._unlogged,
                self._detail,
            )
            self._unlogged = 0
