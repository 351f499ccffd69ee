"""The first forecast's gate (``DetectorConfig.is_first_forecast_gated``): detection may fire
early, but the forecast a plan is made on waits until the motion determines it."""

from __future__ import annotations

import pytest

from throwopt.errors import ConfigError
from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ThrowEnded, ThrowStarted
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic_families import family_non_throws, family_set

UNGATED = DetectorConfig(is_first_forecast_gated=False)


def _events(recording, config: DetectorConfig) -> list:
    detector = ThrowDetector(config)
    return [event for frame in recording.frames() for event in detector.update(frame)]


def _wrap(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


def _is_good(start: ThrowStarted, truth) -> bool:
    """The issue's bar: within 15 % / 5 deg, at least 30 ms before the true peak (or half-way
    from the onset when that is shorter)."""
    forecast = start.forecast
    need_s = min(0.03, 0.5 * (truth.t_peak_s - truth.t_onset_s))
    return (
        truth.t_peak_s - forecast.t_s >= need_s - 1e-9
        and abs(forecast.peak_speed_mps / truth.peak_speed_mps - 1.0) <= 0.15
        and abs(_wrap(forecast.azimuth_deg - truth.azimuth_deg)) <= 5.0
    )


def test_the_gate_delays_the_first_forecast_and_it_is_better_for_it() -> None:
    # one-clock and lagged operators of a tuning seed: the gate changes no detection (one
    # ThrowStarted and one ThrowEnded per throw, with and without it), never emits earlier,
    # keeps the time the rules held, and no fewer first forecasts pass the bar
    good = {True: 0, False: 0}
    n_throws = 0
    for family in ("one_clock", "distal_lag"):
        for _, throws in family_set(family, seed=300, n_operators=3, n_throws_each=3):
            for made in throws:
                n_throws += 1
                truth = made.truth
                assert truth is not None
                starts = {}
                for gated, config in ((True, DetectorConfig()), (False, UNGATED)):
                    events = _events(made.recording, config)
                    start = [e for e in events if isinstance(e, ThrowStarted)]
                    ends = [e for e in events if isinstance(e, ThrowEnded)]
                    assert len(start) == 1 and len(ends) == 1, (family, gated, events)
                    starts[gated] = start[0]
                    good[gated] += _is_good(start[0], truth)
                assert starts[True].t_s >= starts[False].t_s
                assert starts[True].t_rules_s == starts[False].t_rules_s
                assert starts[True].t_s <= truth.t_peak_s + 0.03  # never long after the peak
    assert n_throws == 18
    assert good[True] >= good[False], good
    assert good[True] >= 0.5 * n_throws, good


def test_the_gate_makes_no_throw_of_a_non_throw() -> None:
    for sample in family_non_throws(301, n_each=1):
        starts = [
            e for e in _events(sample.recording, DetectorConfig()) if isinstance(e, ThrowStarted)
        ]
        assert starts == [], sample.kind


@pytest.mark.parametrize(
    "field",
    [
        "first_forecast_max_lead_s",
        "first_forecast_min_speed_fraction",
        "first_forecast_max_speed_bound",
        "first_forecast_max_azimuth_bound_deg",
    ],
)
def test_gate_settings_must_be_finite_and_not_negative(field: str) -> None:
    for bad in (-0.1, float("nan")):
        with pytest.raises(ConfigError, match=field):
            DetectorConfig(**{field: bad})
