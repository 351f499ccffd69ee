"""The client's plan check: a genuine plan passes, each kind of defect is rejected with its reason,
and what the check recomputes (the release, the frames' torque) is checked independently."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pinocchio as pin
import pytest
from plan_double import NOT_AIMED_CHECK, make_double_plan

from throwopt.errors import ConfigError
from throwopt.net.wire import decode_plan, encode_plan
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Frames, Plan, PlanStatus
from throwopt.robot.model import load_model
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.plancheck import REJECTION_KINDS, PlanCheckConfig, PlanChecker

REQUEST = PlanRequest(
    azimuth_deg=0.0,
    elevation_deg=10.0,
    speed_mps=5.0,
    start_q_rad=(1.5, 0.3, 1.0, 1.2),
    start_dq_rad_s=(0.4, 0.0, -0.2, 0.0),
)


@pytest.fixture(scope="module")
def checker(model):
    return PlanChecker(model)


@pytest.fixture(scope="module")
def plan(planner):
    """A genuine plan, as the client receives it (through the wire codec)."""
    solved = planner.solve(REQUEST)
    assert solved.status.is_usable, solved.message
    return decode_plan(encode_plan(solved))


@pytest.fixture(scope="module")
def double(model):
    """The test double's plan: its samples are its frames executed by forward dynamics."""
    return make_double_plan(model, REQUEST)


def with_frames(plan: Plan, **changes) -> Plan:
    assert plan.frames is not None
    return dataclasses.replace(plan, frames=dataclasses.replace(plan.frames, **changes))


def edited(array: np.ndarray, index, value: float) -> np.ndarray:
    out = np.array(array)
    out[index] = value
    return out


def test_valid_plan_passes(checker, plan) -> None:
    result = checker.check(plan)
    assert result.is_ok, result.reason
    assert result.reason == ""
    assert result.max_torque_ratio <= 1.0 + 1e-9
    assert 0.0 < result.max_step_ratio <= 1.0


def test_torque_is_recomputed_with_the_ball_until_the_release(model, checker, double) -> None:
    plan = double
    assert PlanChecker(model, NOT_AIMED_CHECK).check(plan).is_ok
    tau = checker.recompute_torque(plan)
    # the double's samples are forward dynamics of the applied torque: rnea gives it back
    np.testing.assert_allclose(tau, plan.tau_nm, atol=1e-9, err_msg="rnea must invert aba")
    # without the ball before the release the torque differs measurably
    data = model.pin_model.createData()
    k = 10
    assert plan.release is not None and plan.t_s[k] < plan.release.t_s
    unloaded = pin.rnea(model.pin_model, data, plan.q_rad[k], plan.dq_rad_s[k], plan.ddq_rad_s2[k])
    assert np.max(np.abs(unloaded - plan.tau_nm[k])) > 1e-3


@pytest.mark.parametrize(
    ("name", "corrupt", "words"),
    [
        ("status", lambda p: dataclasses.replace(p, status=PlanStatus.INFEASIBLE), "infeasible"),
        ("no frames", lambda p: dataclasses.replace(p, frames=None), "no frames"),
        ("nan", lambda p: dataclasses.replace(p, q_rad=edited(p.q_rad, (5, 1), np.nan)), "finite"),
        ("shape", lambda p: dataclasses.replace(p, dq_rad_s=p.dq_rad_s[:-1]), "shape"),
        (
            "joint limit",
            lambda p: dataclasses.replace(p, q_rad=edited(p.q_rad, (40, 3), 2.7)),
            "outside",
        ),
        (
            "velocity",
            lambda p: with_frames(p, dq_rad_s=edited(p.frames.dq_rad_s, (3, 0), 30.0)),
            "exceeds the limit",
        ),
        (
            "torque",
            lambda p: dataclasses.replace(p, ddq_rad_s2=p.ddq_rad_s2 * 20.0),
            "recomputed torque",
        ),
        (
            "codec kd",
            lambda p: with_frames(p, kd_nm_s_rad=edited(p.frames.kd_nm_s_rad, 2, 6.0)),
            "codec range",
        ),
        (
            "codec torque",
            lambda p: with_frames(p, tau_ff_nm=edited(p.frames.tau_ff_nm, (4, 3), 13.0)),
            "codec range",
        ),
        (
            "start",
            lambda p: dataclasses.replace(
                p, request=dataclasses.replace(p.request, start_q_rad=(1.5, 0.3, 1.0, 1.25))
            ),
            "start q_rad[3]",
        ),
        (
            "start velocity",
            lambda p: dataclasses.replace(
                p, request=dataclasses.replace(p.request, start_dq_rad_s=(0.4, 0.0, -0.2, 0.5))
            ),
            "start dq_rad_s[3] (elbow)",
        ),
        (
            "start length",
            lambda p: dataclasses.replace(
                p, request=dataclasses.replace(p.request, start_dq_rad_s=(0.4, 0.0, -0.2))
            ),
            "request.start_dq_rad_s has 3 entries, expected 4",
        ),
        (
            "step",
            lambda p: with_frames(
                p, q_rad=edited(p.frames.q_rad, (12, 2), p.frames.q_rad[11, 2] - 0.3)
            ),
            "step 11->12",
        ),
        ("period", lambda p: with_frames(p, period_s=0.02, t_s=p.frames.t_s * 2), "period"),
    ],
)
def test_defects_are_rejected_with_the_reason(checker, plan, name, corrupt, words) -> None:
    result = checker.check(corrupt(plan))
    assert not result.is_ok, f"{name}: a defective plan passed"
    assert words in result.reason, f"{name}: reason {result.reason!r} does not say {words!r}"


