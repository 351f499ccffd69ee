"""The plan check in motor space: a joint's setpoints as its motor gets them, through its
direction and zero offset, must fit the codec's position range."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from plan_double import NOT_AIMED_CHECK, make_double_plan

from throwopt.motors.bringup import check_motor_ranges
from throwopt.motors.mounting import Mounting
from throwopt.planner.request import PlanRequest
from throwopt.robot.robotfile import RobotFileError, default_robot_file
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.plancheck import REJECTION_KINDS, PlanChecker

REQUEST = PlanRequest(
    azimuth_deg=0.0,
    elevation_deg=10.0,
    speed_mps=5.0,
    start_q_rad=(1.5, 0.3, 1.0, 1.2),
    start_dq_rad_s=(0.4, 0.0, -0.2, 0.0),
)
#: The AK80 codec's position range on the V1.0.8 table [rad].
MAX_P_RAD = 12.5
ELBOW = 3


@pytest.fixture(scope="module")
def double(model):
    """A plan whose samples are its frames run by forward dynamics (the check's own double)."""
    plan = make_double_plan(model, REQUEST)
    assert PlanChecker(model, NOT_AIMED_CHECK).check(plan).is_ok
    return plan


def _mounted(model, direction: int, offset_rad: float):
    arm = dataclasses.replace(
        model.arm,
        motor_directions=(1, 1, 1, direction),
        zero_offsets_rad=(0.0, 0.0, 0.0, offset_rad),
    )
    return dataclasses.replace(model, arm=arm)


@pytest.mark.parametrize(("direction", "offset_rad"), [(1, 11.5), (-1, -11.5), (1, 12.4)])
def test_a_setpoint_off_the_motors_range_is_refused(model, double, direction, offset_rad):
    q = double.frames.q_rad[:, ELBOW]
    assert np.all(np.abs(q) < MAX_P_RAD)  # every setpoint fits the codec as a joint angle
    mounting = Mounting(direction, offset_rad)
    p_motor = np.array([mounting.motor_position(float(v)) for v in q])
    first = int(np.flatnonzero(np.abs(p_motor) > MAX_P_RAD)[0])
    counters = ClientCounters()
    checker = PlanChecker(
        _mounted(model, direction, offset_rad), NOT_AIMED_CHECK, counters=counters
    )
    result = checker.check(double)
    assert not result.is_ok and result.kind == "motor_range", result.reason
    assert "\n" not in result.reason
    assert f"frame {first} p of elbow = {q[first]:.4f} rad" in result.reason
    assert f"{p_motor[first]:.4f} rad on its motor" in result.reason
    assert f"zero offset {offset_rad:g} rad" in result.reason
    assert counters.rejected_motor_range == 1
    assert sum(getattr(counters, f"rejected_{k}") for k in REJECTION_KINDS) == 1


def test_a_mounting_that_keeps_every_setpoint_in_range_passes(model, double) -> None:
    q = double.frames.q_rad[:, ELBOW]
    # the largest offset that keeps the highest setpoint inside, and just past it
    inside = MAX_P_RAD - float(q.max()) - 1e-9
    assert PlanChecker(_mounted(model, 1, inside), NOT_AIMED_CHECK).check(double).is_ok
    past = PlanChecker(_mounted(model, 1, inside + 1e-6), NOT_AIMED_CHECK).check(double)
    assert past.kind == "motor_range", past.reason
    # reversed: the lowest setpoint bounds the negative side
    low = -MAX_P_RAD + float(q.max()) + 1e-9
    assert PlanChecker(_mounted(model, -1, low), NOT_AIMED_CHECK).check(double).is_ok
    assert PlanChecker(_mounted(model, -1, 3.0), NOT_AIMED_CHECK).check(double).is_ok


def test_the_plan_check_backs_the_robot_files_rule(double) -> None:
    """The robot file refuses a mounting that puts part of a joint's range off its motor's
    codec range (``check_motor_ranges``), so a file's model never needs the plan check's
    ``motor_range`` kind for a plan inside its limits: the check stays as a second line. The
    largest offset a file accepts reaches the check and passes the plan; a hair more, the file
    refuses it; a mounting no file gives, built without one, is refused by the check."""
    default = default_robot_file()
    edge = MAX_P_RAD - float(default.model.max_q_rad[ELBOW])  # q = max lands on +12.5 rad
    offsets = [0.0, 0.0, 0.0, edge]
    accepted = check_motor_ranges(default.with_zero_offsets(offsets))
    assert accepted.model.arm.zero_offsets_rad == tuple(offsets)
    assert PlanChecker(accepted.model, NOT_AIMED_CHECK).check(double).is_ok
    with pytest.raises(RobotFileError, match=r"joints\[3\] \(elbow\): motor range"):
        check_motor_ranges(default.with_zero_offsets([0.0, 0.0, 0.0, edge + 1e-6]))
    # the plan check on its own, fed a model no file would give
    result = PlanChecker(_mounted(default.model, 1, 11.5), NOT_AIMED_CHECK).check(double)
    assert result.kind == "motor_range" and "elbow" in result.reason, result.reason
