"""throwopt.evaluate: the maths checked independently, and the experiment on a planner double."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from plan_double import make_double_plan
from scipy.stats import spearmanr

from throwopt.ball import predict_measurement
from throwopt.cli import main
from throwopt.cli._common import to_jsonable
from throwopt.evaluate import (
    EvaluationError,
    angle_difference_deg,
    recorded_trials,
    run_experiment,
    spearman,
    synthetic_trials,
)
from throwopt.model import load_model

pytestmark = pytest.mark.timeout(120)


@pytest.mark.parametrize(
    ("a", "b", "expected"),
    [
        (10.0, 350.0, 20.0),
        (-170.0, 170.0, 20.0),
        (170.0, -170.0, -20.0),
        (5.0, 5.0, 0.0),
        (0.0, 180.0, 180.0),
    ],
)
def test_angle_difference_wraps(a: float, b: float, expected: float) -> None:
    assert angle_difference_deg(a, b) == pytest.approx(expected, abs=1e-12)
    assert math.isnan(angle_difference_deg(math.nan, 1.0))


def test_spearman_matches_scipy_with_ties_and_nans() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = rng.integers(0, 6, size=12).astype(float)
        y = x + rng.normal(0, 2, size=12)
        y[3] = math.nan
        keep = np.isfinite(y)
        expected = spearmanr(x[keep], y[keep]).statistic
        assert spearman(x, y) == pytest.approx(expected, abs=1e-12)
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0, abs=1e-12)
    assert math.isnan(spearman([1, 2], [1, 2]))


def test_synthetic_trials_are_seeded_and_distinct() -> None:
    a, b = synthetic_trials(2, seed=11), synthetic_trials(2, seed=11)
    assert [t.hand.azimuth_deg for t in a] == [t.hand.azimuth_deg for t in b]
    assert a[0].hand.azimuth_deg != a[1].hand.azimuth_deg
    assert all(t.kind == "synthetic" and np.isfinite(t.hand.peak_speed_mps) for t in a)
    with pytest.raises(EvaluationError):
        synthetic_trials(-1)


def test_recorded_trials_skip_with_a_message_when_absent(tmp_path) -> None:
    trials, message = recorded_trials(tmp_path / "nowhere")
    assert trials == [] and message is not None and "absent" in message


def test_experiment_on_a_planner_double() -> None:
    model = load_model()
    trials = synthetic_trials(2, seed=8302)
    experiment = run_experiment(
        trials,
        model=model,
        solve=lambda request, deadline_s: make_double_plan(model, request),
        planner_latency_s=0.002,
    )
    payload = json.loads(json.dumps(to_jsonable(experiment.to_json())))
    assert len(payload["trials"]) == 2
    for result in experiment.results:
        manual, assist = result.manual, result.assist
        assert manual is not None and assist is not None
        assert np.all(manual.alpha == 0.0), "manual mode must keep alpha at 0"
        assert manual.plan_outcome == ""
        if assist.plan_outcome == "accepted":
            assert assist.alpha.max() > 0.99
            # where the plan aimed, recomputed independently from the double's plan
            request_plan = make_double_plan(
                model,
                _request_of(result),
            )
            assert request_plan.release is not None
            aim = predict_measurement(
                request_plan.release.ball_position_m,
                request_plan.release.ball_velocity_mps,
                -model.arm.shoulder_height_m,
            )
            assert np.isfinite(result.plan_speed_mps)
            assert aim.speed_mps > 0
    summary = experiment.summary
    assert summary["counts"]["trials"] == 2
    assert set(summary["checks"]) >= {"plan_direction_median_deg", "speed_rank_correlation"}
    for check in summary["checks"].values():
        assert isinstance(check["holds"], bool)


def _request_of(result):
    from throwopt.planner.result import PlanRequest

    return PlanRequest(
        result.forecast_azimuth_deg, result.forecast_elevation_deg, result.forecast_robot_speed_mps
    )


def test_cli_rejects_a_negative_trial_count(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--trials", "-1", "--recorded", "0"]) == 2
    assert "--trials" in capsys.readouterr().err
