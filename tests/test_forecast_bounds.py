"""The forecasts' error bounds (:mod:`throwopt.operator.forecast.bounds`) against the synthetic
truth, and the detector's slow-start rules (a gentle toss starts a throw, a wave or a lowered
arm does not)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from throwopt.errors import ConfigError
from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowEnded, ThrowStarted
from throwopt.operator.forecast.bounds import error_bounds
from throwopt.operator.forecast.chain import ChainGrid
from throwopt.operator.forecast.line import line_forecast
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic import (
    OperatorSpec,
    ThrowSpec,
    random_operator,
    synthesize_non_throw,
    synthesize_throw,
)


def _wrap(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


def test_error_bounds_shrink_as_the_hand_nears_its_peak() -> None:
    early = error_bounds("chain_min_jerk", 0.3)
    late = error_bounds("chain_min_jerk", 0.95)
    assert early[0] > late[0] > 0.0 and early[1] > late[1] > 0.0
    assert error_bounds("chain_min_jerk", 2.0) == error_bounds("chain_min_jerk", 1.0)
    assert all(math.isnan(x) for x in error_bounds("constant_acceleration", 0.5))
    assert error_bounds("arm_min_jerk", 0.0)[1] <= 180.0


def test_the_truth_lies_within_the_stated_bounds_on_unseen_operators() -> None:
    # 40 throws of every style (one clock and distal lags, straight and curved, 3-18 m/s,
    # 120-360 Hz) on seeds the bounds were not fitted on: the stated ~90 % bound holds in at
    # least 80 % of all forecasts (first and refits), for speed and azimuth separately
    rng = np.random.default_rng(8091)
    inside_speed = inside_azimuth = total = 0
    for _ in range(40):
        operator = random_operator(rng)
        spec = ThrowSpec(
            azimuth_deg=float(rng.uniform(-40.0, 40.0)),
            peak_speed_mps=float(rng.uniform(3.0, 18.0)),
            release_pitch_rad=float(rng.uniform(0.9, 1.6)),
            cocked_yaw_rad=float(rng.uniform(0.0, 1.0)),
            pause_s=float(rng.uniform(0.0, 0.15)),
            distal_lag_s=float(rng.choice([0.0, rng.uniform(0.01, 0.05)])),
        )
        sample = synthesize_throw(spec, operator, rng)
        truth = sample.truth
        assert truth is not None
        detector = ThrowDetector()
        for frame in sample.recording.frames():
            for event in detector.update(frame):
                if isinstance(event, ThrowStarted | ForecastUpdated):
                    f = event.forecast
                    assert f.speed_error_bound > 0.0 and f.azimuth_error_bound_deg > 0.0, f
                    total += 1
                    error = abs(f.peak_speed_mps / truth.peak_speed_mps - 1.0)
                    inside_speed += error <= f.speed_error_bound
                    azimuth_error = abs(_wrap(f.azimuth_deg - truth.azimuth_deg))
                    inside_azimuth += azimuth_error <= f.azimuth_error_bound_deg
    assert total >= 80
    assert inside_speed >= 0.8 * total, (inside_speed, total)
    assert inside_azimuth >= 0.8 * total, (inside_azimuth, total)


def _starts(sample, config: DetectorConfig | None = None) -> list[ThrowStarted]:
    detector = ThrowDetector(config)
    out = []
    for frame in sample.recording.frames():
        out += [e for e in detector.update(frame) if isinstance(e, ThrowStarted)]
    return out


def test_a_gentle_toss_is_a_throw() -> None:
    # 3-4 m/s tosses of several operators and rates: each is detected once, before its peak
    rng = np.random.default_rng(515)
    for k in range(6):
        operator = OperatorSpec(rate_hz=float(rng.choice([120.0, 240.0, 360.0])))
        spec = ThrowSpec(peak_speed_mps=float(rng.uniform(3.0, 4.0)))
        sample = synthesize_throw(spec, operator, rng)
        assert sample.truth is not None and sample.truth.peak_speed_mps < 4.5
        starts = _starts(sample)
        assert len(starts) == 1, k
        assert starts[0].t_s < sample.truth.t_peak_s - 0.03, k
        # with the former 7 m/s threshold it never starts
        assert not _starts(sample, DetectorConfig(min_start_speed_mps=7.0)), k


def test_waves_and_lowered_arms_are_not_throws() -> None:
    # the slow-start rules (the elbow moves with the hand, the hand does not fall, the elbow
    # extends): 30 waves (which end by letting the raised arm down) start nothing; without
    # those rules, at the same 2.4 m/s threshold, some do
    rng = np.random.default_rng(616)
    bare = DetectorConfig(max_forearm_only_speed_mps=2.4)
    fired = fired_bare = 0
    for _ in range(30):
        sample = synthesize_non_throw("wave", random_operator(rng), rng)
        fired += bool(_starts(sample))
        fired_bare += bool(_starts(sample, bare))
    assert fired == 0
    assert fired_bare > 0


def test_the_hand_line_forecast_fits_straight_lines_and_not_joint_swings() -> None:
    # noise-free throws whose hand moves on a straight Cartesian line, forecast 10 ms before the
    # peak from the detector's history: the line fits (residual within line_max_rms_m), its
    # direction is the truth's within 1 deg and its peak within 10 %; on one-clock joint throws
    # (curved hand paths) a straight line's residual is above line_max_rms_m (the default fit
    # bows the line to follow them: tests/test_hand_path.py)
    config = DetectorConfig(line_bow_sigma_m=0.0)
    grid = ChainGrid.from_config(config)
    rng = np.random.default_rng(717)
    for k in range(8):
        is_line = k % 2 == 0
        spec = ThrowSpec(
            azimuth_deg=float(rng.uniform(-30.0, 30.0)),
            peak_speed_mps=float(rng.uniform(6.0, 12.0)),
            hand_path="line" if is_line else "joint",
        )
        sample = synthesize_throw(spec, OperatorSpec(rate_hz=240.0), rng)
        truth = sample.truth
        assert truth is not None
        detector = ThrowDetector()
        t_now = 0.0
        for frame in sample.recording.frames():
            if frame.t_s > truth.t_peak_s - 0.01:
                break
            detector.update(frame)
            t_now = frame.t_s
        fit = line_forecast(config, grid, detector._history, t_now, detector._arm)
        assert fit is not None, k
        forecast, rms_m = fit
        if not is_line:
            assert rms_m > config.line_max_rms_m, (k, rms_m)
            continue
        assert rms_m <= config.line_max_rms_m, (k, rms_m)
        assert forecast.method == "line_min_jerk"
        assert abs(_wrap(forecast.azimuth_deg - truth.azimuth_deg)) < 1.0, (k, forecast, truth)
        assert abs(forecast.peak_speed_mps / truth.peak_speed_mps - 1.0) < 0.10, (k, forecast)


def test_a_start_refused_by_its_forecast_leaves_no_events() -> None:
    # min_peak_speed_mps above any throw: the start is refused, no ThrowStarted and no
    # ThrowEnded; at 0 the same throw starts and ends once
    sample = synthesize_throw(ThrowSpec(), OperatorSpec(rate_hz=240.0), np.random.default_rng(3))
    for floor, expected in ((100.0, 0), (0.0, 1)):
        detector = ThrowDetector(DetectorConfig(min_peak_speed_mps=floor))
        events = [e for frame in sample.recording.frames() for e in detector.update(frame)]
        assert sum(isinstance(e, ThrowStarted) for e in events) == expected, floor
        assert sum(isinstance(e, ThrowEnded) for e in events) == expected, floor


def test_the_slow_start_settings_are_checked() -> None:
    for name in ("min_elbow_speed_fraction", "max_descent_fraction", "line_max_rms_m"):
        with pytest.raises(ConfigError, match=name):
            DetectorConfig(**{name: -0.1})
    with pytest.raises(ConfigError, match="line_start_fraction"):
        DetectorConfig(line_start_fraction=1.0)