def test_a_plan_for_another_request_is_rejected(checker, plan) -> None:
    sent = plan.request
    # the deadline may differ (a service fills in the budget it gave the solver)
    assert checker.check(plan, dataclasses.replace(sent, timeout_ms=3.0)).is_ok
    for name, value in (
        ("azimuth_deg", sent.azimuth_deg + 1e-6),
        ("speed_mps", sent.speed_mps * 1.01),
        ("start_dq_rad_s", None),
        ("start_q_rad", (1.5, 0.3, 1.0, 1.2 + 1e-4)),  # within the start tolerance, still another
    ):
        result = checker.check(plan, dataclasses.replace(sent, **{name: value}))
        assert not result.is_ok and "answers another request" in result.reason, name
        assert name in result.reason
    result = checker.check(dataclasses.replace(plan, request=None), sent)
    assert not result.is_ok and "which request" in result.reason
    # a re-plan's release frame: the echo must say it, and the frames must release there
    result = checker.check(plan, dataclasses.replace(sent, release_frames=7))
    assert not result.is_ok and "release_frames" in result.reason
    assert plan.frames is not None
    frames = plan.frames.release_index
    for asked, ok in ((frames, True), (frames + 1, False)):
        request = dataclasses.replace(sent, release_frames=asked)
        echoed = dataclasses.replace(plan, request=request)
        result = checker.check(echoed, request)
        assert result.is_ok is ok, result.reason
        if not ok:
            assert f"releases at frame {frames}" in result.reason
    # the warm start is a hint: it may differ
    hinted = dataclasses.replace(sent, warm_start_ddq_rad_s2=((0.0,) * 4,))
    assert checker.check(plan, hinted).is_ok


def test_frames_that_begin_away_from_the_start_are_rejected(model, checker, plan) -> None:
    # every frame moved 0.4 rad on the roll (which the swing leaves alone): each step between
    # frames is unchanged and within the limits, the samples still start at the start, but the
    # hand-over would jump to the first setpoint
    assert plan.frames is not None
    moved = with_frames(plan, q_rad=plan.frames.q_rad + np.array([0.0, 0.4, 0.0, 0.0]))
    assert 0.4 > model.max_dq_rad_s[1] * 0.01
    result = checker.check(moved)
    assert not result.is_ok
    assert "from the requested start to frame 0 of" in result.reason, result.reason
    # from a start that says nothing about where the arm is, the frames still do not reproduce
    # the samples: their setpoints are 0.4 rad from them
    result = checker.check(dataclasses.replace(moved, request=None))
    assert not result.is_ok and result.kind == "frames", result.reason
    assert "p* is +0.4000 rad from the sample" in result.reason, result.reason


def test_tolerances_are_configurable(model, plan) -> None:
    moved = dataclasses.replace(
        plan, request=dataclasses.replace(plan.request, start_q_rad=(1.5, 0.3, 1.0, 1.2005))
    )
    assert PlanChecker(model).check(moved).is_ok
    strict = PlanChecker(model, PlanCheckConfig(start_position_tolerance_rad=1e-4))
    assert not strict.check(moved).is_ok
    assert isinstance(plan.frames, Frames)


