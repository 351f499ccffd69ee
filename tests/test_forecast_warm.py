"""The first forecast's frames without building what they drop, and the warm frames before a
throw (``ThrowDetector._warm``): neither may change a forecast or an event.

``Forecaster.first_candidate`` hands the gate the kernel's results without building the
``Forecast`` (``issue_candidate`` builds it when the gate opens); it must say what
``Forecaster.first`` says. The warm frames run the kernel and the first forecast's Python in
three stages on the frames before a likely start; a detector that never warms must issue the
same events, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.kernel import load_kernel
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import Recording
from throwopt.operator.synthetic_families import family_set

pytestmark = pytest.mark.skipif(load_kernel() is None, reason="no C compiler: numpy path only")


def _comparable(value: object) -> object:
    """``value`` (an event, a forecast or a tuple of them) as a tuple with NaN comparable."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = tuple(_comparable(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, tuple):
        return tuple(_comparable(v) for v in value)
    return value


@pytest.fixture(scope="module")
def recordings() -> list[Recording]:
    """Throws of families whose first forecasts take the chain, the hand path and the
    swing-twist arm, at 120-360 Hz."""
    out = []
    for family in ("one_clock", "straight_line", "curved_path", "slow_fast"):
        (_, throws) = family_set(family, 8300, n_operators=1, n_throws_each=2)[0]
        out.extend(throw.recording for throw in throws)
    return out


def test_the_candidate_says_what_the_first_forecast_says(recordings: list[Recording]) -> None:
    # on every frame from 1 s on (a detector that never starts: only the calls asked for run)
    detector = ThrowDetector(DetectorConfig(min_start_speed_mps=1e9))
    reference = ThrowDetector(DetectorConfig(min_start_speed_mps=1e9))
    forecaster, slow = detector._forecaster, reference._forecaster
    candidates = 0
    for frame in recordings[1].frames():
        detector.update(frame)
        reference.update(frame)
        t = frame.t_s
        if math.isnan(detector.velocity_mps[0]) or t < 1.0:
            continue
        expected = slow.first(t)
        candidate = forecaster.first_candidate(t)
        if candidate is None:  # the fallbacks in Python: first() on the same call's results
            assert _comparable(forecaster.first(t)) == _comparable(expected), t
        else:
            first = expected[0]
            seen = (
                candidate.t_s,
                candidate.peak_speed_mps,
                candidate.t_peak_s,
                candidate.method,
                candidate.speed_error_bound,
                candidate.azimuth_error_bound_deg,
            )
            assert _comparable(seen) == _comparable(
                (
                    first.t_s,
                    first.peak_speed_mps,
                    first.t_peak_s,
                    first.method,
                    first.speed_error_bound,
                    first.azimuth_error_bound_deg,
                )
            ), t
            assert _comparable(forecaster.issue_candidate(t)) == _comparable(expected), t
            candidates += 1
        kept = (forecaster.chain_rms_rad, *forecaster.chain_spread)
        assert _comparable(kept) == _comparable((slow.chain_rms_rad, *slow.chain_spread)), t
    assert candidates > 50


def test_warm_frames_change_no_event(recordings: list[Recording]) -> None:
    stages: set[int] = set()
    starts = 0
    for recording in recordings:
        warming = ThrowDetector(DetectorConfig())
        cold = ThrowDetector(DetectorConfig())
        assert warming._is_warming
        cold._is_warming = False
        for frame in recording.frames():
            last_warm = warming.last_warm_s
            events = warming.update(frame)
            assert _comparable(tuple(events)) == _comparable(tuple(cold.update(frame))), frame.t_s
            if warming.last_warm_s != last_warm:
                stages.add(warming._warm_stage)
            starts += sum(type(e).__name__ == "ThrowStarted" for e in events)
            assert warming.chain_fit_rms_deg == cold.chain_fit_rms_deg or (
                math.isnan(warming.chain_fit_rms_deg) and math.isnan(cold.chain_fit_rms_deg)
            ), frame.t_s
    assert stages == {0, 1, 2}
    assert starts >= len(recordings) - 1  # the throws are detected (one may be missed)
