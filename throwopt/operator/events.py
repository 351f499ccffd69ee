"""The detector's events: a throw started (with its first forecast), a forecast refined, a
throw ended."""

from __future__ import annotations

import math
from dataclasses import dataclass

from throwopt.operator.forecast import Forecast

__all__ = ["ForecastUpdated", "ThrowEnded", "ThrowEvent", "ThrowStarted"]


@dataclass(frozen=True, slots=True)
class ThrowStarted:
    """A throw is under way: ``forecast`` is the first forecast (plan from this one), made at
    ``t_s``; the start rules first held at ``t_rules_s`` (<= ``t_s``: the first forecast waits,
    at most ``first_forecast_max_delay_s``, until the elbow has begun to extend; NaN: same as
    ``t_s``)."""

    t_s: float
    forecast: Forecast
    baseline: Forecast
    t_rules_s: float = math.nan

    @property
    def t_detected_s(self) -> float:
        """When the start rules held [s]."""
        return self.t_s if math.isnan(self.t_rules_s) else self.t_rules_s


@dataclass(frozen=True, slots=True)
class ForecastUpdated:
    """A refined forecast made at ``t_s`` while the throw lasts."""

    t_s: float
    forecast: Forecast


@dataclass(frozen=True, slots=True)
class ThrowEnded:
    """The throw that started at ``t_start_s`` ended at ``t_s`` (``reason``: ``"rules"`` or
    ``"timeout"``)."""

    t_s: float
    t_start_s: float
    reason: str = "rules"


ThrowEvent = ThrowStarted | ForecastUpdated | ThrowEnded
