"""throwopt.experiment.planview and .assignment on their own: the arm's points by Pinocchio's
kinematics, the ball's flight as a parabola cut at the floor, bad input as errors."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from throwopt.errors import ConfigError, StateError
from throwopt.experiment.assignment import rank_assignments
from throwopt.experiment.planview import arm_points, ball_flight, usable_plan
from throwopt.planner.config import READY_POSE_RAD
from throwopt.planner.result import Plan, PlanStatus, Release
from throwopt.robot.config import GRAVITY_MPS2
from throwopt.robot.model import load_model


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_arm_points_are_the_joint_origins_then_the_ball(model) -> None:
    rng = np.random.default_rng(7)
    q = rng.uniform(model.min_q_rad, model.max_q_rad, size=(5, model.nq))
    points = arm_points(model, q)
    assert points.shape == (5, model.pin_model.njoints, 3)
    data = model.create_data()
    for k in range(5):
        pin.framesForwardKinematics(model.pin_model, data, q[k])
        np.testing.assert_allclose(points[k, -1], model.frame_position(q[k], model.ball_frame_id))
        for j in range(1, model.pin_model.njoints):
            np.testing.assert_allclose(points[k, j - 1], data.oMi[j].translation, atol=1e-12)
    with pytest.raises(StateError, match="columns"):
        arm_points(model, np.zeros((2, model.nq + 1)))


def test_the_flight_is_a_parabola_cut_at_the_floor(model) -> None:
    position, velocity = np.array([0.2, 0.1, 0.5]), np.array([5.0, 1.0, 3.0])
    release = Release(0.3, np.array(READY_POSE_RAD), np.zeros(4), position, velocity)
    path = ball_flight(release, floor_z_m=-1.2, step_s=0.01)
    t = np.arange(len(path)) * 0.01
    expected = position + t[:, None] * velocity + 0.5 * t[:, None] ** 2 * [0, 0, -GRAVITY_MPS2]
    np.testing.assert_allclose(path, expected, atol=1e-12)
    assert path[-1, 2] < -1.2 <= path[-2, 2]
    with pytest.raises(StateError):
        ball_flight(release, floor_z_m=-1.2, step_s=0.0)


def test_a_plan_without_a_trajectory_is_refused_with_its_reason() -> None:
    plan = Plan(
        status=PlanStatus.INFEASIBLE,
        message="speed_mps=20.00 exceeds the reachable 8.50 m/s",
        solve_time_ms=0.1,
        request=None,
        joint_names=("a",),
        urdf="",
        ball_frame="ball",
    )
    with pytest.raises(StateError, match=r"infeasible: speed_mps=20\.00"):
        usable_plan(plan)


def test_ranking_needs_choices_and_directions(model) -> None:
    with pytest.raises(ConfigError):
        rank_assignments(model, [], [(0.0, 20.0)])
    with pytest.raises(ConfigError):
        rank_assignments(model, [("AK80-9",) * 4], [])
