"""What every forecast shares: the minimum-jerk progress, and the figures read off a predicted
hand path (peak speed, its time, the direction of the fast phase) by the truth's definition."""

from __future__ import annotations

import math

import numpy as np

from throwopt.operator.ring import SampleRing

__all__ = ["at_least_seen", "direction_deg", "fast_phase_direction", "min_jerk"]


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress ``10 x^3 - 15 x^4 + 6 x^5`` with ``x = clip(tau, 0, 1)``."""
    x = np.clip(tau, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def direction_deg(dx: float, dy: float, dz: float) -> tuple[float, float]:
    """Azimuth (0 = +x, +90 = +y) and elevation [deg] of the displacement (dx, dy, dz)."""
    return math.degrees(math.atan2(dy, dx)), math.degrees(math.atan2(dz, math.hypot(dx, dy)))


def fast_phase_direction(
    t: np.ndarray, pos: np.ndarray, speed: np.ndarray, fraction: float
) -> tuple[float, float, float, float]:
    """Peak speed, its time, and the azimuth/elevation [deg] of the displacement over the
    contiguous interval around the peak where ``speed >= fraction * peak``."""
    k = int(np.argmax(speed))
    peak = float(speed[k])
    below = speed < fraction * peak
    before = np.flatnonzero(below[:k])
    after = np.flatnonzero(below[k + 1 :])
    lo = int(before[-1]) + 1 if before.size else 0
    hi = k + int(after[0]) if after.size else len(speed) - 1
    if hi == lo:
        lo, hi = max(lo - 1, 0), min(hi + 1, len(speed) - 1)
    d = pos[hi] - pos[lo]
    az, el = direction_deg(float(d[0]), float(d[1]), float(d[2]))
    return peak, float(t[k]), az, el


def at_least_seen(history: SampleRing, peak_mps: float, since_s: float) -> float:
    """``peak_mps``, raised to the fastest causal speed estimate in the detector's history
    (column 1) since ``since_s``: the forecast peak cannot be below a speed already seen."""
    seen = history.columns[1]
    for row in history.slots_since(since_s):
        if seen[row] > peak_mps:
            peak_mps = seen[row]
    return peak_mps
