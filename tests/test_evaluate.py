"""throwopt.experiment (evaluate, trials, throw, result, summary): the maths checked
independently, and the experiment on a planner double."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings

import numpy as np
import pytest
from plan_double import NOT_AIMED_CHECK, DoubleExperiment, make_double_plan

from throwopt.cli import main
from throwopt.experiment.summary import spearman
from throwopt.experiment.throw import angle_difference_deg, plan_aim
from throwopt.experiment.trials import EvaluationError, recorded_trials, synthetic_trials
from throwopt.jsonio import to_jsonable
from throwopt.planner.result import Plan
from throwopt.robot.model import load_model
from throwopt.sim.ball import predict_measurement
from throwopt.sim.lockstep import LOAD_POCKET_UP, SIMULATE_DT_S, real_planner, simulate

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


def _average_ranks_by_counting(values: np.ndarray) -> np.ndarray:
    """1-based ranks, ties sharing the mean of their ranks: below + (equal + 1) / 2."""
    return np.array([np.sum(values < v) + (np.sum(values == v) + 1) / 2 for v in values])


def _spearman_by_hand(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's correlation of the average ranks, from its definition."""
    rx, ry = _average_ranks_by_counting(x), _average_ranks_by_counting(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    return float(rx @ ry / math.sqrt((rx @ rx) * (ry @ ry)))


def test_spearman_uses_average_ranks_for_ties_and_drops_nans() -> None:
    # by hand: ranks x (1, 2.5, 2.5, 4), y (1, 3, 2, 4): 4.5 / sqrt(4.5 * 5); ordinal ranks for
    # the tie would give 0.8, the lowest rank (1, 2, 2, 4) 0.9435
    assert spearman([1, 2, 2, 3], [1, 3, 2, 4]) == pytest.approx(4.5 / math.sqrt(22.5), abs=1e-15)
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = rng.integers(0, 6, size=12).astype(float)
        y = x + rng.normal(0, 2, size=12)
        y[3] = math.nan
        keep = np.isfinite(y)
        expected = _spearman_by_hand(x[keep], y[keep])
        assert spearman(x, y) == pytest.approx(expected, abs=1e-12)
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0, abs=1e-12)
    assert math.isnan(spearman([1, 2], [1, 2]))  # fewer than 3 pairs
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a constant side is NaN, not scipy's warning
        assert math.isnan(spearman([1, 2, 3], [5, 5, 5]))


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


@pytest.mark.slow
def test_experiment_on_a_planner_double(double_experiment: DoubleExperiment) -> None:
    """Two operators through both modes, planned by the double: the manual run keeps alpha at 0
    and asks for nothing; the assist run takes each throw's plan, hands the arm over to it and
    throws; each trial's plan figures are where the plan the arm ran aimed; the summary counts
    every throw and plan."""
    model, experiment, served = (
        double_experiment.model,
        double_experiment.experiment,
        double_experiment.served,
    )
    payload = json.loads(json.dumps(to_jsonable(experiment.to_json())))
    assert [row["name"] for row in payload["trials"]] == ["syn-00", "syn-01"]
    thrown = [plan for plan in served if plan.status.is_usable]  # the double refuses re-plans
    assert len(thrown) == 2, [plan.status for plan in served]
    for result, plan in zip(experiment.results, thrown, strict=True):
        manual, assist = result.manual, result.assist
        assert manual is not None and assist is not None
        assert np.all(manual.alpha == 0.0), "manual mode must keep alpha at 0"
        assert manual.plan_outcome == ""
        assert assist.plan_outcome == "accepted", assist.plan_message
        assert assist.alpha.max() > 0.99
        assert manual.is_thrown and assist.is_thrown
        aim = plan_aim(plan, model, -model.arm.shoulder_height_m)
        assert (result.plan_azimuth_deg, result.plan_speed_mps) == (aim.azimuth_deg, aim.speed_mps)
    summary = experiment.summary
    counts = summary["counts"]
    assert counts["trials"] == 2 and counts["plans_accepted"] == 2
    assert counts["manual_thrown"] == 2 and counts["assist_thrown"] == 2
    assert counts["assist_compared_with_plan"] == 2
    plan_direction = summary["assist_vs_plan"]["direction_deg"]
    assert summary["checks"]["plan_direction_worst_deg"] == {
        "value": plan_direction["worst"],
        "bound": 2.0,
        "holds": plan_direction["worst"] <= 2.0,
    }
    assert set(summary["checks"]) == {
        "plan_direction_median_deg",
        "plan_direction_worst_deg",
        "plan_speed_median_pct",
        "plan_speed_worst_pct",
        "hand_direction_median_deg",
        "manual_clearly_worse",
        "speed_rank_correlation",
    }


