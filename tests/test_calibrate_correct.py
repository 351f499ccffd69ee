"""The person's forecast correction: its arithmetic on one forecast, the leave-one-out medians,
its fit on practice throws whose measured peaks are the forecasts with a known bias, and its
use by the detector through the profile."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from throwopt.errors import ConfigError
from throwopt.operator.calibrate_correct import (
    corrected_config,
    fit_correction,
    leave_one_out_medians,
)
from throwopt.operator.calibrate_select import ThrowTarget, first_forecast
from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast import Forecast
from throwopt.operator.forecast.forecaster import corrected
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic import OperatorSpec, ThrowSpec, synthesize_throw

FACING_DEG = 15.0
OPERATOR = OperatorSpec(upper_arm_m=0.31, forearm_m=0.26, rate_hz=240.0, noise_m=0.001)
SPEEDS_MPS = (11.0, 13.5, 15.0, 12.0, 16.5)
#: The person's bias: the measured peak against the forecast, and measured less forecast
#: azimuth and elevation [deg], with a spread about it whose median is 0.
SCALE, AZIMUTH_DEG, ELEVATION_DEG = 1.15, 4.0, -6.0
SPREAD = (0.0, 0.01, -0.01, 0.02, -0.02)


def _forecast(lead_s: float) -> Forecast:
    return Forecast(1.0, 10.0, 1.0 + lead_s, 178.0, 80.0, speed_error_bound=0.1)


def test_the_correction_scales_turns_and_tapers_near_the_peak() -> None:
    config = DetectorConfig(
        forecast_speed_scale=1.2,
        forecast_azimuth_offset_deg=5.0,
        forecast_elevation_offset_deg=15.0,
        forecast_correction_lead_s=0.04,
    )
    full = corrected(_forecast(0.05), config)
    assert full.peak_speed_mps == pytest.approx(12.0, abs=1e-12)
    assert full.azimuth_deg == pytest.approx(-177.0, abs=1e-12), "178 + 5 wraps to -177"
    assert full.elevation_deg == 90.0, "80 + 15 is kept at the vertical"
    assert full.speed_error_bound == 0.1, "the relative bound is kept"
    half = corrected(_forecast(0.02), config)  # half the full lead: half the correction
    assert half.peak_speed_mps == pytest.approx(11.0, abs=1e-12)
    assert half.azimuth_deg == pytest.approx(-179.5, abs=1e-12)
    assert half.elevation_deg == pytest.approx(87.5, abs=1e-12)
    assert corrected(_forecast(-0.01), config).peak_speed_mps == 10.0, "past the peak: none"
    plain = _forecast(0.05)
    assert corrected(plain, DetectorConfig()) is plain


@pytest.mark.parametrize(
    "field, value",
    [
        ("forecast_speed_scale", 0.0),
        ("forecast_speed_scale", math.nan),
        ("forecast_azimuth_offset_deg", 91.0),
        ("forecast_elevation_offset_deg", math.inf),
        ("forecast_correction_lead_s", -0.01),
    ],
)
def test_a_correction_out_of_range_is_refused(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        DetectorConfig(**{field: value})


def test_leave_one_out_medians() -> None:
    held = leave_one_out_medians([1.0, 2.0, 3.0, 4.0, 10.0])
    # the median of the other four: the mean of their middle two
    np.testing.assert_allclose(held, [3.5, 3.5, 3.0, 2.5, 2.5], atol=1e-15)
    held = leave_one_out_medians([1.0, math.nan, 5.0])
    assert math.isnan(held[0]) and held[1] == 3.0 and math.isnan(held[2])


@pytest.fixture(scope="module")
def practice() -> list[tuple[ThrowTarget, Forecast]]:
    """Five practice throws with the defaults' first forecast of each."""
    rng = np.random.default_rng(17)
    config = DetectorConfig(forward_azimuth_deg=FACING_DEG)
    out = []
    for speed in SPEEDS_MPS:
        spec = ThrowSpec(azimuth_deg=FACING_DEG, peak_speed_mps=speed)
        item = synthesize_throw(spec, dataclasses.replace(OPERATOR, still_s=0.2), rng)
        truth = item.truth
        assert truth is not None
        target = ThrowTarget.of(
            item.recording,
            truth.t_peak_s,
            truth.peak_speed_mps,
            truth.azimuth_deg,
            truth.duration_s,
            truth.elevation_deg,
        )
        forecast = first_forecast(target, config)
        assert forecast is not None, f"the {speed} m/s throw has a first forecast"
        out.append((target, forecast))
    return out


