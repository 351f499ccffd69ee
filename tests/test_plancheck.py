"""The client's plan check: a valid plan passes, each kind of defect is rejected with its reason."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from plan_double import make_double_plan

from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Frames, Plan, PlanStatus
from throwopt.robot.model import load_model
from throwopt.teleop.plancheck import PlanCheckConfig, PlanChecker


@pytest.fixture(scope="module")
def checker(model):
    return PlanChecker(model)


@pytest.fixture(scope="module")
def plan(model):
    request = PlanRequest(
        azimuth_deg=0.0,
        elevation_deg=10.0,
        speed_mps=5.0,
        start_q_rad=(1.5, 0.3, 1.0, 1.2),
        start_dq_rad_s=(0.4, 0.0, -0.2, 0.0),
    )
    return make_double_plan(model, request)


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


def test_torque_is_recomputed_with_the_ball_until_the_release(model, checker, plan) -> None:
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
            "step",
            lambda p: with_frames(
                p, q_rad=edited(p.frames.q_rad, (12, 2), p.frames.q_rad[11, 2] + 0.3)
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
    # from a start that says nothing about where the arm is, only the steps between frames
    assert checker.check(dataclasses.replace(moved, request=None)).is_ok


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
