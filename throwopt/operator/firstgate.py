"""The first forecast's gate: whether a throw's first forecast, the one a plan is made on, is
determined enough by the motion to be issued (``DetectorConfig.is_first_forecast_gated``; the
detector, :mod:`throwopt.operator.intent`, asks on every frame while its start is pending)."""

from __future__ import annotations

from typing import Protocol

from throwopt.operator.config import DetectorConfig

__all__ = ["FirstForecast", "is_first_due", "is_path_due"]


class FirstForecast(Protocol):
    """What the gate reads of a first forecast: a :class:`~throwopt.operator.forecast.Forecast`,
    or the detector's view of the kernel's results before it builds one
    (:class:`~throwopt.operator.forecast.result.Candidate`)."""

    @property
    def t_s(self) -> float: ...
    @property
    def peak_speed_mps(self) -> float: ...
    @property
    def t_peak_s(self) -> float: ...
    @property
    def method(self) -> str: ...
    @property
    def speed_error_bound(self) -> float: ...
    @property
    def azimuth_error_bound_deg(self) -> float: ...


def is_first_due(
    config: DetectorConfig, first: FirstForecast, tangential_acc_mps2: float, speed_mps: float
) -> bool:
    """Whether the motion determines ``first`` enough to plan on it, the hand moving at
    ``speed_mps`` [m/s] and accelerating along its path at ``tangential_acc_mps2`` [m/s^2]: the
    hand gains speed, the forecast models the arm or the hand's path (or is the grid asked for)
    and its peak is ahead, and the peak is near (``first_forecast_max_lead_s``), or it is
    nearer than ``first_forecast_max_early_lead_s`` and the hand well up its speed bell
    (``first_forecast_min_speed_fraction``) or the forecast's error bounds within the
    tolerance (``first_forecast_max_speed_bound``, ``first_forecast_max_azimuth_bound_deg``);
    at the latest when a hand faster than ``max_forearm_only_speed_mps`` stops gaining speed.
    Always True without the gate.

    Why the early lead: a fit that has not settled puts the peak too low and too late (a long
    clock whose bell the hand is already well up), so the speed fraction and the bounds, both
    read off that peak, open the gate on the forecasts that are furthest off."""
    if not config.is_first_forecast_gated:
        return True
    if tangential_acc_mps2 <= 0.0 and speed_mps >= config.max_forearm_only_speed_mps:
        return True  # a fast hand past its peak: the forecast cannot wait any longer
    lead = first.t_peak_s - first.t_s
    # the grid is the chain's and the arm's last fallback: a fit that failed, not yet one to
    # plan on, unless it is the method asked for
    is_fallback = first.method == "min_jerk_grid" and config.forecast_method != "grid"
    if not (tangential_acc_mps2 > 0.0 and lead > 0.0 and not is_fallback):
        return False
    if lead <= config.first_forecast_max_lead_s:
        return True
    return lead <= config.first_forecast_max_early_lead_s and (
        speed_mps >= config.first_forecast_min_speed_fraction * first.peak_speed_mps
        or _is_within_tolerance(config, first)
    )


def is_path_due(
    config: DetectorConfig, first: FirstForecast, tangential_acc_mps2: float, speed_mps: float
) -> bool:
    """Whether ``first``, made while a slow start waits for the elbow to extend, may be issued
    (then :func:`is_first_due` applies as to any first forecast): it is the hand-path forecast
    (``"line_min_jerk"``), the hand gains speed, the predicted peak is ahead and the hand below
    ``first_forecast_path_max_speed_fraction`` of it (speed still to gain: a forecast peak no
    faster than the hand already is, an arm let down or a hand coasting, is not a throw's fast
    phase), the predicted peak at most ``first_forecast_max_early_lead_s`` away, and the hand
    is at ``first_forecast_min_speed_fraction`` of the forecast peak or the forecast's error
    bounds are within the tolerance."""
    if first.method != "line_min_jerk":
        return False
    lead = first.t_peak_s - first.t_s
    if not (tangential_acc_mps2 > 0.0 and 0.0 < lead <= config.first_forecast_max_early_lead_s):
        return False
    peak = first.peak_speed_mps
    if not speed_mps < config.first_forecast_path_max_speed_fraction * peak:
        return False
    return speed_mps >= config.first_forecast_min_speed_fraction * peak or _is_within_tolerance(
        config, first
    )


def _is_within_tolerance(config: DetectorConfig, first: FirstForecast) -> bool:
    return (
        first.speed_error_bound <= config.first_forecast_max_speed_bound
        and first.azimuth_error_bound_deg <= config.first_forecast_max_azimuth_bound_deg
    )