def test_a_real_plan_sent_as_float32_passes_the_check() -> None:
    """The wire sends the 1 ms samples as float32: the sample at the release instant must still
    count as after the release (the arm no longer carries the ball), or its braking torque is
    recomputed on the loaded arm and the plan is wrongly rejected."""
    from throwopt.net.wire import decode_plan, encode_plan
    from throwopt.planner import PlanRequest
    from throwopt.planner.factory import default_planner

    model = load_model()
    plan = default_planner(model).solve(PlanRequest(0.0, 15.0, 6.0))
    assert plan.status.is_usable, plan.message
    received = decode_plan(encode_plan(plan, samples_dtype="<f4"))
    assert received.t_s.dtype == np.float64 and not np.array_equal(received.t_s, plan.t_s)
    assert np.array_equal(received.ball_carried(), plan.ball_carried())
    assert plan.ball_carried().sum() == round(plan.release.t_s / 1e-3)
    check = PlanChecker(model).check(received)
    assert check.is_ok, check.reason


# ---------------------------------------------------------------- what the check recomputes
def _ball_velocity_by_differences(model, plan: Plan, i: int) -> np.ndarray:
    """The ball frame's velocity at sample ``i`` from its positions 1 ms either side [m/s]."""
    after = model.frame_position(plan.q_rad[i] + 1e-4 * plan.dq_rad_s[i])
    before = model.frame_position(plan.q_rad[i] - 1e-4 * plan.dq_rad_s[i])
    return (after - before) / 2e-4


def test_the_release_is_recomputed_from_the_samples(model, checker, plan) -> None:
    """The speed and angle the check reports are those of the ball frame at the first sample
    without the ball, recomputed here by finite differences of its position."""
    result = checker.check(plan, REQUEST)
    assert result.is_ok, result.reason
    i = int(np.count_nonzero(plan.ball_carried()))
    assert abs(plan.t_s[i] - plan.release.t_s) < 1e-6
    velocity = _ball_velocity_by_differences(model, plan, i)
    target = REQUEST.target_velocity_mps()
    speed_error = abs(np.linalg.norm(velocity) - REQUEST.speed_mps) / REQUEST.speed_mps
    angle = math.degrees(
        math.acos(velocity @ target / (np.linalg.norm(velocity) * np.linalg.norm(target)))
    )
    assert abs(result.details["release_speed_error"] - speed_error) < 1e-4
    assert abs(result.details["release_direction_error_deg"] - angle) < 1e-2
    assert speed_error < 1e-3 and angle < 0.1, "the planner meets its target"


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"azimuth_deg": 40.0}, "deg away from the request's direction"),
        ({"elevation_deg": 13.0}, "deg away from the request's direction"),
        ({"speed_mps": 4.5}, "the request's target is 5.000 m/s"),
    ],
)
def test_a_plan_for_another_target_with_a_forged_echo_is_rejected(
    planner, checker, change, words
) -> None:
    """A genuine plan solved for another target, from the same start, its echo forged to the
    request sent: every limit holds and it answers the request by what it says."""
    other = planner.solve(dataclasses.replace(REQUEST, **change))
    assert other.status.is_usable, other.message
    forged = decode_plan(encode_plan(dataclasses.replace(other, request=REQUEST)))
    counters = ClientCounters()
    result = PlanChecker(checker.model, counters=counters).check(forged, REQUEST)
    assert not result.is_ok and result.kind == "target", result.reason
    assert words in result.reason, result.reason
    assert counters.rejected_target == 1
    assert sum(getattr(counters, f"rejected_{k}") for k in REJECTION_KINDS) == 1
    # the same plan with its own echo, against its own request, passes
    assert checker.check(decode_plan(encode_plan(other)), other.request).is_ok


def test_gains_beyond_the_clients_band_are_rejected(model, checker, plan) -> None:
    """kp 500 and kd 5 are within the codec's range and leave the samples as they are."""
    stiff = with_frames(plan, kp_nm_rad=np.full(4, 500.0), kd_nm_s_rad=np.full(4, 5.0))
    result = checker.check(stiff, REQUEST)
    assert not result.is_ok and result.kind == "gains", result.reason
    assert "frames.kp of shoulder_pitch = 500 N m/rad exceeds the client's 60" in result.reason
    only_kd = with_frames(plan, kd_nm_s_rad=edited(plan.frames.kd_nm_s_rad, 3, 2.5))
    result = checker.check(only_kd, REQUEST)
    assert not result.is_ok and "frames.kd of elbow = 2.5" in result.reason, result.reason
    # a band of the user's: per joint
    wide = PlanChecker(model, PlanCheckConfig(max_kd_nm_s_rad=(2.0, 2.0, 2.0, 3.0)))
    assert wide.check(only_kd, REQUEST).is_ok


