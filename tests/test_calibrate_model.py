"""The person's forecast model: the rule that picks it (on held-out scores given per model), the
timing picked after it (on timely held-out scores given per timing, and the timely score's own
arithmetic on real first forecasts), and its place in a calibration of a lagging-elbow operator
(the report, the profile, the detector)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pytest

from throwopt.benchmarks.detect_accuracy import run_detector
from throwopt.benchmarks.detect_families import judge_family_throw
from throwopt.operator.calibrate import CalibrationSettings, fit
from throwopt.operator.calibrate_correct import CorrectionFit
from throwopt.operator.calibrate_model import (
    MODEL_CANDIDATES,
    TIMING_CANDIDATES,
    select_model,
    timely_score,
)
from throwopt.operator.calibrate_select import (
    BAR_AZIMUTH_DEG,
    BAR_SPEED,
    MISS_SCORE,
    ThrowTarget,
    first_forecast,
)
from throwopt.operator.config import DetectorConfig
from throwopt.operator.profile import OperatorProfile
from throwopt.operator.synthetic import OperatorSpec, ThrowSpec, synthesize_throw
from throwopt.operator.synthetic_families import (
    draw_operator,
    operator_rng,
    practice_session,
    throws_of,
)

CANDIDATES = (("one clock", {"chain_clocks": 1}), ("two clocks", {"chain_clocks": 2}))


def _fit(score: float, within: int, tag: float) -> CorrectionFit:
    """A correction fit with the given held-out score and count; ``tag`` marks which it is."""
    return CorrectionFit({"forecast_speed_scale": tag}, 5, tag, 0.0, 0.0, (), 2.0, score, 1, within)


class _Scores:
    """The correction fit of each model, by ``chain_clocks``; counts the models fitted."""

    def __init__(self, by_clocks: dict[int, tuple[float, int]]) -> None:
        self.by_clocks = by_clocks
        self.fitted: list[int] = []

    def __call__(self, targets: Sequence[ThrowTarget], config: DetectorConfig) -> CorrectionFit:
        self.fitted.append(config.chain_clocks)
        score, within = self.by_clocks[config.chain_clocks]
        return _fit(score, within, 1.0 + config.chain_clocks)


def _select(by_clocks: dict[int, tuple[float, int]], config: DetectorConfig | None = None):
    scores = _Scores(by_clocks)
    chosen = select_model(
        [], config or DetectorConfig(), 0.1, CANDIDATES, correct=scores, timings=()
    )
    return chosen, scores.fitted


def test_the_best_held_out_model_is_kept_with_its_own_correction() -> None:
    chosen, fitted = _select({0: (1.5, 2), 1: (1.2, 2), 2: (0.9, 3)})
    assert chosen.settings == {"chain_clocks": 2}
    assert chosen.correction.settings == {"forecast_speed_scale": 3.0}, "two clocks' correction"
    assert fitted == [0, 1, 2]
    assert [(n, k) for n, _, _, k in chosen.trials] == [
        ("current", False),
        ("one clock", False),
        ("two clocks", True),
    ]


@pytest.mark.parametrize(
    ("scores", "why"),
    [
        ({0: (1.0, 3), 1: (0.95, 3), 2: (1.0, 3)}, "lower by less than the margin"),
        ({0: (1.0, 3), 1: (0.5, 2), 2: (1.2, 4)}, "lower but fewer throws within the bar"),
        ({0: (1.0, 3), 1: (1.0, 3), 2: (math.nan, 5)}, "too few forecasts to fit on"),
    ],
)
def test_a_model_not_clearly_better_is_not_kept(
    scores: dict[int, tuple[float, int]], why: str
) -> None:
    chosen, _ = _select(scores)
    assert chosen.settings == {}, why
    assert chosen.correction.settings == {"forecast_speed_scale": 1.0}, "the current model's"
    assert chosen.trials[0][3] is True


def test_a_model_better_held_out_but_later_is_not_kept() -> None:
    # two clocks forecast the practice throws best, but later: fewer of them in time
    in_time = {0: (1.0, 3), 1: (1.0, 3), 2: (1.5, 2)}
    scores = _Scores({0: (1.5, 2), 1: (1.2, 2), 2: (0.9, 3)})
    chosen = select_model(
        [],
        DetectorConfig(),
        0.1,
        CANDIDATES,
        correct=scores,
        timings=(),
        timely=lambda _targets, config, _fit: in_time[config.chain_clocks],
    )
    assert chosen.settings == {"chain_clocks": 1}
    assert [(n, k) for n, _, _, k in chosen.trials] == [
        ("current", False),
        ("one clock", True),
        ("two clocks", False),
    ]
    assert chosen.in_time == (("current", 1.0, 3), ("one clock", 1.0, 3), ("two clocks", 1.5, 2))
    assert chosen.to_json()["in_time"][2] == {
        "model": "two clocks",
        "timely_score": 1.5,
        "within_bar_in_time": 2,
    }
    in_time[1] = (1.1, 3)  # one clock a little later too: the current model stays
    again = select_model(
        [],
        DetectorConfig(),
        0.1,
        CANDIDATES,
        correct=_Scores({0: (1.5, 2), 1: (1.2, 2), 2: (0.9, 3)}),
        timings=(),
        timely=lambda _targets, config, _fit: in_time[config.chain_clocks],
    )
    assert again.settings == {}


def test_a_model_beats_a_current_one_that_cannot_be_fitted() -> None:
    chosen, _ = _select({0: (math.nan, 0), 1: (2.5, 0), 2: (2.0, 0)})
    assert chosen.settings == {"chain_clocks": 2}
    both_unfitted, _ = _select({0: (math.nan, 0), 1: (math.nan, 0), 2: (math.nan, 0)})
    assert both_unfitted.settings == {}


def test_the_current_model_and_unknown_fields_are_not_tried_again() -> None:
    _, fitted = _select({1: (1.0, 3), 2: (0.5, 4)}, DetectorConfig(chain_clocks=1))
    assert fitted == [1, 2], "one clock is the current model: fitted once"
    scores = _Scores({0: (1.0, 3)})
    chosen = select_model(
        [], DetectorConfig(), 0.1, (("other", {"no_such_field": 1}),), correct=scores, timings=()
    )
    assert scores.fitted == [0] and chosen.settings == {}


EARLY = (("earlier", {"first_forecast_max_early_lead_s": 0.08}),)


def _timed(on_time: dict[float, tuple[float, int]], timings: Sequence = EARLY) -> tuple:
    """``select_model`` with the model scores fixed (the current model kept) and the timely
    score of each early-lead limit ``on_time``; the limits it fitted a correction for."""
    limits: list[float] = []

    def correct(targets: Sequence[ThrowTarget], config: DetectorConfig) -> CorrectionFit:
        limits.append(config.first_forecast_max_early_lead_s)
        return _fit(1.0, 3, 10.0 * config.first_forecast_max_early_lead_s)

    def timely(
        targets: Sequence[ThrowTarget], config: DetectorConfig, fit: CorrectionFit
    ) -> tuple[float, int]:
        assert fit.settings["forecast_speed_scale"] == 10.0 * config.first_forecast_max_early_lead_s
        return on_time[config.first_forecast_max_early_lead_s]

    chosen = select_model(
        [], DetectorConfig(), 0.1, (), correct=correct, timings=timings, timely=timely
    )
    return chosen, limits


def test_an_earlier_timing_that_forecasts_in_time_is_kept_with_its_correction() -> None:
    chosen, limits = _timed({0.05: (2.0, 1), 0.08: (1.2, 2)})
    assert chosen.settings == {"first_forecast_max_early_lead_s": 0.08}
    assert chosen.correction.settings == {"forecast_speed_scale": pytest.approx(0.8)}
    assert limits == [0.05, 0.08], "the current model's correction, then the timing's"
    assert [(n, s, c, k) for n, s, c, k in chosen.timing_trials] == [
        ("current", 2.0, 1, False),
        ("earlier", 1.2, 2, True),
    ]
    assert chosen.to_json()["timing_trials"][1]["kept"] is True


@pytest.mark.parametrize(
    ("on_time", "why"),
    [
        ({0.05: (1.0, 3), 0.08: (0.95, 3)}, "lower by less than the margin"),
        ({0.05: (1.0, 3), 0.08: (0.5, 2)}, "lower but fewer throws within the bar in time"),
        ({0.05: (1.0, 3), 0.08: (math.inf, 0)}, "too few first forecasts"),
    ],
)
def test_a_timing_not_clearly_better_is_not_kept(
    on_time: dict[float, tuple[float, int]], why: str
) -> None:
    chosen, _ = _timed(on_time)
    assert chosen.settings == {}, why
    assert chosen.correction.settings == {"forecast_speed_scale": pytest.approx(0.5)}
    assert chosen.timing_trials[0][3] is True


def test_no_timing_is_kept_against_one_the_practice_throws_could_not_judge() -> None:
    chosen, limits = _timed({0.05: (math.inf, 0), 0.08: (1.0, 3)})
    assert chosen.settings == {} and limits == [0.05, 0.08]
    assert [k for _, _, _, k in chosen.timing_trials] == [True, False]


def test_the_timing_is_tried_on_the_kept_model_and_both_are_written() -> None:
    seen: list[tuple[int, float]] = []

    def correct(targets: Sequence[ThrowTarget], config: DetectorConfig) -> CorrectionFit:
        key = (config.chain_clocks, config.first_forecast_max_early_lead_s)
        seen.append(key)
        score = {(0, 0.05): 1.5, (2, 0.05): 1.0}.get(key, 1.0)
        return _fit(score, 3, float(config.chain_clocks) + config.first_forecast_max_early_lead_s)

    def timely(
        targets: Sequence[ThrowTarget], config: DetectorConfig, fit: CorrectionFit
    ) -> tuple[float, int]:
        return {0.05: (2.0, 1), 0.08: (1.0, 3)}[config.first_forecast_max_early_lead_s]

    chosen = select_model(
        [], DetectorConfig(), 0.1, (("two clocks", {"chain_clocks": 2}),), correct, EARLY, timely
    )
    assert seen == [(0, 0.05), (2, 0.05), (2, 0.08)], "the timing on top of the two clocks"
    assert chosen.settings == {"chain_clocks": 2, "first_forecast_max_early_lead_s": 0.08}
    assert chosen.correction.settings == {"forecast_speed_scale": pytest.approx(2.08)}


def test_the_current_timing_is_not_tried_again() -> None:
    chosen, limits = _timed(
        {0.05: (1.0, 3)}, (("same", {"first_forecast_max_early_lead_s": 0.05}),)
    )
    assert limits == [0.05] and chosen.timing_trials == ()


def test_the_default_timings_only_let_the_first_forecast_come_earlier() -> None:
    default = DetectorConfig()
    for _, settings in TIMING_CANDIDATES:
        assert set(settings) == {"first_forecast_max_early_lead_s"}
        assert settings["first_forecast_max_early_lead_s"] > default.first_forecast_max_early_lead_s


@pytest.fixture(scope="module")
def practice() -> list[tuple[ThrowTarget, object]]:
    """Five one-clock practice throws and the defaults' first forecast of each."""
    rng = np.random.default_rng(23)
    operator = OperatorSpec(still_s=0.2)
    out = []
    for speed in (6.0, 8.0, 10.0, 12.0, 14.0):
        item = synthesize_throw(ThrowSpec(peak_speed_mps=speed), operator, rng)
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
        forecast = first_forecast(target, DetectorConfig(), is_lead_required=False)
        assert forecast is not None, f"the {speed} m/s throw has a first forecast"
        out.append((target, forecast))
    return out


