"""The chain's compiled fallbacks against their numpy references (a fast path against a slow
one): the hand-path forecast, the swing-twist forecast and the speed bell.

On every frame of a few family throws whose hand moves on a straight or bowed line (and of
lagged throws, where the path is not a line), the kernel's ``call_line`` and
:func:`throwopt.operator.forecast.line.line_forecast` must agree, and so must ``call_arm`` and
:func:`throwopt.operator.forecast.arm.arm_forecast`, and ``call_grid`` and
:func:`throwopt.operator.forecast.grid.grid_forecast`: both None, or the same samples, peak
speed, peak time, direction, duration (and the path's RMS residual) to rounding. The kernel
sums in another order than numpy (sequential against pairwise) and multiplies by ``1 / T``
where numpy divides, so the two differ by ~1e-13; a larger difference means another grid
point, sample or fast phase.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ThrowStarted
from throwopt.operator.forecast.arm import arm_forecast
from throwopt.operator.forecast.grid import grid_forecast
from throwopt.operator.forecast.kernel import load_kernel
from throwopt.operator.forecast.line import line_forecast
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic_families import family_set

SPEED_REL = 1e-9
ANGLE_DEG = 1e-7
TIME_S = 1e-9
RMS_M = 1e-9  # absolute: a near-perfect fit's residual is a difference of two large sums
PREDICTION_STEP_S = 0.0025  # the prediction grid of both forecasts


def _same_peak_time(fast_s: float, slow_s: float, label: object) -> None:
    """Equal peak times, or -- where the predicted speed is flat to rounding (a tie between
    prediction samples, the peak speeds checked equal by the caller) -- whole steps apart."""
    steps = (fast_s - slow_s) / PREDICTION_STEP_S
    assert abs(steps - round(steps)) * PREDICTION_STEP_S < TIME_S, (label, fast_s, slow_s)


pytestmark = pytest.mark.skipif(load_kernel() is None, reason="no C compiler: numpy path only")


@pytest.mark.parametrize(
    ("family", "seed", "min_restarted"),
    [
        ("straight_line", 8200, 0),
        ("curved_path", 8201, 0),
        ("mixed", 8202, 10),
        ("distal_lag", 8203, 0),
    ],
)
def test_the_compiled_hand_path_is_the_numpy_one(
    family: str, seed: int, min_restarted: int
) -> None:
    """The kernel's hand path is numpy's on every frame, including those where the first fit is
    not one line and the fit starts again later (``line_restart_fraction``; ``min_restarted``
    of them at least: the mixed operators' trunk carries the hand before the throw)."""
    config = DetectorConfig()
    once = dataclasses.replace(config, line_restart_fraction=config.line_start_fraction)
    compared = bowed = restarted = 0
    for _, throws in family_set(family, seed, n_operators=1, n_throws_each=2):
        for made in throws:
            detector = ThrowDetector(config)
            forecaster = detector._forecaster
            bound = forecaster.bound_kernel
            assert bound is not None
            arm, history = detector._arm, detector._history
            for frame in made.recording.frames():
                detector.update(frame)
                if not detector.velocity_mps[0] == detector.velocity_mps[0]:
                    continue
                speed = math.hypot(*detector.velocity_mps)
                if speed < 1.0:  # the hanging arm: no movement to fit (both None, checked
                    continue  # on the slower frames of each throw below)
                t = frame.t_s
                slow = line_forecast(config, forecaster._chain_grid, history, t, arm)
                fast = bound.line(t, arm.head, arm.count, history.head, history.count)
                label = (family, t)
                assert (fast is None) == (slow is None), (label, fast, slow)
                if fast is None or slow is None:
                    continue
                reference, rms_m = slow
                peak, t_peak, azimuth, elevation, duration, n_samples, fast_rms_m = fast
                assert int(n_samples) == reference.n_samples, label
                assert peak == pytest.approx(reference.peak_speed_mps, rel=SPEED_REL), label
                _same_peak_time(t_peak, reference.t_peak_s, label)
                assert abs(azimuth - reference.azimuth_deg) < ANGLE_DEG, label
                assert abs(elevation - reference.elevation_deg) < ANGLE_DEG, label
                assert duration == pytest.approx(reference.duration_s, rel=SPEED_REL), label
                assert abs(fast_rms_m - rms_m) < RMS_M, label
                compared += 1
                bowed += rms_m < config.line_max_rms_m
                first_fit = line_forecast(once, forecaster._chain_grid, history, t, arm)
                restarted += first_fit is not None and first_fit[0].n_samples > n_samples
    assert compared > 60, compared
    assert bowed > 10, bowed  # frames where the path fit would be used
    assert restarted >= min_restarted, restarted


@pytest.mark.parametrize(
    ("family", "seed"), [("curved_path", 8205), ("distal_lag", 8206), ("mixed", 8207)]
)
def test_the_compiled_swing_twist_forecast_is_the_numpy_one(family: str, seed: int) -> None:
    config = DetectorConfig()
    compared = 0
    for _, throws in family_set(family, seed, n_operators=1, n_throws_each=2):
        for made in throws:
            detector = ThrowDetector(config)
            forecaster = detector._forecaster
            bound = forecaster.bound_kernel
            assert bound is not None
            arm, history = detector._arm, detector._history
            for frame in made.recording.frames():
                detector.update(frame)
                if not detector.velocity_mps[0] == detector.velocity_mps[0]:
                    continue
                if math.hypot(*detector.velocity_mps) < 1.0:
                    # the hanging arm: a flat predicted speed whose fast phase may end one
                    # sample apart at rounding (a tie, not a throw)
                    continue
                t = frame.t_s
                reference = arm_forecast(config, forecaster._arm_grid, arm, history, t)
                fast = bound.arm(t, arm.head, arm.count, history.head, history.count)
                label = (family, t)
                assert (fast is None) == (reference is None), (label, fast, reference)
                if fast is None or reference is None:
                    continue
                peak, t_peak, azimuth, elevation, duration, n_samples = fast
                assert int(n_samples) == reference.n_samples, label
                assert peak == pytest.approx(reference.peak_speed_mps, rel=SPEED_REL), label
                _same_peak_time(t_peak, reference.t_peak_s, label)
                assert abs(azimuth - reference.azimuth_deg) < ANGLE_DEG, label
                assert abs(elevation - reference.elevation_deg) < ANGLE_DEG, label
                assert duration == pytest.approx(reference.duration_s, rel=SPEED_REL), label
                compared += 1
    assert compared > 10, compared


def test_the_compiled_speed_bell_is_the_numpy_one() -> None:
    config = DetectorConfig()
    compared = 0
    for family, seed in (("one_clock", 8208), ("curved_path", 8209)):
        for _, throws in family_set(family, seed, n_operators=1, n_throws_each=1):
            detector = ThrowDetector(config)
            forecaster = detector._forecaster
            bound = forecaster.bound_kernel
            assert bound is not None
            history = detector._history
            for k, frame in enumerate(throws[0].recording.frames()):
                detector.update(frame)
                if history.count == 0 or k % 3:
                    continue
                t = frame.t_s
                reference = grid_forecast(config, history, t)
                fast = bound.grid(t, history.head, history.count)
                assert fast is not None, t
                peak, t_peak, azimuth, elevation, duration, n_samples = fast
                label = (family, t)
                assert int(n_samples) == reference.n_samples, label
                assert peak == pytest.approx(reference.peak_speed_mps, rel=SPEED_REL, abs=1e-12)
                assert abs(t_peak - reference.t_peak_s) < TIME_S, label
                assert abs(azimuth - reference.azimuth_deg) < ANGLE_DEG, label
                assert abs(elevation - reference.elevation_deg) < ANGLE_DEG, label
                assert duration == pytest.approx(reference.duration_s, rel=SPEED_REL), label
                compared += 1
    assert compared > 200, compared


def test_the_detector_issues_the_same_hand_path_forecasts_with_the_kernel() -> None:
    # end to end on straight-line throws: the first forecast (often the hand path's) and the
    # refits with the kernel and with the numpy reference
    compiled, reference = DetectorConfig(), DetectorConfig(compiled_forecast=False)
    methods = []
    for _, throws in family_set("straight_line", 8204, n_operators=2, n_throws_each=1):
        for made in throws:
            runs = []
            for config in (compiled, reference):
                detector = ThrowDetector(config)
                runs.append(
                    [
                        (e.t_s, e.forecast)
                        for frame in made.recording.frames()
                        for e in detector.update(frame)
                        if isinstance(e, ThrowStarted)
                    ]
                )
            fast, slow = runs
            assert len(fast) == len(slow) == 1, runs
            (t_fast, a), (t_slow, b) = fast[0], slow[0]
            assert t_fast == t_slow
            assert a.method == b.method
            assert a.peak_speed_mps == pytest.approx(b.peak_speed_mps, rel=SPEED_REL)
            assert abs(a.azimuth_deg - b.azimuth_deg) < ANGLE_DEG
            assert np.isclose(a.speed_error_bound, b.speed_error_bound, rtol=1e-9, equal_nan=True)
            methods.append(a.method)
    assert "line_min_jerk" in methods, methods