def test_feedforward_that_does_not_reproduce_the_samples_is_rejected(model, checker, plan) -> None:
    """The genuine samples and setpoints, the feed-forward saturated at 99 % of the codec's
    range with the sign of the genuine one: within every range, far from what the samples
    need."""
    assert plan.frames is not None
    codec_t_nm = np.array([table.max_t_nm for table in checker.tables])
    sign = np.where(plan.frames.tau_ff_nm < 0.0, -1.0, 1.0)
    saturated = with_frames(plan, tau_ff_nm=0.99 * codec_t_nm * sign)
    result = checker.check(saturated, REQUEST)
    assert not result.is_ok and result.kind == "frames", result.reason
    assert "the firmware law kp (p* - q) + kd (v* - dq) + tau_ff applies" in result.reason
    # one frame's feed-forward off by 1 N m: the frame's mean torque no longer matches
    nudged = with_frames(
        plan, tau_ff_nm=edited(plan.frames.tau_ff_nm, (7, 1), plan.frames.tau_ff_nm[7, 1] + 1.0)
    )
    result = checker.check(nudged, REQUEST)
    assert not result.is_ok and result.reason.startswith("frame 7 does not reproduce"), (
        result.reason
    )
    applied = re.search(r"\(shoulder_roll\) .* applies ([+-][0-9.]+) N m more", result.reason)
    assert applied is not None, result.reason
    assert abs(float(applied.group(1)) - 1.0) < 0.03 * model.max_tau_nm[1], "the genuine error"
    # the frames' torque is checked independently of the check's own code: the firmware law
    # at each frame's midpoint sample against rnea there, within the feed-forward's curvature
    frames = plan.frames
    data_loaded, data_free = model.loaded_model().createData(), model.create_data()
    carried = plan.ball_carried()
    for k in range(frames.count - 1):
        i = 10 * k + 5
        assert abs(plan.t_s[i] - (frames.t_s[k] + 0.005)) < 1e-6
        pm, data = (
            (model.loaded_model(), data_loaded) if carried[i] else (model.pin_model, data_free)
        )
        need = pin.rnea(pm, data, plan.q_rad[i], plan.dq_rad_s[i], plan.ddq_rad_s2[i])
        np.testing.assert_allclose(frames.q_rad[k], plan.q_rad[i], atol=1e-5)
        np.testing.assert_allclose(frames.tau_ff_nm[k], need, atol=0.15 * model.max_tau_nm.max())


def test_setpoints_away_from_the_samples_are_rejected(checker, plan) -> None:
    """One frame's setpoint moved within the per-tick step bound (0.1 rad), its velocity
    setpoint off by 5 rad/s: the firmware would pull the arm off the checked samples."""
    assert plan.frames is not None
    k = 30
    moved = with_frames(
        plan, q_rad=edited(plan.frames.q_rad, (k, 0), plan.frames.q_rad[k, 0] + 0.13)
    )
    result = checker.check(moved, REQUEST)
    assert not result.is_ok and result.kind in ("frames", "limits"), result.reason
    fast = with_frames(
        plan, dq_rad_s=edited(plan.frames.dq_rad_s, (k, 2), plan.frames.dq_rad_s[k, 2] + 5.0)
    )
    result = checker.check(fast, REQUEST)
    assert not result.is_ok and result.kind == "frames", result.reason
    assert "v* is +5.0000 rad/s from the sample" in result.reason


def test_each_rejection_is_counted_by_its_kind(model, plan) -> None:
    counters = ClientCounters()
    checker = PlanChecker(model, counters=counters)
    cases = {
        "malformed": dataclasses.replace(plan, frames=None),
        "limits": dataclasses.replace(plan, q_rad=edited(plan.q_rad, (40, 3), 2.7)),
        "gains": with_frames(plan, kp_nm_rad=np.full(4, 100.0)),
        "request": dataclasses.replace(plan, request=None),
    }
    for kind, corrupt in cases.items():
        result = checker.check(corrupt, REQUEST)
        assert not result.is_ok and result.kind == kind, (kind, result.reason)
    assert checker.check(plan, REQUEST).is_ok and checker.check(plan, REQUEST).kind == ""
    assert [getattr(counters, f"rejected_{k}") for k in REJECTION_KINDS] == [
        1,
        1,
        0,
        1,
        1,
        0,
        0,
        0,
        0,
    ]


