"""Retargeting: a round trip through the URDF's kinematics, limits, continuity, occlusion."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from throwopt.errors import RecordingError
from throwopt.operator.recording import ArmFrame, Recording
from throwopt.operator.retarget import (
    SEGMENT_IN_LINK,
    Calibration,
    Retargeter,
    joint_angles_to_segments,
    learn_forward_azimuth_deg,
    quat_to_matrix,
)
from throwopt.robot.model import load_model

MODEL = load_model()


def _segments_from_urdf(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment rotations of the robot at q from Pinocchio (independent of retarget's maths)."""
    data = MODEL.create_data()
    pin.forwardKinematics(MODEL.pin_model, data, q)
    upper = data.oMi[3].rotation  # shoulder_yaw's frame = the upper arm
    fore = data.oMi[4].rotation  # elbow's frame = the forearm
    return upper @ SEGMENT_IN_LINK, fore @ SEGMENT_IN_LINK


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (scipy's, independent of
    retarget's maths)."""
    return Rotation.from_matrix(rotation).as_quat(canonical=True)[[3, 0, 1, 2]]


def _frame(q: np.ndarray, t: float = 0.0) -> ArmFrame:
    ua, fa = _segments_from_urdf(q)
    return ArmFrame(
        t, ua_quat_wxyz=tuple(matrix_to_quat(ua)), fa_quat_wxyz=tuple(matrix_to_quat(fa))
    )


def test_chain_matches_the_urdf() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(MODEL.min_q_rad, MODEL.max_q_rad)
        upper, fore = joint_angles_to_segments(q)
        ua, fa = _segments_from_urdf(q)
        np.testing.assert_allclose(upper @ SEGMENT_IN_LINK, ua, atol=1e-12)
        np.testing.assert_allclose(fore @ SEGMENT_IN_LINK, fa, atol=1e-12)


def test_round_trip_recovers_q_in_the_interior() -> None:
    rng = np.random.default_rng(4)
    margin = 0.05
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(MODEL.min_q_rad + margin, MODEL.max_q_rad - margin)
        if abs(math.cos(q[1])) < 0.05:
            continue  # near the Euler singularity q is not unique (tested below)
        # start near the answer: the branch choice follows the previous solution
        retargeter = Retargeter(MODEL, initial_q_rad=q + rng.normal(0, 0.2, 4))
        result = retargeter.solve(_frame(q))
        worst = max(worst, float(np.max(np.abs(result.q_rad - q))))
        assert not any(result.is_clamped)
    assert worst < 1e-9, f"round trip error {worst:.2e} rad"


def test_continuous_through_wrap_and_singularity_and_a_straight_arm() -> None:
    retargeter = Retargeter(MODEL)
    times = np.linspace(0.0, 1.0, 400)
    path = np.column_stack(
        [
            0.3 + 0.2 * np.sin(2 * np.pi * times),
            np.linspace(0.2, 2.5, times.size),  # through q2 = pi/2 (singular)
            np.linspace(-1.2, 1.8, times.size),
            np.maximum(0.0, 0.8 * np.sin(3 * np.pi * times)),  # straight arm at times
        ]
    )
    previous = None
    for q in path:
        got = retargeter.retarget(_frame(q))
        if previous is not None:
            step = float(np.max(np.abs(got - previous)))
            assert step < 0.05, f"jump of {step:.3f} rad at q={q}"
        previous = got
    assert previous is not None
    np.testing.assert_allclose(previous, path[-1], atol=1e-6)


def test_limits_are_clamped_and_reported() -> None:
    q = np.array([0.5, 0.2, 0.3, 0.0])
    ua, _ = _segments_from_urdf(q)
    _, fa_over = _segments_from_urdf(np.array([0.5, 0.2, 0.3, -0.4]))  # hyperextended elbow
    result = Retargeter(MODEL).solve_rotations(ua, fa_over)
    assert result.is_clamped == (False, False, False, True)
    assert result.q_rad[3] == 0.0 and result.unclamped_q_rad[3] == pytest.approx(-0.4, abs=1e-9)


def test_occluded_frame_holds_the_last_value() -> None:
    retargeter = Retargeter(MODEL)
    q = np.array([0.7, 0.3, -0.2, 1.1])
    first = retargeter.retarget(_frame(q))
    held = retargeter.solve(ArmFrame(0.01))
    assert held.is_held
    np.testing.assert_array_equal(held.q_rad, first)


def test_calibration_from_a_still_segment_cancels_marker_offsets() -> None:
    offset = quat_to_matrix([0.96, 0.1, -0.2, 0.15])  # markers rotated on the bone
    rng = np.random.default_rng(5)
    n = 120
    q_still = np.zeros(4)
    ua0, fa0 = _segments_from_urdf(q_still)
    quat_ua = np.array([matrix_to_quat(ua0 @ offset)] * n)
    quat_fa = np.array([matrix_to_quat(fa0 @ offset.T)] * n)
    t = np.arange(n) / 120.0
    hand = np.zeros((n, 3)) + rng.normal(0, 0.001, (n, 3))
    rec = Recording(t, np.zeros((n, 3)), np.zeros((n, 3)), hand, quat_ua, quat_fa)
    calibration = Calibration.from_still(rec)
    q = np.array([1.0, 0.4, 0.5, 0.9])
    ua, fa = _segments_from_urdf(q)
    got = Retargeter(MODEL, calibration).solve_rotations(ua @ offset, fa @ offset.T).q_rad
    np.testing.assert_allclose(got, q, atol=1e-9)
    moving = Recording(t, np.zeros((n, 3)), np.zeros((n, 3)), hand * 100, quat_ua, quat_fa)
    with pytest.raises(Exception, match="not still"):
        Calibration.from_still(moving)


def test_a_clamp_is_logged_once_per_episode_and_counted(caplog: pytest.LogCaptureFixture) -> None:
    retargeter = Retargeter(MODEL)
    rng = np.random.default_rng(5)
    with caplog.at_level("WARNING", logger="throwopt.operator.retarget"):
        for k in range(50):
            # the elbow straight, jittering just below and above 0 (clamps on about half)
            q = np.array([0.3, 0.1, 0.0, float(rng.normal(0.0, 0.01))])
            retargeter.solve(_frame(q, 0.01 * k))
    clamped = sum(1 for r in caplog.records if "elbow" in r.getMessage())
    assert clamped == 1, caplog.text
    assert 10 < retargeter.clamp_counts[3] < 40
    retargeter.reset()
    assert retargeter.clamp_counts == [0, 0, 0, 0]


def test_calibration_refuses_a_still_arm_that_does_not_hang() -> None:
    """A pitcher's set position (forearm across the chest) is still but not the gravity-down
    pose; calibrating on it would turn every later angle. The hanging arm passes."""
    n = 120
    t = np.arange(n) / 120.0
    ua0, fa0 = _segments_from_urdf(np.zeros(4))
    quat_ua = np.array([matrix_to_quat(ua0)] * n)
    quat_fa = np.array([matrix_to_quat(fa0)] * n)
    shoulder = np.tile([0.0, -0.2, 1.45], (n, 1))
    hanging_elbow = shoulder + np.array([0.02, 0.0, -0.30])
    hanging_hand = hanging_elbow + np.array([0.03, 0.0, -0.26])
    hanging = Recording(t, shoulder, hanging_elbow, hanging_hand, quat_ua, quat_fa)
    Calibration.from_still(hanging)  # no error
    set_elbow = shoulder + np.array([0.05, 0.02, -0.28])  # upper arm down, forearm across
    set_hand = set_elbow + np.array([0.20, 0.15, 0.05])
    set_position = Recording(t, shoulder, set_elbow, set_hand, quat_ua, quat_fa)
    with pytest.raises(RecordingError, match=r"forearm points 10[0-9] deg"):
        Calibration.from_still(set_position)
    # the bound is a parameter, with units
    Calibration.from_still(set_position, max_tilt_deg=120.0)


def test_a_quaternion_at_any_scale_is_its_rotation_and_a_degenerate_one_is_refused() -> None:
    quat = np.array([0.96, 0.1, -0.2, 0.15])
    rotation = quat_to_matrix(quat)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    for scale in (1e300, 1e-6, -3.0):  # squaring 1e300 overflowed: the identity came back
        np.testing.assert_allclose(quat_to_matrix(quat * scale), rotation, atol=1e-12)
    for bad in (
        [0.0, 0.0, 0.0, 0.0],
        [np.inf, 0.0, 0.0, 0.0],
        [np.nan, 1.0, 0.0, 0.0],
        [1e-12] * 4,
    ):
        with pytest.raises(ValueError, match="not a rotation"):
            quat_to_matrix(bad)


def test_calibration_leaves_out_quaternions_that_are_not_rotations() -> None:
    """Zero quaternions in the still second (a tracker that lost a rigid body may send them)
    raised a ValueError from deep inside; they are left out like occluded samples."""
    n = 120
    ua0, fa0 = _segments_from_urdf(np.zeros(4))
    quat_ua = np.array([matrix_to_quat(ua0)] * n)
    quat_fa = np.array([matrix_to_quat(fa0)] * n)
    t = np.arange(n) / 120.0
    zeros = np.zeros((n, 3))
    clean = Recording(t, zeros, zeros, zeros, quat_ua, quat_fa)
    damaged_ua, damaged_fa = quat_ua.copy(), quat_fa.copy()
    damaged_ua[::3] = 0.0
    damaged_fa[1::3] = 0.0
    damaged_ua[5] *= 1e300
    damaged = Recording(t, zeros, zeros, zeros, damaged_ua, damaged_fa)
    expected = Calibration.from_still(clean)
    got = Calibration.from_still(damaged)
    np.testing.assert_allclose(got.ua_rotation, expected.ua_rotation, atol=1e-12)
    np.testing.assert_allclose(got.fa_rotation, expected.fa_rotation, atol=1e-12)
    assert learn_forward_azimuth_deg(damaged) == pytest.approx(learn_forward_azimuth_deg(clean))
    nothing = Recording(t, zeros, zeros, zeros, np.zeros((n, 4)), quat_fa)
    with pytest.raises(RecordingError, match="not rotations"):
        Calibration.from_still(nothing)
    with pytest.raises(RecordingError, match="no upper-arm orientation"):
        learn_forward_azimuth_deg(nothing)


def test_the_forward_direction_is_the_per_row_sum_of_the_upper_arms_z_axes() -> None:
    # the batch rotation (scipy) against the obvious per-row loop over quat_to_matrix, on still
    # segments at random headings with noisy, unnormalised and huge-scaled quaternions
    rng = np.random.default_rng(11)
    n = 240
    t = np.arange(n) / 240.0
    zeros = np.zeros((n, 3))
    for _ in range(10):
        quats = Rotation.random(n, random_state=rng).as_quat()[:, [3, 0, 1, 2]]
        quats *= rng.uniform(0.5, 2.0, (n, 1))
        quats[7] *= 1e300
        quats[9] = 0.0  # not a rotation: left out
        recording = Recording(t, zeros, zeros, zeros, quats, quats)
        backward = sum(quat_to_matrix(q)[:, 2] for k, q in enumerate(quats) if k != 9)
        expected = math.degrees(math.atan2(-backward[1], -backward[0]))
        assert learn_forward_azimuth_deg(recording) == pytest.approx(expected, abs=1e-12)