def _kept(*names: str) -> CorrectionFit:
    return CorrectionFit(dict.fromkeys(names, 1.0), 5, 1.0, 0.0, 0.0, (), 1.0, 1.0, 0, 0)


def test_the_timely_score_corrects_by_the_other_throws_and_misses_the_late_ones(
    practice: list,
) -> None:
    config = DetectorConfig()
    ratios = np.array([1.2, 1.25, 1.3, 1.35, 1.4])  # the measured peak over the forecast's
    offsets = np.array([2.0, 2.5, 3.0, 3.5, 4.0])  # the measured azimuth less the forecast's
    targets = [
        dataclasses.replace(
            target,
            peak_speed_mps=forecast.peak_speed_mps * k,
            azimuth_deg=forecast.azimuth_deg + d,
        )
        for (target, forecast), k, d in zip(practice, ratios, offsets, strict=True)
    ]
    # uncorrected: each throw misses by its own bias
    raw = np.maximum(np.abs(1.0 / ratios - 1.0) / BAR_SPEED, offsets / BAR_AZIMUTH_DEG)
    score, within = timely_score(targets, config, _kept())
    assert score == pytest.approx(np.mean(np.minimum(raw, MISS_SCORE)), rel=1e-9)
    assert within == int(np.sum(raw <= 1.0))
    # corrected by the median of the other four (the middle two's mean)
    held_k = np.exp(
        [
            np.mean(np.log(r))
            for r in ((1.3, 1.35), (1.3, 1.35), (1.25, 1.35), (1.25, 1.3), (1.25, 1.3))
        ]
    )
    held_d = np.array([3.25, 3.25, 3.0, 2.75, 2.75])
    speed_bar = np.abs(held_k / ratios - 1.0) / BAR_SPEED
    azimuth_bar = np.abs(offsets - held_d) / BAR_AZIMUTH_DEG
    both = np.maximum(speed_bar, azimuth_bar)
    score, within = timely_score(
        targets, config, _kept("forecast_speed_scale", "forecast_azimuth_offset_deg")
    )
    assert score == pytest.approx(np.mean(both), rel=1e-9)
    assert within == int(np.sum(both <= 1.0)) >= 4, "the correction brings most within the bar"
    # a throw whose first forecast comes under 30 ms before its (moved) peak is a miss
    first_lead = practice[0][0].t_peak_s - practice[0][1].t_s
    late = [dataclasses.replace(targets[0], t_peak_s=practice[0][1].t_s + 0.01), *targets[1:]]
    assert first_lead > 0.01
    score_late, within_late = timely_score(
        late, config, _kept("forecast_speed_scale", "forecast_azimuth_offset_deg")
    )
    assert within_late == within - int(both[0] <= 1.0)
    assert score_late == pytest.approx(score + (MISS_SCORE - both[0]) / 5, rel=1e-9)