def test_bad_tolerances_are_refused() -> None:
    for bad in (
        {"max_kp_nm_rad": -1.0},
        {"max_kd_nm_s_rad": (1.0, math.nan)},
        {"release_speed_tolerance": -0.1},
        {"feedforward_tolerance": math.inf},
        {"setpoint_tolerance_rad": (0.1, -0.1)},
    ):
        with pytest.raises(ConfigError):
            PlanCheckConfig(**bad)


def test_a_release_claimed_at_another_instant_is_rejected(checker, plan) -> None:
    """The instant the check recomputes the ball's velocity at is the release frame's start:
    a plan cannot point the check at a sample of its choosing."""
    assert plan.release is not None
    moved = dataclasses.replace(
        plan, release=dataclasses.replace(plan.release, t_s=plan.release.t_s - 0.05)
    )
    result = checker.check(moved, REQUEST)
    assert not result.is_ok and result.kind == "target", result.reason
    assert "is not the release frame's" in result.reason, result.reason


def test_accelerations_that_are_not_the_samples_motion_are_rejected(model, checker, plan) -> None:
    """A forged plan: the genuine positions and velocities, every acceleration set to 0 and
    the torques (samples and frames' feed-forward) recomputed for it, so that the torque the
    check recomputes agrees and stays small. The velocities still change at up to hundreds of
    rad/s^2: the samples do not integrate their own accelerations."""
    import pinocchio as pin

    data = model.pin_model.createData()
    still = np.zeros_like(plan.ddq_rad_s2)
    tau = np.array(
        [
            pin.rnea(model.pin_model, data, q, v, a)
            for q, v, a in zip(plan.q_rad, plan.dq_rad_s, still, strict=True)
        ]
    )
    forged = dataclasses.replace(plan, ddq_rad_s2=still, tau_nm=tau)
    result = checker.check(forged, REQUEST)
    assert not result.is_ok and result.kind == "samples", result.reason
    assert "does not follow from their acceleration" in result.reason
    # positions that do not follow from the velocities: a 5 mm/s-scale drift on one joint
    drift = dataclasses.replace(plan, q_rad=plan.q_rad + np.outer(plan.t_s, [0, 0, 0.05, 0]))
    result = checker.check(drift, REQUEST)
    assert not result.is_ok and result.kind == "samples", result.reason
    assert "position" in result.reason
    assert checker.check(plan, REQUEST).is_ok  # the genuine one


def test_a_pocket_that_catches_the_ball_again_is_rejected(model, checker, plan) -> None:
    """After the release the genuine plan brakes the head away from the ball, which clears the
    rim within tens of milliseconds. The same plan with its head carried on at the release's
    velocity (the samples after the release replaced, consistently) keeps the ball in the
    pocket: a ball that would leave late, anywhere."""
    from throwopt.teleop.recompute import _Reject, _release_sample, check_ball_leaves

    details: dict[str, float] = {}
    check_ball_leaves(model, plan, 0.030, details)
    assert 5.0 < details["ball_clear_ms"] < 80.0, details
    i = _release_sample(plan)
    tau = (plan.t_s[i:] - plan.t_s[i])[:, None]
    carried = dataclasses.replace(
        plan,
        q_rad=np.vstack([plan.q_rad[:i], plan.q_rad[i] + tau * plan.dq_rad_s[i]]),
        dq_rad_s=np.vstack([plan.dq_rad_s[:i], np.repeat(plan.dq_rad_s[i : i + 1], tau.size, 0)]),
    )
    with pytest.raises(_Reject) as rejected:
        check_ball_leaves(model, carried, 0.030, {})
    assert rejected.value.kind == "release"
    assert "rim" in rejected.value.reason


def test_a_replan_that_would_hold_the_ball_is_refused_and_the_throw_flies_true(model) -> None:
    """The demo's first synthetic operator: its re-plan's head pulls away too briefly and the
    net would hold the ball 130 ms past the release, flinging it backwards. The client's check
    refuses that re-plan; the running plan throws where the operator meant."""
    from throwopt.experiment.trials import synthetic_trials
    from throwopt.planner.envelope import reachable_speed
    from throwopt.sim.lockstep import simulate

    trial = synthetic_trials(8, 20240608)[0]
    payload = simulate(
        trial.recording,
        mode="assist",
        model=model,
        envelope=reachable_speed(model.urdf_path),
        planner_latency_s=0.01,
    )
    measured, intent = payload["measured"], payload["intent"]
    assert measured is not None and intent is not None
    assert abs(measured["azimuth_deg"] - intent["azimuth_deg"]) < 10.0, (measured, intent)
    assert payload["ball"]["release_t_s"] - payload["plan"]["release_t_s"] < 0.08
