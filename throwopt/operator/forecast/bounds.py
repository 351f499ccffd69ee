"""How good a forecast is: an error bound for its peak speed and its azimuth.

Early in a throw the fit extrapolates most of the speed bell; once the hand is near its peak
there is little left to guess. So the bound is read off how much of the bell is still to come,
``1 - r`` with ``r`` the hand's latest causal speed over the forecast peak (``r`` clipped to
[0, 1]), and off the model that made the forecast: for each model a table of bounds at knots of
``1 - r`` (:data:`BOUND_TABLES`), interpolated linearly and held flat beyond the end knots.

A chain forecast whose fit left an RMS residual above :data:`RMS_REFERENCE_DEG` (the arm is
not moving on one clock: an elbow that lags the shoulder) has both bounds scaled by
``fit_rms_deg / RMS_REFERENCE_DEG``.

The tables are the 90th percentiles of the errors of first forecasts and refits against the
generator's truth (divided by that scale) in bins of ``1 - r`` (made non-decreasing), on 1333
forecasts of 480 synthetic throws of tuning seeds the tests do not use (3100-3103, 3300-3303,
7001-7004): one clock, distal lags of 10-50 ms, straight and curved paths, 3-18 m/s, 120-360
Hz, arms of 0.45-0.71 m. ``"arm_min_jerk"`` has 115 forecasts there, all with ``1 - r`` below
0.4: beyond that its table rises to 0.6 and to 180 deg. ``"min_jerk_grid"`` takes the arm's
table, the two-clock chain the chain's (too rare there to fit). ``"line_min_jerk"`` (the hand
path) has its own, at knots of the path still to come (``1 - path_progress``): 453 forecasts
of 192 straight, curved, lagged and mixed throws of family seeds 3100-3103 (every frame from
2.4 m/s to the peak where the hand path was the forecast); straight paths alone are within 0.5
deg, curved ones carry most of the azimuth bound (an unseen bow turns the direction), and
beyond 0.85 it rises to 0.6 and 30 deg (too few forecasts there). On held-out seeds the truth lies inside in 84-90 % (speed) and 86-91 % (azimuth) of
forecasts; ``tests/test_forecast_bounds.py`` checks at least 80 % on another seed. They state
the uncalibrated forecast's spread on those operators, not a guarantee for a real person
(``docs/forecast.md``).

With the compiled kernel the detector's forecasts get these bounds in C (``select_kernel.c``,
reading :data:`BOUND_TABLES` from the kernel's settings: the same operations, equal bit for
bit, ``tests/test_forecast_issue.py``); this module is the reference.
"""

from __future__ import annotations

import math

from throwopt.operator.forecast.result import Forecast

__all__ = ["BOUND_TABLES", "RMS_REFERENCE_DEG", "error_bounds", "path_progress", "with_bounds"]

#: A chain fit's RMS residual [deg] up to which the tables hold as they are; a worse fit (an arm
#: that does not move on one clock, e.g. an elbow that lags the shoulder) scales both bounds by
#: ``fit_rms_deg / RMS_REFERENCE_DEG``.
RMS_REFERENCE_DEG = 0.3

_CHAIN = (
    (0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.9),
    (0.094, 0.097, 0.099, 0.127, 0.155, 0.236, 0.413, 0.488, 0.488),
    (2.5, 7.0, 7.3, 25.2, 42.2, 56.9, 85.4, 111.3, 111.3),
)
_ARM = (
    (0.05, 0.15, 0.25, 0.35, 0.9),
    (0.209, 0.278, 0.403, 0.604, 0.604),
    (83.4, 101.8, 150.2, 153.9, 180.0),
)
#: The hand-path forecast's, at knots of the path still to come (``1 - m(x)``, below).
_LINE = (
    (0.45, 0.55, 0.65, 0.75, 0.85, 0.95),
    (0.117, 0.125, 0.222, 0.414, 0.414, 0.6),
    (5.4, 5.9, 8.7, 12.5, 15.5, 30.0),
)

#: Per ``Forecast.method``: (knots of ``1 - r``, speed bounds (relative), azimuth bounds [deg]).
BOUND_TABLES: dict[str, tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = {
    "chain_min_jerk": _CHAIN,
    "chain_two_clock_min_jerk": _CHAIN,
    "arm_min_jerk": _ARM,
    "min_jerk_grid": _ARM,
    "line_min_jerk": _LINE,
}


def _interpolate(knots: tuple[float, ...], values: tuple[float, ...], x: float) -> float:
    if x <= knots[0]:
        return values[0]
    for k in range(1, len(knots)):
        if x <= knots[k]:
            w = (x - knots[k - 1]) / (knots[k] - knots[k - 1])
            return values[k - 1] + w * (values[k] - values[k - 1])
    return values[-1]


def error_bounds(
    method: str, speed_fraction: float, fit_rms_deg: float = math.nan
) -> tuple[float, float]:
    """``(speed_error_bound, azimuth_error_bound_deg)`` of a forecast made by ``method`` when
    the hand's latest speed is ``speed_fraction`` of the forecast peak (clipped to [0, 1]) and
    the chain fit left an RMS residual of ``fit_rms_deg`` [deg] (NaN: not a chain forecast);
    NaNs for a method without a table (the baseline) or an unknown fraction."""
    table = BOUND_TABLES.get(method)
    if table is None or not speed_fraction == speed_fraction:
        return math.nan, math.nan
    knots, speed, azimuth = table
    left = 1.0 - min(max(speed_fraction, 0.0), 1.0)
    scale = max(1.0, fit_rms_deg / RMS_REFERENCE_DEG) if fit_rms_deg == fit_rms_deg else 1.0
    return (
        scale * _interpolate(knots, speed, left),
        min(scale * _interpolate(knots, azimuth, left), 180.0),
    )


def path_progress(forecast: Forecast) -> float:
    """How far along its path a hand-path forecast says the hand is, ``m(x)`` with ``m`` the
    minimum-jerk progress and ``x = 1/2 + (t_s - t_peak_s) / duration_s`` the clock's phase
    now (the speed peaks half-way; NaN without a duration)."""
    duration = forecast.duration_s
    if not duration > 0.0:
        return math.nan
    x = min(max(0.5 + (forecast.t_s - forecast.t_peak_s) / duration, 0.0), 1.0)
    return x * x * x * (10.0 + x * (6.0 * x - 15.0))


def with_bounds(forecast: Forecast, current_speed_mps: float, fit_rms_deg: float) -> Forecast:
    """``forecast`` with its error bounds and ``fit_rms_deg``, the hand's latest causal speed
    being ``current_speed_mps`` [m/s] and the chain fit's RMS residual ``fit_rms_deg`` [deg]
    (NaN: the forecast is not the chain's). A hand-path forecast's bounds are read off its
    path progress (:func:`path_progress`) instead of the speed fraction: its peak is at least
    the fastest speed seen, so that fraction is 1 whenever it falls short."""
    peak = forecast.peak_speed_mps
    if forecast.method == "line_min_jerk":
        fraction = path_progress(forecast)
    else:
        fraction = current_speed_mps / peak if peak > 0.0 else 0.0
    speed_bound, azimuth_bound = error_bounds(forecast.method, fraction, fit_rms_deg)
    # built directly: dataclasses.replace costs a few us more, on every forecast frame
    return Forecast(
        forecast.t_s,
        forecast.peak_speed_mps,
        forecast.t_peak_s,
        forecast.azimuth_deg,
        forecast.elevation_deg,
        forecast.method,
        forecast.duration_s,
        forecast.n_samples,
        speed_bound,
        azimuth_bound,
        fit_rms_deg,
    )
