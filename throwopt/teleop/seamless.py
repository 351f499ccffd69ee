"""The "seamless" figure: the peak commanded jerk during the two hand-overs.

The jerk is the third difference of the commanded positions [rad/s^3]. Two windows count:
the entry (from a plan's engagement until alpha reaches ``alpha_max``, plus the two ticks the
third difference reaches over) and the hand-back (from the plan's end until alpha is 0 again,
plus two ticks). :class:`SeamlessMeter` is told each tick's command and the blender's phase
changes; :meth:`SeamlessMeter.report` gives the figure so far.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from throwopt.arrays import readonly

__all__ = ["SeamlessMeter", "SeamlessReport"]


@dataclass(frozen=True, slots=True)
class SeamlessReport:
    """Peak commanded jerk during the hand-overs [rad/s^3] (third difference of ``q_cmd``).

    Attributes:
        entry_max_jerk_rad_s3: Into the plan: from engagement until alpha reached alpha_max
            (plus the two ticks the third difference reaches over), per joint.
        handback_max_jerk_rad_s3: Back to manual: from the plan's end until alpha is 0 again
            (plus two ticks), per joint.
        entry_ticks, handback_ticks: Ticks in each window.
        handovers: Completed hand-backs.
        alpha_limited_ticks: Ticks where alpha was held back by the velocity limit.
    """

    entry_max_jerk_rad_s3: np.ndarray
    handback_max_jerk_rad_s3: np.ndarray
    entry_ticks: int
    handback_ticks: int
    handovers: int
    alpha_limited_ticks: int

    @property
    def max_jerk_rad_s3(self) -> float:
        """The single "seamless" figure: the larger peak of the two windows [rad/s^3]."""
        both = np.concatenate([self.entry_max_jerk_rad_s3, self.handback_max_jerk_rad_s3])
        return float(both.max()) if both.size else 0.0


class SeamlessMeter:
    """The peak commanded jerk of the hand-over windows, tick by tick.

    Args:
        dof: Joints.
        period_s: The control period [s].
    """

    def __init__(self, dof: int, period_s: float) -> None:
        self.period_s = float(period_s)
        self._history: deque[tuple[np.ndarray, str]] = deque(maxlen=4)
        self._window_tail = 0
        self._window = ""
        self._entry_jerk = np.zeros(dof)
        self._handback_jerk = np.zeros(dof)
        self._entry_ticks = 0
        self._handback_ticks = 0
        self._handovers = 0
        self._alpha_limited_ticks = 0

    def begin_entry(self) -> None:
        """A plan engaged: the entry window opens."""
        self._window = "entry"

    def begin_handback(self) -> None:
        """The plan ended: the hand-back window opens."""
        self._window = "handback"
        self._window_tail = 0

    def end_handback(self) -> None:
        """Alpha is back at 0: one more hand-over; the window closes two ticks later."""
        self._handovers += 1
        self._window_tail = 3  # the third difference still sees the hand-back for 2 more ticks

    def close(self) -> None:
        """The blender was reset: no window is open."""
        self._window = ""

    def count_alpha_limited(self) -> None:
        """One more tick whose alpha was held back by the velocity limit."""
        self._alpha_limited_ticks += 1

    def record(
        self, q_cmd_rad: np.ndarray, *, is_auto: bool, is_handback: bool, is_alpha_full: bool
    ) -> None:
        """One tick's command ``q_cmd_rad`` [rad]: whether the blender ran a plan
        (``is_auto``) or handed back (``is_handback``) in it, and whether alpha reached
        ``alpha_max`` there (with the plan's first tick past)."""
        if self._window == "entry" and is_auto:
            label = "entry"
            if is_alpha_full:
                self._window = "entry_tail"
                self._window_tail = 2
        elif self._window == "entry_tail":
            label = "entry"
            self._window_tail -= 1
            if self._window_tail <= 0:
                self._window = ""
        elif is_handback:
            label = "handback"
        elif self._window == "handback" and self._window_tail > 0:
            label = "handback"
            self._window_tail -= 1
            if self._window_tail <= 1:
                self._window = ""
        else:
            label = ""
        self._history.append((q_cmd_rad, label))
        if len(self._history) < 4 or not label:
            return
        q = [entry[0] for entry in self._history]
        jerk = np.abs(q[3] - 3.0 * q[2] + 3.0 * q[1] - q[0]) / self.period_s**3
        if label == "entry":
            self._entry_jerk = np.maximum(self._entry_jerk, jerk)
            self._entry_ticks += 1
        else:
            self._handback_jerk = np.maximum(self._handback_jerk, jerk)
            self._handback_ticks += 1

    def report(self) -> SeamlessReport:
        """The peak commanded jerk during hand-overs so far (see :class:`SeamlessReport`)."""
        return SeamlessReport(
            entry_max_jerk_rad_s3=readonly(self._entry_jerk),
            handback_max_jerk_rad_s3=readonly(self._handback_jerk),
            entry_ticks=self._entry_ticks,
            handback_ticks=self._handback_ticks,
            handovers=self._handovers,
            alpha_limited_ticks=self._alpha_limited_ticks,
        )