#: The detector whose model the lagging operator's calibration replaces: the one clock's peak
#: speed and time (``chain_two_clock_speed_weight=0``; with the default blend the current
#: model already serves this operator as well as the two clocks do).
ONE_CLOCK_SPEED = DetectorConfig(chain_two_clock_speed_weight=0.0)


@pytest.fixture(scope="module")
def lagging() -> tuple:
    """A lagging-elbow operator of a tuning seed (the two-clock speed suits them, the one
    clock's does not), calibrated on five practice throws against :data:`ONE_CLOCK_SPEED`,
    and their next five throws."""
    rng = operator_rng("distal_lag", 302, 0)
    person = draw_operator("distal_lag", rng)
    practice = [p.recording for p in practice_session(person, rng, 5)]
    return fit(practice, base=ONE_CLOCK_SPEED), practice, throws_of(person, rng, 5)


def test_the_calibration_reports_each_model_and_keeps_the_winner(lagging: tuple) -> None:
    result, _, _ = lagging
    model = result.model
    assert model is not None
    names = [n for n, _, _, _ in model.trials]
    # the candidate with the one clock's speed is the base's own model: not tried
    assert names == ["current", *(n for n, _ in MODEL_CANDIDATES[:2])]
    assert MODEL_CANDIDATES[2][1] == {"chain_two_clock_speed_weight": 0.0}
    assert [k for _, _, _, k in model.trials] == [False, False, True]
    assert model.settings == {"chain_clocks": 2}
    current, kept = model.trials[0], model.trials[2]
    assert kept[1] <= current[1] - CalibrationSettings().model_margin and kept[2] >= current[2]
    assert kept[1] == model.correction.score_with
    assert result.correction is model.correction
    assert result.profile.detector["chain_clocks"] == 2
    for key, value in model.correction.settings.items():
        assert result.profile.detector[key] == value
    report = result.to_json()
    assert [t["model"] for t in report["model"]["trials"]] == names


def _within(throws: list, config: DetectorConfig) -> int:
    judged = [judge_family_throw(run_detector(t.recording, config), t.truth) for t in throws]
    return sum(j["within_10pct_3deg"] for j in judged)


def test_the_kept_model_forecasts_the_next_throws_better(lagging: tuple) -> None:
    result, practice, next_throws = lagging
    profile = OperatorProfile.from_json(result.profile.to_json())
    config = profile.detector_config(ONE_CLOCK_SPEED)
    assert config.chain_clocks == 2 and isinstance(config.chain_clocks, int)
    without = fit(
        practice, settings=CalibrationSettings(model_margin=1e9), base=ONE_CLOCK_SPEED
    ).profile
    assert "chain_clocks" not in without.detector, "no model is clearly better by 1e9"
    with_model, without_model = (
        _within(next_throws, config),
        _within(next_throws, without.detector_config(ONE_CLOCK_SPEED)),
    )
    assert with_model >= without_model + 2, (with_model, without_model)