def _biased(practice: list[tuple[ThrowTarget, Forecast]], scale: float) -> list[ThrowTarget]:
    """The practice throws with measured peaks at the forecasts times the person's bias."""
    return [
        dataclasses.replace(
            target,
            peak_speed_mps=forecast.peak_speed_mps * scale * (1.0 + spread),
            azimuth_deg=forecast.azimuth_deg + AZIMUTH_DEG + 10.0 * spread,
            elevation_deg=forecast.elevation_deg + ELEVATION_DEG + 20.0 * spread,
        )
        for (target, forecast), spread in zip(practice, SPREAD, strict=True)
    ]


def test_a_consistent_bias_is_fitted_and_corrects_the_forecasts(
    practice: list[tuple[ThrowTarget, Forecast]],
) -> None:
    config = DetectorConfig(forward_azimuth_deg=FACING_DEG)
    targets = _biased(practice, SCALE)
    fit = fit_correction(targets, config)
    assert fit.n_throws == len(SPEEDS_MPS)
    # the medians of the bias (the spread's median is 0)
    assert fit.settings["forecast_speed_scale"] == pytest.approx(SCALE, abs=1e-4)
    assert fit.settings["forecast_azimuth_offset_deg"] == pytest.approx(AZIMUTH_DEG, abs=1e-3)
    assert fit.settings["forecast_elevation_offset_deg"] == pytest.approx(ELEVATION_DEG, abs=1e-3)
    shortest = min(f.lead_time_s for _, f in practice)
    assert fit.settings["forecast_correction_lead_s"] == pytest.approx(0.5 * shortest, abs=1e-4)
    assert fit.within_without == 0 and fit.within_with == len(SPEEDS_MPS)
    # the detector with the correction forecasts each throw within the bar
    own = corrected_config(config, fit)
    for target in targets:
        forecast = first_forecast(target, own)
        assert forecast is not None
        assert abs(forecast.peak_speed_mps / target.peak_speed_mps - 1.0) <= 0.10
        assert abs(forecast.azimuth_deg - target.azimuth_deg) <= 3.0


def test_no_bias_is_no_correction(practice: list[tuple[ThrowTarget, Forecast]]) -> None:
    config = DetectorConfig(forward_azimuth_deg=FACING_DEG)
    # the measured peaks scattered about the forecasts, no consistent bias
    targets = [
        dataclasses.replace(
            target,
            peak_speed_mps=forecast.peak_speed_mps * (1.0 + 3.0 * spread),
            azimuth_deg=forecast.azimuth_deg + 100.0 * spread,
            elevation_deg=forecast.elevation_deg - 100.0 * spread,
        )
        for (target, forecast), spread in zip(practice, SPREAD, strict=True)
    ]
    fit = fit_correction(targets, config)
    assert fit.settings == {}, fit.errors
    assert fit.score_with == fit.score_without
    assert corrected_config(config, fit) is config


def test_the_detector_applies_the_correction_to_every_forecast(
    practice: list[tuple[ThrowTarget, Forecast]],
) -> None:
    target, _ = practice[0]
    plain = ThrowDetector(DetectorConfig(forward_azimuth_deg=FACING_DEG))
    own = ThrowDetector(
        DetectorConfig(
            forward_azimuth_deg=FACING_DEG,
            forecast_speed_scale=1.1,
            forecast_azimuth_offset_deg=-2.0,
            forecast_elevation_offset_deg=3.0,
        )
    )
    checked = 0
    for frame in target.frames:
        plain.update(frame)
        own.update(frame)
        if target.t_peak_s - 0.06 <= frame.t_s <= target.t_peak_s - 0.01:
            raw, fixed = plain.forecast(frame.t_s), own.forecast(frame.t_s)
            assert fixed.peak_speed_mps == pytest.approx(1.1 * raw.peak_speed_mps, rel=1e-12)
            azimuth = (raw.azimuth_deg - 2.0 + 180.0) % 360.0 - 180.0
            assert fixed.azimuth_deg == pytest.approx(azimuth, abs=1e-9)
            assert fixed.elevation_deg == pytest.approx(raw.elevation_deg + 3.0, abs=1e-9)
            checked += 1
    assert checked >= 8
