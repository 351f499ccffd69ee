"""The person's forecast correction: how their forecasts miss, fitted on their practice throws.

One person's forecasts miss in a consistent way: the peak speed low by a few per cent (the
forecast's minimum-jerk model against their speed bell), the direction off by the marker
placement and their style, the elevation by their release. :func:`fit_correction` runs the
detector (with the settings calibration kept) over each practice throw and compares its first
forecast (any made before the throw's peak: the bias is the person's, whatever the lead) with
the throw's measured peak speed, azimuth and elevation:

* the **speed scale** is the median of measured peak over forecast peak; the **azimuth** and
  **elevation offsets** the medians of measured less forecast [deg] (a median: one odd throw
  of five does not move it);
* each is judged **leave-one-out**: every practice throw is corrected by the median of the
  *other* throws, and the correction is kept only when it lowers the mean error of these
  held-out throws by at least the component's margin (speed and azimuth in units of the bar,
  :data:`~throwopt.operator.calibrate_select.BAR_SPEED` and
  :data:`~throwopt.operator.calibrate_select.BAR_AZIMUTH_DEG`; elevation in degrees). A bias
  that five throws do not show consistently is left at none;
* the correction applies in full to forecasts made at least half the shortest practice lead
  before their peak, and in proportion to the lead nearer the peak, where a forecast is the
  measured speed (``DetectorConfig.forecast_correction_lead_s``).

The result is ``DetectorConfig`` settings (``forecast_speed_scale``,
``forecast_azimuth_offset_deg``, ``forecast_elevation_offset_deg``,
``forecast_correction_lead_s``), stored in the profile's ``detector`` entry like every fitted
setting.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from throwopt.operator.calibrate_select import (
    BAR_AZIMUTH_DEG,
    BAR_SPEED,
    MAX_WORSE,
    MISS_SCORE,
    ThrowTarget,
    first_forecast,
)
from throwopt.operator.config import DetectorConfig

__all__ = [
    "MIN_CORRECTED_THROWS",
    "CorrectionFit",
    "corrected_config",
    "fit_correction",
    "leave_one_out_medians",
]

#: Fewest practice throws with a first forecast a correction is fitted on.
MIN_CORRECTED_THROWS = 4
#: A component is kept when it lowers the held-out throws' mean error by at least this: speed
#: and azimuth in units of the bar, elevation in degrees.
SPEED_MARGIN = 0.1
AZIMUTH_MARGIN = 0.1
ELEVATION_MARGIN_DEG = 0.5
#: The correction is in full from this share of the shortest practice first-forecast lead.
FULL_LEAD_SHARE = 0.5
#: Largest azimuth or elevation offset fitted [deg], and the speed scale's range.
MAX_OFFSET_DEG = 30.0
SPEED_SCALE_RANGE = (0.5, 2.0)


@dataclass(frozen=True, slots=True)
class CorrectionFit:
    """What :func:`fit_correction` found.

    Attributes:
        settings: The kept correction as ``DetectorConfig`` field names (empty: none kept).
        n_throws: Practice throws with a first forecast (the correction's data).
        speed_scale, azimuth_offset_deg, elevation_offset_deg: The fitted medians (kept or
            not; NaN with too few throws).
        errors: ``(component, mean held-out error without, with, kept)`` for ``"speed"``,
            ``"azimuth"`` (bar units) and ``"elevation"`` [deg].
        score_without, score_with: Mean held-out score of the practice throws (the
            selection's score: the larger of the speed and azimuth errors in bar units, a
            throw without a first forecast before its peak :data:`MISS_SCORE`) without and
            with the kept
            components.
        within_without, within_with: Held-out throws within the bar, without and with.
    """

    settings: dict[str, float]
    n_throws: int
    speed_scale: float
    azimuth_offset_deg: float
    elevation_offset_deg: float
    errors: tuple[tuple[str, float, float, bool], ...]
    score_without: float
    score_with: float
    within_without: int
    within_with: int

    def to_json(self) -> dict[str, Any]:
        """The fit as JSON (``throwopt calibrate --json``'s ``correction``)."""
        return {
            "settings": dict(self.settings),
            "n_throws": self.n_throws,
            "speed_scale": self.speed_scale,
            "azimuth_offset_deg": self.azimuth_offset_deg,
            "elevation_offset_deg": self.elevation_offset_deg,
            "leave_one_out": [
                {"component": c, "error_without": b, "error_with": a, "kept": k}
                for c, b, a, k in self.errors
            ],
            "score_without": self.score_without,
            "score_with": self.score_with,
            "within_bar_without": self.within_without,
            "within_bar_with": self.within_with,
        }


def _wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    return (angle_deg + 180.0) % 360.0 - 180.0


def leave_one_out_medians(values: Sequence[float] | np.ndarray) -> np.ndarray:
    """For each entry, the median of the others (NaN entries are skipped; NaN where fewer than
    two others are finite)."""
    data = np.asarray(values, dtype=float)
    out = np.full(data.shape, math.nan)
    for i in range(data.size):
        others = np.delete(data, i)
        others = others[np.isfinite(others)]
        if others.size >= 2:
            out[i] = float(np.median(others))
    return out


def _helps(after: np.ndarray, before: np.ndarray, margin: float) -> bool:
    """Whether held-out errors ``after`` beat ``before`` (bar units): a mean lower by at least
    ``margin`` and no throw worse by more than
    :data:`~throwopt.operator.calibrate_select.MAX_WORSE`."""
    return bool(np.mean(after) <= np.mean(before) - margin and np.max(after - before) <= MAX_WORSE)


def _scores(speed_bar: np.ndarray, azimuth_bar: np.ndarray) -> np.ndarray:
    return np.minimum(np.maximum(speed_bar, azimuth_bar), MISS_SCORE)


def fit_correction(targets: Sequence[ThrowTarget], config: DetectorConfig) -> CorrectionFit:
    """The forecast correction of the person whose practice throws are ``targets``, on top of
    ``config`` (the settings calibration kept; a correction it already holds is composed
    with). See the module docstring."""
    forecasts = [first_forecast(t, config, is_lead_required=False) for t in targets]
    pairs = [(t, f) for t, f in zip(targets, forecasts, strict=True) if f is not None]
    n = len(pairs)
    if n < MIN_CORRECTED_THROWS:
        return CorrectionFit({}, n, math.nan, math.nan, math.nan, (), math.nan, math.nan, 0, 0)
    log_ratio = np.array([math.log(t.peak_speed_mps / f.peak_speed_mps) for t, f in pairs])
    azimuth = _wrap_deg(np.array([t.azimuth_deg - f.azimuth_deg for t, f in pairs]))
    elevation = np.array([t.elevation_deg - f.elevation_deg for t, f in pairs])
    misses = len(targets) - n

    def speed_bar(shift: np.ndarray | float) -> np.ndarray:
        # relative error of the forecast (times exp(shift)) against the measured peak
        return np.abs(np.exp(-(log_ratio - shift)) - 1.0) / BAR_SPEED

    def azimuth_bar(shift: np.ndarray | float) -> np.ndarray:
        return np.abs(_wrap_deg(azimuth - shift)) / BAR_AZIMUTH_DEG

    held_speed = leave_one_out_medians(log_ratio)
    held_azimuth = leave_one_out_medians(azimuth)
    held_elevation = leave_one_out_medians(elevation)
    speed_before, speed_after = speed_bar(0.0), speed_bar(held_speed)
    azimuth_before, azimuth_after = azimuth_bar(0.0), azimuth_bar(held_azimuth)
    keep_speed = _helps(speed_after, speed_before, SPEED_MARGIN)
    keep_azimuth = _helps(azimuth_after, azimuth_before, AZIMUTH_MARGIN)
    seen = np.isfinite(elevation) & np.isfinite(held_elevation)
    elevation_before = float(np.mean(np.abs(elevation[seen]))) if np.any(seen) else math.nan
    elevation_after = (
        float(np.mean(np.abs(elevation[seen] - held_elevation[seen]))) if np.any(seen) else math.nan
    )
    keep_elevation = bool(
        np.count_nonzero(seen) >= MIN_CORRECTED_THROWS
        and elevation_after <= elevation_before - ELEVATION_MARGIN_DEG
    )
    scale = float(np.clip(math.exp(float(np.median(log_ratio))), *SPEED_SCALE_RANGE))
    azimuth_offset = float(np.clip(np.median(azimuth), -MAX_OFFSET_DEG, MAX_OFFSET_DEG))
    finite_elevation = elevation[np.isfinite(elevation)]
    elevation_offset = (
        float(np.clip(np.median(finite_elevation), -MAX_OFFSET_DEG, MAX_OFFSET_DEG))
        if finite_elevation.size
        else math.nan
    )
    settings: dict[str, float] = {}
    if keep_speed:
        settings["forecast_speed_scale"] = round(config.forecast_speed_scale * scale, 4)
    if keep_azimuth:
        total = config.forecast_azimuth_offset_deg + azimuth_offset
        settings["forecast_azimuth_offset_deg"] = round(float(np.clip(total, -90.0, 90.0)), 3)
    if keep_elevation:
        total = config.forecast_elevation_offset_deg + elevation_offset
        settings["forecast_elevation_offset_deg"] = round(float(np.clip(total, -90.0, 90.0)), 3)
    if settings:
        shortest = min(f.lead_time_s for _, f in pairs)
        settings["forecast_correction_lead_s"] = round(max(FULL_LEAD_SHARE * shortest, 0.0), 4)
    without = _scores(speed_before, azimuth_before)
    with_kept = _scores(
        speed_after if keep_speed else speed_before,
        azimuth_after if keep_azimuth else azimuth_before,
    )
    total_n = len(targets)
    return CorrectionFit(
        settings=settings,
        n_throws=n,
        speed_scale=scale,
        azimuth_offset_deg=azimuth_offset,
        elevation_offset_deg=elevation_offset,
        errors=(
            ("speed", float(np.mean(speed_before)), float(np.mean(speed_after)), keep_speed),
            (
                "azimuth",
                float(np.mean(azimuth_before)),
                float(np.mean(azimuth_after)),
                keep_azimuth,
            ),
            ("elevation", elevation_before, elevation_after, keep_elevation),
        ),
        score_without=(float(np.sum(without)) + MISS_SCORE * misses) / total_n,
        score_with=(float(np.sum(with_kept)) + MISS_SCORE * misses) / total_n,
        within_without=int(np.count_nonzero(without <= 1.0)),
        within_with=int(np.count_nonzero(with_kept <= 1.0)),
    )


def corrected_config(config: DetectorConfig, fit: CorrectionFit) -> DetectorConfig:
    """``config`` with ``fit``'s kept correction."""
    changes: dict[str, Any] = dict(fit.settings)
    return dataclasses.replace(config, **changes) if changes else config
