"""What a forecast says: :class:`Forecast`, the value every forecast method returns."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Forecast"]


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
            ``"chain_two_clock_min_jerk"``, ``"arm_min_jerk"``, ``"min_jerk_grid"`` or
            ``"constant_acceleration"`` (the baseline); ``"min_jerk"`` when not given.
        duration_s: Fitted minimum-jerk duration ``T`` [s] (NaN for the baseline).
        n_samples: Number of samples fitted.
    """

    t_s: float
    peak_speed_mps: float
    t_peak_s: float
    azimuth_deg: float
    elevation_deg: float
    method: str = "min_jerk"
    duration_s: float = math.nan
    n_samples: int = 0

    @property
    def lead_time_s(self) -> float:
        """How long before the predicted peak the forecast was made [s]."""
        return self.t_peak_s - self.t_s