def test_cli_rejects_a_negative_trial_count(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:  # argparse refuses it
        main(["evaluate", "--trials", "-1", "--recorded", "0"])
    assert exit_info.value.code == 2
    assert "--trials" in capsys.readouterr().err


@pytest.mark.slow
def test_a_second_plan_from_a_fast_start_throws_where_it_aimed() -> None:
    """Seed 19's fifth operator, its first plan failing and the second asked from the faster
    state 10 ms on (the real planner; ``run_experiment`` meets this about once in 64 throws).
    At the simulator's 0.5 ms step this ball crosses the net's 12 um preload 20 ms into the
    plan, flies off and goes tens of degrees wide; at ``SIMULATE_DT_S`` it goes where the plan
    aimed."""
    import dataclasses

    from throwopt.experiment.evaluate import run_trial
    from throwopt.planner.envelope import reachable_speed
    from throwopt.planner.result import Plan, PlanStatus

    assert SIMULATE_DT_S <= 1e-4
    model = load_model()
    planner = real_planner(model)
    requests = []

    def solve(request, deadline_s: float) -> Plan:
        requests.append(request)
        if len(requests) == 1:  # the first attempt fails, as it may on a loaded machine
            return Plan(PlanStatus.TIMEOUT, "failed on purpose", 10.0, request, (), "", "")
        # a generous budget: the test is about the throw, not the solver's time
        return planner(dataclasses.replace(request, timeout_ms=200.0), 0.2)

    trial = synthetic_trials(8, 19)[4]
    result = run_trial(
        trial,
        model=model,
        solve=solve,
        envelope=reachable_speed(model.urdf_path),
        planner_latency_s=0.01,
    )
    # two plan requests (and a re-plan once the hand's peak is measured, if it asks for one)
    assert len([r for r in requests if r.release_frames is None]) == 2
    assert result.assist is not None and result.assist.plan_outcome == "accepted"
    assert abs(angle_difference_deg(result.assist.azimuth_deg, result.plan_azimuth_deg)) < 2.0
    # within 1 %: the plan's aim is filmed from where the ball leaves the head, as the ball is
    # (0.45 %; measured from the lift-off instead, 1.4 %)
    assert abs(result.assist.speed_mps / result.plan_speed_mps - 1.0) < 0.01


@pytest.mark.slow
def test_a_ball_flung_out_in_the_wind_up_is_left_out_and_counted(
    double_experiment: DoubleExperiment,
) -> None:
    """The default seed's seventh operator, with the manual command unfiltered
    (``ClientConfig.manual_filter=None``): the mocap noise on its hard wind-up, copied, shakes
    the head until the ball flies out backwards 0.2 s before the detector fires, in both modes:
    that trial says nothing about the assistance. With the default 1 Euro filter the same
    operator's ball stays in the head until the plan throws it. Beside it in the summary, a
    thrown trial of the shared double experiment."""
    from throwopt.experiment.evaluate import run_trial
    from throwopt.experiment.summary import summarize
    from throwopt.experiment.trials import DEFAULT_SEED
    from throwopt.planner.envelope import reachable_speed
    from throwopt.teleop.config import ClientConfig

    model = load_model()
    envelope = reachable_speed(model.urdf_path)
    trials = synthetic_trials(8, DEFAULT_SEED)

    def run(index: int, config: ClientConfig | None = None):
        return run_trial(
            trials[index],
            model=model,
            solve=lambda request, deadline_s: make_double_plan(model, request),
            envelope=envelope,
            config=config if config is not None else ClientConfig(plan_check=NOT_AIMED_CHECK),
            planner_latency_s=0.002,
        )

    normal = double_experiment.experiment.results[0]
    results = [run(6, ClientConfig(manual_filter=None, plan_check=NOT_AIMED_CHECK)), normal]
    flung = results[0]
    kept = run(6)
    assert kept.assist is not None and kept.assist.plan_outcome == "accepted"
    assert kept.assist.release_t_s > kept.assist.plan_start_t_s
    assert not kept.ball_lost_before_assist
    assert flung.manual is not None and flung.assist is not None
    assert flung.assist.release_t_s < flung.detected_t_s  # gone before any throw was seen
    assert abs(angle_difference_deg(flung.manual.azimuth_deg, flung.trial.hand.azimuth_deg)) > 90
    assert flung.ball_lost_before_assist
    assert normal.assist is not None and normal.assist.plan_outcome == "accepted"
    assert normal.assist.release_t_s > normal.assist.plan_start_t_s
    assert not normal.ball_lost_before_assist
    summary = summarize(results)
    assert summary["ball_lost_before_assist"] == [flung.trial.name]
    assert summary["counts"]["ball_lost_before_assist"] == 1
    # only the other trial's throws are in the figures
    assert summary["assist_vs_plan"]["direction_deg"]["count"] == 1
    assert summary["manual_vs_hand"]["direction_deg"]["count"] == 1
    assert payload_row(flung)["ball_lost_before_assist"] is True


def payload_row(result) -> dict:
    return json.loads(json.dumps(to_jsonable(result.to_json())))


def test_plan_aim_films_the_ideal_flight_from_where_the_ball_leaves_the_head() -> None:
    import pinocchio as pin

    from throwopt.planner.factory import default_planner
    from throwopt.planner.request import PlanRequest
    from throwopt.sim.ball import DEFAULT_DRAG, Flight, camera_samples, fly, measure_throw

    model = load_model()
    plan = default_planner(model).solve(PlanRequest(10.0, -20.0, 5.0))
    assert plan.status.is_usable and plan.release is not None
    floor = -model.arm.shoulder_height_m
    aim = plan_aim(plan, model, floor)
    # independently: the same flight, the head placed by Pinocchio from the plan's samples
    release = plan.release
    flight = fly(
        release.ball_position_m,
        release.ball_velocity_mps,
        floor_z_m=floor,
        drag=DEFAULT_DRAG,
        t0_s=release.t_s,
    )
    data = model.pin_model.createData()
    normal_local = np.asarray(model.arm.pocket_normal_local)
    out = None
    for k, t in enumerate(flight.t_s):
        j = int(np.argmin(np.abs(plan.t_s - t)))
        pin.framesForwardKinematics(model.pin_model, data, plan.q_rad[j])
        frame = data.oMf[model.ball_frame_id]
        if (flight.position_m[k] - frame.translation) @ (frame.rotation @ normal_local) >= 0.03:
            out = k
            break
    assert out is not None and 0.010 < flight.t_s[out] - release.t_s < 0.060
    filmed = Flight(
        flight.t_s[out:], flight.position_m[out:], flight.velocity_mps[out:], floor, True
    )
    samples = camera_samples(filmed)
    expected = measure_throw(samples.t_s, samples.position_m, floor_z_m=floor)
    assert aim.speed_mps == pytest.approx(expected.speed_mps, rel=1e-9)
    assert aim.azimuth_deg == pytest.approx(expected.azimuth_deg, abs=1e-9)
    # not the measurement from the lift-off (the flight's first 30 mm are not filmed)
    lift_off = predict_measurement(release.ball_position_m, release.ball_velocity_mps, floor)
    assert abs(aim.speed_mps / lift_off.speed_mps - 1.0) > 1e-3


@pytest.mark.slow
def test_a_ball_that_never_went_into_the_head_is_left_out_and_counted(
    double_experiment: DoubleExperiment,
) -> None:
    """An operator whose copied posture never turns the pocket up (a slow reach forward: the
    pocket faces down all along, as a pitcher's turned-in forearm keeps it sideways) never gets
    the ball into the head: nothing is thrown in either mode, the trial says so (how far up the
    pocket came) and is left out of the figures, counted."""
    from throwopt.experiment.evaluate import run_trial
    from throwopt.experiment.summary import summarize
    from throwopt.experiment.trials import Trial
    from throwopt.operator.handpeak import hand_motion
    from throwopt.operator.synthetic import random_operator, synthesize_non_throw
    from throwopt.planner.envelope import reachable_speed

    model = load_model()
    envelope = reachable_speed(model.urdf_path)
    rng = np.random.default_rng(5)
    reach = synthesize_non_throw("slow_reach", random_operator(rng), rng).recording
    trial = Trial("reach", "synthetic", reach, hand_motion(reach))
    empty = run_trial(
        trial,
        model=model,
        solve=lambda request, deadline_s: make_double_plan(model, request),
        envelope=envelope,
        planner_latency_s=0.002,
    )
    thrown = double_experiment.experiment.results[0]
    results = [empty, thrown]
    for outcome in (empty.manual, empty.assist):
        assert outcome is not None and not outcome.is_ball_loaded and not outcome.is_thrown
        assert outcome.pocket_up_max < LOAD_POCKET_UP
    assert empty.ball_never_loaded and not empty.ball_lost_before_assist
    assert thrown.manual is not None and thrown.manual.is_ball_loaded and thrown.manual.is_thrown
    assert thrown.manual.pocket_up_max >= LOAD_POCKET_UP
    assert not thrown.ball_never_loaded
    summary = summarize(results)
    assert summary["ball_never_loaded"] == ["reach"]
    assert summary["counts"]["ball_never_loaded"] == 1
    assert summary["manual_vs_hand"]["direction_deg"]["count"] == 1
    row = payload_row(empty)
    assert row["ball_never_loaded"] is True and row["manual"]["ball_loaded_t_s"] is None


@pytest.mark.slow
def test_the_manual_filter_smooths_the_copied_arm_and_the_plan_throws_at_its_speed() -> None:
    """Seed 23's fifth operator: unfiltered, the mocap noise on its retargeted angles reaches
    the manual command tick by tick. Through the 1 Euro filter (``ClientConfig.manual_filter``,
    the default) the command's tick-to-tick acceleration while the arm hangs still is a small
    part of the raw one, and the throw leaves at the plan's speed. (With the motors' rotor
    inertia in the simulated arm the raw command no longer shakes the ball off the net: the
    filter's effect is on the command.) The real planner, on its work clock: the same plan on
    every machine."""
    from throwopt.planner.envelope import reachable_speed
    from throwopt.teleop.config import ClientConfig

    model = load_model()
    envelope = reachable_speed(model.urdf_path)
    recording = synthetic_trials(8, 23)[4].recording
    ratio = {}
    shake = {}
    # without re-plans (ClientConfig.replan): this is the filter's effect on the plan it throws
    for name, config in (
        ("raw", ClientConfig(manual_filter=None, replan=False)),
        ("filtered", ClientConfig(replan=False)),
    ):
        payload = simulate(
            recording,
            mode="assist",
            model=model,
            envelope=envelope,
            config=config,
            planner_latency_s=0.01,
        )
        assert payload["plan"]["outcome"] == "accepted", payload["plan"]
        launched = payload["measured"]["launch_speed_mps"]
        ratio[name] = launched / payload["plan"]["ball_speed_mps"]
        commands = payload["commands"]
        t_s = np.asarray(commands["t_s"])
        # the hanging arm the recording starts with: what moves the command there is noise
        still = (np.asarray(commands["alpha"]) == 0.0) & (t_s < t_s[0] + 0.8)
        q = np.asarray(commands["q_cmd_rad"])[still]
        assert q.shape[0] > 50, "the still stretch before the throw"
        shake[name] = float(np.sqrt(np.mean(np.diff(q, n=2, axis=0) ** 2)))
    assert abs(ratio["filtered"] - 1.0) < 0.05, ratio
    assert shake["filtered"] < 0.5 * shake["raw"], shake


def test_the_rank_by_launch_speed_is_reported_beside_the_studys() -> None:
    """Three operators in speed order whose balls leave in that order, but the fastest is
    thrown up and arrives slower on average than the others (the study's mean speed from
    release to landing): the rank the checks use sees the flight, ``hand_to_launch`` not."""
    from throwopt.experiment.result import TrialResult
    from throwopt.experiment.summary import summarize
    from throwopt.experiment.throw import ThrowOutcome
    from throwopt.operator.handpeak import HandMotion

    trial = synthetic_trials(1, 5)[0]
    empty = np.zeros(0)

    def outcome(mean: float, launch: float) -> ThrowOutcome:
        return ThrowOutcome(
            mode="assist",
            is_thrown=True,
            azimuth_deg=0.0,
            speed_mps=mean,
            launch_speed_mps=launch,
            launch_elevation_deg=-20.0,
            landing_position_m=np.zeros(3),
            release_t_s=2.2,
            samples_xy_m=np.zeros((0, 2)),
            t_s=empty,
            alpha=empty,
            pitch_cmd_rad=empty,
            pitch_manual_rad=empty,
            pitch_measured_rad=empty,
            plan_outcome="accepted",
            run_time_s=0.0,
            ball_loaded_t_s=0.5,
            pocket_up_max=1.0,
        )

    results = []
    for hand_mps, mean, launch in ((12.0, 5.0, 4.5), (15.0, 5.6, 5.0), (18.0, 5.2, 5.5)):
        results.append(
            TrialResult(
                trial=dataclasses.replace(trial, hand=HandMotion(hand_mps, 2.0, 0.0, -20.0)),
                intended_speed_mps=0.35 * hand_mps,
                detected_t_s=1.9,
                forecast_azimuth_deg=0.0,
                forecast_elevation_deg=-20.0,
                forecast_hand_speed_mps=hand_mps,
                forecast_robot_speed_mps=0.35 * hand_mps,
                plan_azimuth_deg=0.0,
                plan_speed_mps=mean,
                plan_launch_speed_mps=launch,
                plan_landing_m=np.zeros(3),
                target_m=np.zeros(3),
                manual=outcome(mean, launch),
                assist=outcome(mean, launch),
            )
        )
    summary = summarize(results)
    assert summary["speed_rank_correlation"] == pytest.approx(0.5)
    assert summary["speed_rank_correlation_stages"]["hand_to_launch"] == pytest.approx(1.0)
    # against the intent (a release speed) the throw is judged by its launch speed; the mean
    # speed's error is the flight's as much as the throw's
    launch_errors = [
        abs(launch / (0.35 * hand) - 1.0) * 100.0
        for hand, launch in ((12.0, 4.5), (15.0, 5.0), (18.0, 5.5))
    ]
    for mode in ("assist_vs_hand", "manual_vs_hand"):
        stats = summary[mode]["launch_speed_pct"]
        assert stats["median"] == pytest.approx(float(np.median(launch_errors)))
        assert stats["worst"] == pytest.approx(max(launch_errors))
        assert stats["count"] == 3


def test_an_unreadable_recording_is_left_out_and_named_not_fatal(tmp_path) -> None:
    """One corrupt CSV among the real recordings does not stop the experiment: it is left out
    with its error, and the others are used."""
    from throwopt.operator.recording import write_recording

    folder = tmp_path / "csv_throwaligned"
    folder.mkdir()
    good = synthetic_trials(1, 7)[0].recording
    write_recording(folder / "a_good.csv", good)
    (folder / "b_bad.csv").write_text("t,x\n0,1\n")
    trials, message = recorded_trials(tmp_path)
    assert [t.name for t in trials] == ["a_good"]
    assert message is not None and "left out 1 unreadable" in message
    assert "b_bad.csv:1" in message and "wrong header" in message
    only_bad = tmp_path / "bad_only"
    (only_bad / "csv_throwaligned").mkdir(parents=True)
    (only_bad / "csv_throwaligned" / "x.csv").write_text("")
    trials, message = recorded_trials(only_bad)
    assert trials == [] and "holds no readable CSV" in message
