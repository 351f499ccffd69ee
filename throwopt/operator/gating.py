"""The marker gate: a marker sample that cannot be where it is (non-finite, or farther from
the marker's last plausible sample than it can have moved) is taken as occluded.

A glitch is a swapped or mislabelled marker or a corrupt packet: one wild hand sample in the
wind-up would otherwise make a phantom throw. A marker that really moved (a rigid body
re-labelled, a new origin) is taken up after ``jump_frames`` samples in a row that agree with
each other (each within reach of the one before) but not with the last plausible sample.
"""

from __future__ import annotations

import math

__all__ = ["MarkerGate"]

_NAN3 = (math.nan, math.nan, math.nan)


class MarkerGate:
    """The gate for a few markers (indices ``0 .. markers - 1``), fed in time order.

    Args:
        max_speed_mps: A marker that moved faster than this since its last plausible sample
            (plus ``noise_m``) is a glitch [m/s].
        noise_m: The distance a marker may jump on top of that, for noise [m].
        jump_frames: After this many glitches of one marker in a row that agree with each
            other, its position is taken as it is.
        markers: How many markers the gate follows.
    """

    __slots__ = (
        "_candidate",
        "_in_a_row",
        "glitches",
        "jump_frames",
        "last",
        "max_speed_mps",
        "noise_m",
    )

    def __init__(
        self, max_speed_mps: float, noise_m: float, jump_frames: int, markers: int = 3
    ) -> None:
        self.max_speed_mps = max_speed_mps
        self.noise_m = noise_m
        self.jump_frames = jump_frames
        #: Per marker its last plausible sample (t, x, y, z), None before the first.
        self.last: list[tuple[float, float, float, float] | None] = [None] * markers
        self._in_a_row = [0] * markers  # glitches in a row, agreeing with each other
        self._candidate: list[tuple[float, float, float, float] | None] = [None] * markers
        #: Marker samples left out as glitches (non-finite, or out of reach).
        self.glitches = 0

    def check(
        self, marker: int, t: float, position: tuple[float, float, float]
    ) -> tuple[float, float, float]:
        """``position`` [m] of ``marker`` at ``t`` [s], or NaNs when it is occluded (NaN in,
        NaN out: no glitch) or a glitch."""
        x, y, z = position
        if x != x:  # occluded
            return position
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.glitches += 1  # never a position, and no evidence that the marker moved
            return _NAN3
        sample = (t, x, y, z)
        last = self.last[marker]
        is_plausible = last is None
        if last is not None:
            # _within_reach(last, sample), inline: every marker sample comes through here
            reach = self.max_speed_mps * (t - last[0]) + self.noise_m
            dx, dy, dz = x - last[1], y - last[2], z - last[3]
            is_plausible = dx * dx + dy * dy + dz * dz <= reach * reach
        if is_plausible:
            self.last[marker] = sample
            self._in_a_row[marker] = 0
            self._candidate[marker] = None
            return position
        # away from the last plausible sample: a glitch, unless the samples away from it agree
        # with each other for jump_frames in a row (the marker really moved)
        candidate = self._candidate[marker]
        if candidate is not None and self._within_reach(candidate, sample):
            self._in_a_row[marker] += 1
        else:
            self._in_a_row[marker] = 1
        self._candidate[marker] = sample
        if self._in_a_row[marker] >= self.jump_frames:
            self.last[marker] = sample
            self._in_a_row[marker] = 0
            self._candidate[marker] = None
            return position
        self.glitches += 1
        return _NAN3

    def _within_reach(
        self, a: tuple[float, float, float, float], b: tuple[float, float, float, float]
    ) -> bool:
        """Whether a marker at ``a`` (t, x, y, z) can have got to ``b``."""
        reach = self.max_speed_mps * (b[0] - a[0]) + self.noise_m
        dx, dy, dz = b[1] - a[1], b[2] - a[2], b[3] - a[3]
        return dx * dx + dy * dy + dz * dz <= reach * reach
