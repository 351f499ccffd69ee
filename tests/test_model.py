"""The agile arm's URDF, read with Pinocchio, has the figures of robot/urdf/README.md."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from throwopt.errors import ModelError, StateError
from throwopt.robot.config import DEFAULT_URDF
from throwopt.robot.model import example_robot_urdf, load_model


def test_urdf_figures_read_with_pinocchio() -> None:
    pm = pin.buildModelFromUrdf(str(DEFAULT_URDF))
    data = pm.createData()
    assert pm.nq == 4 and pm.nv == 4
    assert all(
        "Revolute" in j.shortname() or j.shortname().startswith("JointModelR")
        for j in pm.joints[1:]
    )
    assert list(pm.names[1:]) == ["shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow"]
    total = sum(inertia.mass for inertia in pm.inertias)
    assert total == pytest.approx(4.1, abs=0.05)
    np.testing.assert_allclose(pm.effortLimit, [18.0, 18.0, 18.0, 12.0])
    assert pm.existFrame("fingertip") and pm.existFrame("ball")
    pin.framesForwardKinematics(pm, data, np.zeros(4))
    shoulder = data.oMi[1].translation
    elbow = data.oMi[4].translation
    tip = data.oMf[pm.getFrameId("fingertip")].translation
    assert np.linalg.norm(elbow - shoulder) == pytest.approx(0.3375, abs=1e-9)
    assert np.linalg.norm(tip - elbow) == pytest.approx(0.284, abs=1e-9)
    # zero pose hangs down: the fingertip is straight below the shoulder
    np.testing.assert_allclose(tip, [0.0, 0.0, -0.6215], atol=1e-12)
    # the ball is held in the head, near the fingertip, one radius in front of it
    ball = data.oMf[pm.getFrameId("ball")].translation
    assert 0.02 < np.linalg.norm(ball - tip) < 0.06


def test_limits_are_physical(model) -> None:
    # velocity limits are the motors' physical speed, below the MIT field ranges (±50, ±76)
    np.testing.assert_allclose(model.max_dq_rad_s, [25.64, 25.64, 25.64, 38.2])
    assert model.actuators == ("AK80-9", "AK80-9", "AK80-9", "AK80-6")
    # a human arm: elbow flexes 0..150 deg, shoulder flexion reaches overhead
    assert model.min_q_rad[3] == 0.0 and np.rad2deg(model.max_q_rad[3]) == pytest.approx(149, abs=2)
    assert model.max_q_rad[0] > np.pi * 0.95


def test_joint_axes_move_the_arm_as_documented(model) -> None:
    tip0 = model.frame_position(np.zeros(4), model.fingertip_frame_id)
    forward = model.frame_position(np.array([0.3, 0, 0, 0]), model.fingertip_frame_id)
    assert forward[0] > tip0[0] + 0.1  # pitch + raises the arm forward
    side = model.frame_position(np.array([0, 0.3, 0, 0]), model.fingertip_frame_id)
    assert side[1] < -0.1  # roll + abducts a right arm to its right (-y)
    bent = model.frame_position(np.array([0, 0, 0, 1.0]), model.fingertip_frame_id)
    assert bent[0] > 0.2  # elbow + flexes forward
    # yaw + (external rotation) turns the flexed forearm outwards, to the right
    turned = model.frame_position(np.array([0, 0, 0.5, np.pi / 2]), model.fingertip_frame_id)
    assert turned[1] < -0.1


def test_loaded_model_adds_the_ball(model) -> None:
    loaded = model.loaded_model()
    assert sum(i.mass for i in loaded.inertias) == pytest.approx(
        model.total_mass_kg + model.arm.ball_mass_kg
    )
    # the ball adds its own gravity torque at the ball frame: check against a Jacobian
    q = np.array([0.8, 0.3, 0.2, 1.2])
    extra = model.gravity_torque(q, loaded=True) - model.gravity_torque(q)
    data = model.create_data()
    pin.computeJointJacobians(model.pin_model, data, q)
    pin.updateFramePlacements(model.pin_model, data)
    J = pin.getFrameJacobian(
        model.pin_model, data, model.ball_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )
    expected = J[:3].T @ np.array([0.0, 0.0, model.arm.ball_mass_kg * 9.81])
    np.testing.assert_allclose(extra, expected, atol=1e-9)


def test_check_state_errors_name_the_problem(model) -> None:
    with pytest.raises(StateError, match="must have 4 entries, got 3"):
        model.check_state([0, 0, 0])
    with pytest.raises(StateError, match=r"q_rad\[2\] is nan"):
        model.check_state([0, 0, float("nan"), 0])
    with pytest.raises(StateError, match=r"q_rad\[3\] \(elbow\) = 3.0000 rad is outside"):
        model.check_state([0, 0, 0, 3.0])
    with pytest.raises(
        StateError, match=r"dq_rad_s\[0\] \(shoulder_pitch\) = 30.0000 rad/s exceeds"
    ):
        model.check_state([0, 0, 0, 1.0], [30.0, 0, 0, 0])
    q, dq = model.check_state([0, 0, 0, 1.0])
    assert q.tolist() == [0, 0, 0, 1.0] and dq.tolist() == [0, 0, 0, 0]


def test_bad_urdfs_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="URDF not found"):
        load_model(tmp_path / "missing.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ModelError, match="cannot parse URDF"):
        load_model(broken)
    no_ball = tmp_path / "no_ball.urdf"
    no_ball.write_text(DEFAULT_URDF.read_text().replace('"ball"', '"cup"'))
    with pytest.raises(ModelError, match="no frame 'ball'"):
        load_model(no_ball)


def test_other_robots_load_with_their_own_frames() -> None:
    ur5 = load_model(example_robot_urdf("ur5"), ball_frame="tool0", fingertip_frame="tool0")
    assert ur5.nq == 6 and ur5.actuators == (None,) * 6
    panda = load_model(
        example_robot_urdf("panda"),
        ball_frame="panda_hand_tcp",
        fingertip_frame="panda_hand_tcp",
        locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
    )
    assert panda.nq == 7


def test_copied_urdf_loads_from_anywhere(tmp_path: Path) -> None:
    copy = tmp_path / "arm.urdf"
    shutil.copy(DEFAULT_URDF, copy)
    assert load_model(copy).urdf_path == copy.resolve()


def test_the_ball_state_in_a_kept_workspace_is_the_fresh_ones(model) -> None:
    """A workspace reused for many states gives what a fresh one gives, and the results do
    not alias it (a later call leaves an earlier result as it was)."""
    rng = np.random.default_rng(5)
    data = model.create_data()
    kept = []
    for _ in range(5):
        q = rng.uniform(model.min_q_rad, model.max_q_rad)
        dq = rng.normal(size=model.nv)
        reused = model.ball_state(q, dq, data)
        fresh = model.ball_state(q, dq)
        for got, want in zip(reused, fresh, strict=True):
            np.testing.assert_array_equal(got, want)
        kept.append((reused, fresh))
    for reused, fresh in kept:
        for got, want in zip(reused, fresh, strict=True):
            np.testing.assert_array_equal(got, want)
