"""The detector's per-frame code: start rule 5 (the elbow moves with the hand) on a wrapped arm
ring against the elbow's known speed, and the issued forecasts' constructor against the
dataclass's."""

from __future__ import annotations

import dataclasses
import math

import pytest

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.result import Forecast, forecast_of
from throwopt.operator.intent import ThrowDetector, is_arm_swinging

RATE_HZ = 240.0
ELBOW_SPEED_MPS = 0.6  # the elbow moves along x at this speed


@pytest.fixture(scope="module")
def detector() -> ThrowDetector:
    """A detector whose arm ring has wrapped (600 samples into 256 slots), the elbow moving
    along x at ``ELBOW_SPEED_MPS``."""
    d = ThrowDetector(DetectorConfig(compiled_forecast=False))
    for k in range(600):
        t = k / RATE_HZ
        ex = ELBOW_SPEED_MPS * t
        d._arm.push(t, 0.0, 0.0, 1.4, ex, 0.1, 1.2, ex + 0.3, 0.1, 1.5)
    assert d._arm.count == d._arm.capacity and d._arm.head != 0
    return d


@pytest.mark.parametrize("ratio", [0.5, 0.9, 1.1, 2.0])
def test_rule_five_reads_the_elbow_speed_of_the_wrapped_ring(
    detector: ThrowDetector, ratio: float
) -> None:
    cfg = detector.config
    t = 599 / RATE_HZ
    # a slow hand whose elbow moves at `ratio` times the least the rule asks for
    hand_speed = ELBOW_SPEED_MPS / (ratio * cfg.min_elbow_speed_fraction)
    assert hand_speed < cfg.max_forearm_only_speed_mps
    assert is_arm_swinging(cfg, detector._arm, t, hand_speed, 0.0) is (ratio >= 1.0)


def test_rule_five_needs_a_recent_arm_sample(detector: ThrowDetector) -> None:
    cfg = detector.config
    t = 599 / RATE_HZ + 2.0 * cfg.max_marker_hold_s
    assert not is_arm_swinging(cfg, detector._arm, t, 1.0, 0.0)
    # a fast hand needs no elbow
    assert is_arm_swinging(cfg, detector._arm, t, cfg.max_forearm_only_speed_mps, 0.0)


def test_forecast_of_is_the_dataclass_constructor() -> None:
    names = [field.name for field in dataclasses.fields(Forecast)]
    values = [0.25 + k for k in range(len(names))]
    values[names.index("method")] = "line_min_jerk"
    values[names.index("n_samples")] = 17
    made = forecast_of(*values)
    expected = Forecast(*values)
    assert type(made) is Forecast
    assert made == expected and repr(made) == repr(expected)
    assert [getattr(made, name) for name in names] == values
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.t_s = 1.0  # type: ignore[misc]
    baseline = forecast_of(
        1.0, 2.0, 3.0, 4.0, 5.0, "constant_acceleration", math.nan, 0, *[math.nan] * 3
    )
    assert repr(baseline) == repr(Forecast(1.0, 2.0, 3.0, 4.0, 5.0, "constant_acceleration"))
