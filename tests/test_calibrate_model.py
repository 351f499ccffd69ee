"""The person's forecast model: the rule that picks it (on held-out scores given per model), and
its place in a calibration of a lagging-elbow operator (the report, the profile, the detector)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import pytest

from throwopt.benchmarks.detect_accuracy import run_detector
from throwopt.benchmarks.detect_families import judge_family_throw
from throwopt.operator.calibrate import CalibrationSettings, fit
from throwopt.operator.calibrate_correct import CorrectionFit
from throwopt.operator.calibrate_model import MODEL_CANDIDATES, select_model
from throwopt.operator.calibrate_select import ThrowTarget
from throwopt.operator.config import DetectorConfig
from throwopt.operator.profile import OperatorProfile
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
    chosen = select_model([], config or DetectorConfig(), 0.1, CANDIDATES, correct=scores)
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
        [], DetectorConfig(), 0.1, (("other", {"no_such_field": 1}),), correct=scores
    )
    assert scores.fitted == [0] and chosen.settings == {}


@pytest.fixture(scope="module")
def lagging() -> tuple:
    """A lagging-elbow operator of a tuning seed (the two-clock speed suits them, the default
    model's does not), calibrated on five practice throws, and their next five throws."""
    rng = operator_rng("distal_lag", 303, 2)
    person = draw_operator("distal_lag", rng)
    practice = [p.recording for p in practice_session(person, rng, 5)]
    return fit(practice), practice, throws_of(person, rng, 5)


def test_the_calibration_reports_each_model_and_keeps_the_winner(lagging: tuple) -> None:
    result, _, _ = lagging
    model = result.model
    assert model is not None
    names = [n for n, _, _, _ in model.trials]
    assert names == ["current", *(n for n, _ in MODEL_CANDIDATES)]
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
    config = profile.detector_config()
    assert config.chain_clocks == 2 and isinstance(config.chain_clocks, int)
    without = fit(practice, settings=CalibrationSettings(model_margin=1e9)).profile
    assert "chain_clocks" not in without.detector, "no model is clearly better by 1e9"
    with_model, without_model = (
        _within(next_throws, config),
        _within(next_throws, without.detector_config()),
    )
    assert with_model >= without_model + 2, (with_model, without_model)
