"""What a forecast says: :class:`Forecast`, the value every forecast method returns."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Candidate", "Forecast", "forecast_of"]


@dataclass(frozen=True, slots=True)
class Forecast:
    """What the operator is about to throw, predicted at ``t_s``.

    Attributes:
        t_s: Time the forecast was made (the frame's time) [s].
        peak_speed_mps: Predicted peak hand speed [m/s].
        t_peak_s: Predicted time of that peak [s].
        azimuth_deg: Direction of the hand's fast-phase displacement in the recording frame's
            xy-plane [deg] (0 = +x, +90 = +y).
        elevation_deg: Its elevation above the horizontal [deg].
        method: Which forecast made it: ``"chain_min_jerk"`` (default),
            ``"chain_two_clock_min_jerk"``, ``"line_min_jerk"``, ``"arm_min_jerk"``,
            ``"min_jerk_grid"`` or
            ``"constant_acceleration"`` (the baseline); ``"min_jerk"`` when not given.
        duration_s: Fitted minimum-jerk duration ``T`` [s] (NaN for the baseline).
        n_samples: Number of samples fitted.
        speed_error_bound: How good the peak speed is: the true peak lies within
            ``peak_speed_mps * (1 +- speed_error_bound)`` in about 90 % of throws (a relative
            bound, read off how far up its speed bell the hand already is and how well the
            model fits; :func:`throwopt.operator.forecast.bounds.error_bounds`). NaN: no bound
            (the baseline).
        azimuth_error_bound_deg: The same for the azimuth [deg]: the true direction lies within
            ``azimuth_deg +- azimuth_error_bound_deg`` in about 90 % of throws.
        fit_rms_deg: RMS residual of the joint-chain fit behind a ``"chain_*"`` forecast
            [deg] (how well the arm moves as the model says; it widens the bounds); NaN for
            the other methods.
    """

    t_s: float
    peak_speed_mps: float
    t_peak_s: float
    azimuth_deg: float
    elevation_deg: float
    method: str = "min_jerk"
    duration_s: float = math.nan
    n_samples: int = 0
    speed_error_bound: float = math.nan
    azimuth_error_bound_deg: float = math.nan
    fit_rms_deg: float = math.nan

    @property
    def lead_time_s(self) -> float:
        """How long before the predicted peak the forecast was made [s]."""
        return self.t_peak_s - self.t_s


#: The slot setters of Forecast's fields, in the order of its constructor.
_SETTERS = tuple(getattr(Forecast, name).__set__ for name in Forecast.__dataclass_fields__)
_new = object.__new__


def forecast_of(
    t_s: float,
    peak_speed_mps: float,
    t_peak_s: float,
    azimuth_deg: float,
    elevation_deg: float,
    method: str,
    duration_s: float,
    n_samples: int,
    speed_error_bound: float,
    azimuth_error_bound_deg: float,
    fit_rms_deg: float,
) -> Forecast:
    """``Forecast(...)`` of every field, the same object, in about half the time of the frozen
    dataclass's constructor (its slots set directly rather than through ``object.__setattr__``
    one field at a time): the detector builds its issued forecasts on frames with a time
    budget."""
    forecast = _new(Forecast)
    t, peak, t_peak, azimuth, elevation, name, duration, n, speed_bound, azimuth_bound, rms = (
        _SETTERS
    )
    t(forecast, t_s)
    peak(forecast, peak_speed_mps)
    t_peak(forecast, t_peak_s)
    azimuth(forecast, azimuth_deg)
    elevation(forecast, elevation_deg)
    name(forecast, method)
    duration(forecast, duration_s)
    n(forecast, n_samples)
    speed_bound(forecast, speed_error_bound)
    azimuth_bound(forecast, azimuth_error_bound_deg)
    rms(forecast, fit_rms_deg)
    return forecast


class Candidate:
    """A first forecast as the kernel's results give it, before a :class:`Forecast` is built:
    what the detector's gate reads (:mod:`throwopt.operator.firstgate`), the same values. One
    per detector, filled in place on every frame a first forecast is tried
    (:meth:`~throwopt.operator.forecast.forecaster.Forecaster.first_candidate`); most are not issued."""

    __slots__ = (
        "azimuth_error_bound_deg",
        "method",
        "peak_speed_mps",
        "speed_error_bound",
        "t_peak_s",
        "t_s",
    )

    def __init__(self) -> None:
        self.t_s = math.nan
        self.peak_speed_mps = math.nan
        self.t_peak_s = math.nan
        self.method = ""
        self.speed_error_bound = math.nan
        self.azimuth_error_bound_deg = math.nan
