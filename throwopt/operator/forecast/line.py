"""The hand-line forecast, ``"line_min_jerk"``: the hand moving along a straight line on one
minimum-jerk clock, ``p(t) = start + move * m((t - onset) / T)`` (the Cartesian-path throws of
operators who aim the hand rather than swing the joints).

* **Samples:** the causal hand positions of the detector's history since the hand was last
  slower than ``line_start_fraction`` of its current speed (the start of this movement), at
  most ``arm_search_s`` back.
* **Fit:** :func:`throwopt.operator.forecast.chain.fit_clock` with the three coordinates as the
  columns (the same grid, zooms and duration prior; no elbow prior); its RMS residual [m] says
  how straight the path is.
* **Prediction:** the peak speed ``1.875 |move| / T`` (at least the fastest speed already
  seen) at ``onset + T / 2``; the direction is that of ``move`` (on a straight line the
  fast-phase displacement is along it).

The chain's fallback chooses it when its residual is below ``line_max_rms_m``
(:mod:`throwopt.operator.forecast.forecaster`); numpy only (about 0.2 ms).
"""

from __future__ import annotations

import math

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.chain import ChainGrid, fit_clock
from throwopt.operator.forecast.path import at_least_seen, direction_deg
from throwopt.operator.forecast.result import Forecast
from throwopt.operator.ring import SampleRing

__all__ = ["line_forecast"]

#: Peak of the minimum-jerk speed profile over the mean speed (``m'(1/2) = 15/8``).
_PEAK_OVER_MEAN = 1.875


def line_forecast(
    config: DetectorConfig, grid: ChainGrid, history: SampleRing, t_now: float
) -> tuple[Forecast, float] | None:
    """The hand-line forecast at ``t_now`` [s] and its fit's RMS residual [m], from the
    detector's history ring (``t, speed, v xyz, a xyz, p xyz`` rows, recording frame); None
    with fewer than 6 samples of the movement."""
    rows = history.rows_since(t_now - config.arm_search_s)
    if rows.shape[0] < 6:
        return None
    speed = rows[:, 1]
    slow = np.flatnonzero(speed < config.line_start_fraction * speed[-1])
    first = int(slow[-1]) if slow.size else 0
    if rows.shape[0] - first < 6:
        return None
    tt = rows[first:, 0] - t_now
    position = rows[first:, 8:11]
    duration, onset, _, move, rms_m = fit_clock(config, grid, tt, position, None)
    length = float(np.sqrt(move @ move))
    if not (length > 0.0 and math.isfinite(rms_m)):
        return None
    azimuth, elevation = direction_deg(float(move[0]), float(move[1]), float(move[2]))
    peak = at_least_seen(history, _PEAK_OVER_MEAN * length / duration, float(rows[first, 0]))
    forecast = Forecast(
        t_s=t_now,
        peak_speed_mps=peak,
        t_peak_s=t_now + onset + 0.5 * duration,
        azimuth_deg=azimuth,
        elevation_deg=elevation,
        method="line_min_jerk",
        duration_s=duration,
        n_samples=int(tt.size),
    )
    return forecast, rms_m
