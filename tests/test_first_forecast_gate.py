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


def _forecast(lead_s: float, method: str, speed_bound: float, azimuth_bound_deg: float):
    from throwopt.operator.forecast import Forecast

    return Forecast(
        t_s=1.0,
        peak_speed_mps=10.0,
        t_peak_s=1.0 + lead_s,
        azimuth_deg=0.0,
        elevation_deg=0.0,
        method=method,
        duration_s=0.15,
        speed_error_bound=speed_bound,
        azimuth_error_bound_deg=azimuth_bound_deg,
    )


@pytest.mark.parametrize("method", ["chain_min_jerk", "line_min_jerk"])
def test_a_forecast_that_puts_its_peak_far_ahead_has_not_settled(method: str) -> None:
    # the speed fraction and the bounds open the gate only within first_forecast_max_early_lead_s
    # of the predicted peak: an unsettled fit puts its peak too low and too late, so the hand
    # looks well up its bell and the bounds (read off that fraction) look tight
    from throwopt.operator.firstgate import is_first_due, is_path_due

    config = DetectorConfig()
    early = config.first_forecast_max_early_lead_s
    near = config.first_forecast_max_lead_s
    assert near < early
    fast = 0.8 * 10.0  # the hand at 0.8 of the forecast peak: past the speed fraction
    slow = 0.2 * 10.0
    tight = (0.05, 1.0)
    wide = (0.6, 90.0)
    mid = 0.5 * (near + early)
    gates = [is_first_due] + ([is_path_due] if method == "line_min_jerk" else [])
    for gate in gates:
        far = _forecast(early + 0.01, method, *tight)
        assert not gate(config, far, 100.0, fast), (gate.__name__, "far ahead")
        between = _forecast(mid, method, *wide)
        assert gate(config, between, 100.0, fast), (gate.__name__, "fraction, not far")
        assert not gate(config, between, 100.0, slow), (gate.__name__, "nothing says settled")
        assert gate(config, _forecast(mid, method, *tight), 100.0, slow), gate.__name__
        assert not gate(config, between, -1.0, fast), (gate.__name__, "hand slowing down")
    # a predicted peak within first_forecast_max_lead_s is due by itself (not a path forecast
    # before the elbow extends: that one needs the fraction or the bounds too)
    assert is_first_due(config, _forecast(0.5 * near, method, *wide), 100.0, slow)
    if method == "line_min_jerk":
        assert not is_path_due(config, _forecast(0.5 * near, method, *wide), 100.0, slow)


def test_a_slow_start_with_no_fast_phase_ahead_is_dropped(caplog) -> None:  # type: ignore[no-untyped-def]
    # a head scratch of a tuning seed: the hand, lowered from behind the head, passes the start
    # speed while forward, raised, behind the elbow and with the elbow moving; every forecast
    # says the hand is at or past its peak. The start is dropped at its end (without that rule
    # the forced first forecast there emits a ThrowStarted), and the debug log says why
    from throwopt.operator.synthetic_specs import ALL_NON_THROW_KINDS

    kinds = ALL_NON_THROW_KINDS[: ALL_NON_THROW_KINDS.index("head_scratch") + 1]
    scratch = family_non_throws(8300, n_each=4, kinds=kinds)[-1]
    assert scratch.kind == "head_scratch"
    with caplog.at_level("DEBUG", logger="throwopt.operator.intent"):
        events = _events(scratch.recording, DetectorConfig())
    assert [e for e in events if isinstance(e, ThrowStarted)] == []
    assert any("no fast phase ahead" in r.getMessage() for r in caplog.records), (
        "the rules must have held on this scratch for the test to mean anything"
    )
