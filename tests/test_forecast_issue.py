"""The forecast frame's one kernel call against the Python it replaces (a fast path against a
slow one): the chain's hand-over to its fallbacks and the error bounds (``select_kernel.c``
against ``Forecaster._bounded`` with ``bounds.with_bounds``), and the hand's causal velocity
(``velocity_kernel.c`` against ``velocity.fit_hand``).

Both sides run the same operations in the same order (the fallbacks' fits are the same kernel
calls on both), so the forecasts must agree bit for bit; the numpy reference of the fits is
``tests/test_forecast_kernel.py``'s.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast import Forecast
from throwopt.operator.forecast.kernel import load_kernel
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import Recording
from throwopt.operator.synthetic import (
    random_operator,
    random_throw,
    synthesize_throw,
)
from throwopt.operator.synthetic_families import family_set
from throwopt.operator.velocity import fit_hand

pytestmark = pytest.mark.skipif(load_kernel() is None, reason="no C compiler: numpy path only")


def _comparable(values: tuple[object, ...]) -> tuple[object, ...]:
    """``values`` with NaN made comparable (the bounds of a forecast without a table, the
    residual before a chain fit, are NaN)."""
    return tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in values)


def _values(forecast: Forecast) -> tuple[object, ...]:
    """Every field of ``forecast``, comparable."""
    return _comparable(dataclasses.astuple(forecast))


@pytest.fixture(scope="module")
def recordings() -> list[Recording]:
    """Family throws whose forecasts take every branch: the chain (one and two clocks), the
    hand path (straight and bowed lines) and the swing-twist arm."""
    out = []
    for family in ("one_clock", "distal_lag", "straight_line", "curved_path"):
        (_, throws) = family_set(family, 8200, n_operators=1, n_throws_each=1)[0]
        out.append(throws[0].recording)
    return out


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"chain_max_rms_deg": 0.2},  # the chain often refused: the hand path or the arm
        {"chain_max_rms_deg": 0.2, "line_max_rms_m": 0.0},  # no hand path: the arm
        {"chain_clocks": 1},  # no two-clock spread
    ],
)
def test_the_one_call_forecast_is_the_python_selection_bit_for_bit(
    recordings: list[Recording], overrides: dict
) -> None:
    # forecasts on every frame from 0.3 s before a throw's fastest sample to 0.1 s after it
    # (a detector that never starts: only the forecasts asked for run)
    config = DetectorConfig(min_start_speed_mps=1e9, **overrides)
    methods: set[str] = set()
    compared = 0
    for recording in recordings:
        frames = list(recording.frames())
        detector = ThrowDetector(config)
        forecaster = detector._forecaster
        assert forecaster.is_chain_compiled
        hand = np.asarray([f.hand_m for f in frames])
        speed = np.linalg.norm(np.diff(hand, axis=0), axis=1)
        t_fast = frames[int(np.nanargmax(speed))].t_s
        for frame in frames:
            detector.update(frame)
            t = frame.t_s
            if not t_fast - 0.3 <= t <= t_fast + 0.1 or math.isnan(detector.velocity_mps[0]):
                continue
            fast = forecaster.forecast(t)  # one kernel call
            rms_fast, spread_fast = forecaster.chain_rms_rad, forecaster.chain_spread
            slow = forecaster._bounded(t)  # the kernel's fits, Python's selection and bounds
            assert _values(fast) == _values(slow), (t, fast, slow)
            kept = (forecaster.chain_rms_rad, *forecaster.chain_spread)
            assert _comparable((rms_fast, *spread_fast)) == _comparable(kept), t
            methods.add(fast.method)
            compared += 1
    assert compared > 100
    if not overrides:
        assert {"chain_min_jerk", "chain_two_clock_min_jerk", "line_min_jerk"} <= methods, methods
    elif "line_max_rms_m" in overrides:
        assert "arm_min_jerk" in methods and "line_min_jerk" not in methods, methods
    elif "chain_max_rms_deg" in overrides:
        assert {"chain_min_jerk", "line_min_jerk", "arm_min_jerk"} <= methods, methods


def test_the_first_forecast_and_its_baseline_from_one_call(recordings: list[Recording]) -> None:
    # Forecaster.first (the chain, the fallbacks, the bounds and the baseline in one call)
    # against the forecast and the baseline asked for one at a time
    detector = ThrowDetector(DetectorConfig(min_start_speed_mps=1e9))
    forecaster = detector._forecaster
    compared = 0
    for frame in recordings[2].frames():
        detector.update(frame)
        if math.isnan(detector.velocity_mps[0]) or frame.t_s < 1.0:
            continue
        first, baseline = forecaster.first(frame.t_s)
        assert _values(first) == _values(forecaster._bounded(frame.t_s)), frame.t_s
        assert _values(baseline) == _values(forecaster.baseline(frame.t_s)), frame.t_s
        compared += 1
    assert compared > 50


@pytest.mark.parametrize(
    ("rate_hz", "window_s", "min_samples"),
    [(120.0, 0.03, 4), (240.0, 0.03, 4), (360.0, 0.012, 6), (240.0, 0.012, 5)],
)
def test_the_compiled_velocity_is_fit_hand_bit_for_bit(
    rate_hz: float, window_s: float, min_samples: int
) -> None:
    # on every frame of a throw with noise, dropouts and jitter, and with windows that must
    # stretch to hold enough samples (or give no estimate)
    rng = np.random.default_rng(int(rate_hz) + min_samples)
    operator = dataclasses.replace(
        random_operator(rng), rate_hz=rate_hz, noise_m=0.002, dropout_probability=0.1
    )
    sample = synthesize_throw(random_throw(rng), operator, rng)
    config = DetectorConfig(velocity_window_s=window_s, min_fit_samples=min_samples)
    detector = ThrowDetector(config)
    forecaster = detector._forecaster
    assert forecaster.is_velocity_compiled
    estimates = nones = 0
    for frame in sample.recording.frames():
        detector.update(frame)
        compiled = forecaster.fit_hand(frame.t_s)
        reference = fit_hand(detector._hand, frame.t_s, window_s, min_samples)
        if reference is None:
            assert compiled is None, frame.t_s
            nones += 1
            continue
        assert compiled is not None and tuple(compiled) == reference, frame.t_s
        estimates += 1
    assert estimates > 100 and nones >= 1
