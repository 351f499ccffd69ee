"""The synthetic operator's kinematics: joint paths, the 4-DoF arm, Cartesian hand paths by inverse
kinematics, the truth and the sampling into a degraded :class:`Recording`.

The arm is the robot's own chain (``throwopt.operator.retarget``: pitch about -y, roll about -x,
yaw about -z, elbow about -y; zero = hanging) scaled to the operator's segment lengths. Positions
are relative to the shoulder unless a shoulder path is given.

Inverse kinematics of the chain (:func:`arm_ik`): the elbow angle follows from the shoulder-hand
distance; the elbow then lies on a circle about the shoulder-hand axis, and the *swivel* angle
picks the point on it: measured about that axis (right-handed) from the direction of -y projected
perpendicular to the axis (the generator's throws keep the shoulder-hand axis at least 65 deg
from y, so this reference never degenerates). The shoulder's three angles follow from the
upper arm's direction and the hinge axis (normal to the arm's plane).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from throwopt.operator.recording import Recording
from throwopt.operator.synthetic_specs import OperatorSpec

JointPath = Callable[[np.ndarray], np.ndarray]
#: Shoulder positions (n, 3) [m] at the times (n,) [s], in the world frame.
ShoulderPath = Callable[[np.ndarray], np.ndarray]
Segment = tuple[float, float, np.ndarray, np.ndarray]  # (t_start, duration, q_from, q_to)

TRUTH_RATE_HZ = 2000.0
_SEGMENT_IN_LINK = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
_SWIVEL_REFERENCE = np.array([0.0, -1.0, 0.0])


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile 10 x^3 - 15 x^4 + 6 x^5 of ``tau`` clipped to [0, 1]."""
    x = np.clip(tau, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def joint_path(segments: list[Segment]) -> JointPath:
    """Joint angles (n, 4) [rad] over time: each segment moves from ``q_from`` to ``q_to`` along
    a minimum-jerk profile; a later segment takes over from its start time."""

    def q_of_t(t: np.ndarray) -> np.ndarray:
        q = np.repeat(segments[0][2][None, :], len(t), axis=0)
        for start, duration, q_from, q_to in segments:
            s = min_jerk((t - start) / duration)[:, None]
            active = (t >= start)[:, None]
            q = np.where(active, q_from[None, :] + s * (q_to - q_from)[None, :], q)
        return q

    return q_of_t


def rot(axis: int, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) about the coordinate ``axis`` (0 x, 1 y, 2 z) by ``angles``
    [rad] (scipy's ``Rotation.from_euler`` products take ~4x as long)."""
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros((len(angles), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, i, j] = -s
    out[:, j, i] = s
    return out


def arm(q: np.ndarray, upper_arm_m: float, forearm_m: float, azimuth_rad: float) -> tuple:
    """Elbow, hand (n, 3) [m, from the shoulder] and upper-arm/forearm segment rotations
    (n, 3, 3) (segment x along the bone, towards the distal joint) of joint angles (n, 4)."""
    upper = rot(1, -q[:, 0]) @ rot(0, -q[:, 1]) @ rot(2, -q[:, 2])
    fore = upper @ rot(1, -q[:, 3])
    turn = rot(2, np.full(len(q), azimuth_rad))
    upper = turn @ upper
    fore = turn @ fore
    down = np.array([0.0, 0.0, -1.0])
    elbow = upper_arm_m * (upper @ down)
    hand = elbow + forearm_m * (fore @ down)
    return elbow, hand, upper @ _SEGMENT_IN_LINK, fore @ _SEGMENT_IN_LINK


def _swivel_frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors e1, e2 (n, 3) perpendicular to the unit ``axis`` (n, 3): e1 is -y projected
    off the axis, e2 = axis x e1."""
    e1 = _SWIVEL_REFERENCE[None, :] - (axis @ _SWIVEL_REFERENCE)[:, None] * axis
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return e1, np.cross(axis, e1)


def swivel_of(elbow: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """The swivel angle (n,) [rad] of elbow and hand positions (n, 3) relative to the shoulder."""
    axis = hand / np.linalg.norm(hand, axis=1)[:, None]
    e1, e2 = _swivel_frame(axis)
    return np.arctan2(np.sum(elbow * e2, axis=1), np.sum(elbow * e1, axis=1))


def arm_ik(
    hand: np.ndarray, swivel_rad: np.ndarray, upper_arm_m: float, forearm_m: float
) -> np.ndarray:
    """Joint angles (n, 4) [rad] that put the hand at ``hand`` (n, 3) [m, from the shoulder,
    azimuth 0] with the elbow at ``swivel_rad`` (n,) (the module docstring defines it).

    Raises:
        ValueError: a hand position out of reach (the elbow would have to straighten fully or
            fold onto the upper arm).
    """
    distance = np.linalg.norm(hand, axis=1)
    reach_max, reach_min = upper_arm_m + forearm_m, abs(upper_arm_m - forearm_m)
    if np.any(distance >= reach_max * (1.0 - 1e-6)) or np.any(distance <= reach_min * 1.001):
        worst = float(np.max(distance))
        raise ValueError(
            f"hand path out of reach: shoulder-hand distance up to {worst:.3f} m for an arm of "
            f"{upper_arm_m:.3f} + {forearm_m:.3f} m"
        )
    cos_elbow = (distance**2 - upper_arm_m**2 - forearm_m**2) / (2.0 * upper_arm_m * forearm_m)
    elbow_angle = np.arccos(np.clip(cos_elbow, -1.0, 1.0))
    axis = hand / distance[:, None]
    cos_alpha = (upper_arm_m**2 + distance**2 - forearm_m**2) / (2.0 * upper_arm_m * distance)
    sin_alpha = np.sqrt(np.clip(1.0 - cos_alpha**2, 0.0, 1.0))
    e1, e2 = _swivel_frame(axis)
    radial = np.cos(swivel_rad)[:, None] * e1 + np.sin(swivel_rad)[:, None] * e2
    u = cos_alpha[:, None] * axis + sin_alpha[:, None] * radial  # upper arm direction
    f = (hand - upper_arm_m * u) / forearm_m
    # in the upper arm's link frame the upper arm is -z and the forearm (sin e, 0, -cos e):
    # u x f = -sin(e) y
    y = -np.cross(u, f) / np.sin(elbow_angle)[:, None]
    z = -u
    x = np.cross(y, z)
    upper = np.stack([x, y, z], axis=2)
    a, b, c = Rotation.from_matrix(upper).as_euler("YXZ").T  # upper = Ry(a) Rx(b) Rz(c)
    return np.column_stack([-a, -b, -c, elbow_angle])


def quats(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of the rotation matrices (n, 3, 3), w >= 0 at the first and
    the sign continuous along the rows."""
    out = Rotation.from_matrix(rotations).as_quat(canonical=True)[:, [3, 0, 1, 2]]
    for k in range(1, len(out)):  # keep the sign continuous, as the real files do
        if float(out[k] @ out[k - 1]) < 0.0:
            out[k] = -out[k]
    return out


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (n, 4) quaternions (w, x, y, z), norms kept (scipy's
    ``Rotation`` composition normalises and takes ~20x as long)."""
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.column_stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def speed_profile(t: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """Hand speed (n,) [m/s] by central differences."""
    return np.linalg.norm(np.gradient(hand, t, axis=0), axis=1)


def world_hand(
    q_of_t: JointPath,
    shoulder_of_t: ShoulderPath | None,
    t: np.ndarray,
    operator: OperatorSpec,
    azimuth_rad: float,
) -> np.ndarray:
    """The true hand position (n, 3) [m, world] at the times ``t`` (n,) [s]."""
    _, hand, _, _ = arm(q_of_t(t), operator.upper_arm_m, operator.forearm_m, azimuth_rad)
    return hand if shoulder_of_t is None else hand + shoulder_of_t(t)


def _offset_rotation(rotvec_deg: tuple[float, float, float], n: int) -> np.ndarray | None:
    if not any(rotvec_deg):
        return None
    matrix = Rotation.from_rotvec(np.radians(np.asarray(rotvec_deg, dtype=float))).as_matrix()
    return np.repeat(matrix[None, :, :], n, axis=0)


def sample(
    q_of_t: JointPath,
    end_s: float,
    operator: OperatorSpec,
    azimuth_rad: float,
    rng: np.random.Generator,
    source: str,
    shoulder_of_t: ShoulderPath | None = None,
) -> Recording:
    """The motion sampled at the operator's rate, with the marker clusters' offsets, then
    degraded (timestamp jitter, marker noise, quaternion noise, dropouts, one occlusion burst)."""
    period = 1.0 / operator.rate_hz
    n = int(end_s / period) + 1
    jitter = np.clip(rng.normal(0.0, operator.jitter_s, n), -period / 3.0, period / 3.0)
    t = np.arange(n) * period + (jitter if operator.jitter_s > 0.0 else 0.0)
    t[0] = 0.0
    elbow, hand, ua, fa = arm(q_of_t(t), operator.upper_arm_m, operator.forearm_m, azimuth_rad)
    shoulder = np.zeros((n, 3)) if shoulder_of_t is None else shoulder_of_t(t)
    elbow = elbow + shoulder
    hand = hand + shoulder
    if any(operator.elbow_marker_offset_m):
        elbow = elbow + ua @ np.asarray(operator.elbow_marker_offset_m, dtype=float)
    if any(operator.hand_marker_offset_m):
        hand = hand + fa @ np.asarray(operator.hand_marker_offset_m, dtype=float)
    ua_off = _offset_rotation(operator.ua_cluster_offset_deg, n)
    fa_off = _offset_rotation(operator.fa_cluster_offset_deg, n)
    ua_q = quats(ua if ua_off is None else ua @ ua_off)
    fa_q = quats(fa if fa_off is None else fa @ fa_off)
    if operator.noise_m > 0.0:
        for block in (shoulder, elbow, hand):
            block += rng.normal(0.0, operator.noise_m, block.shape)
    if operator.noise_deg > 0.0:
        sigma = math.radians(operator.noise_deg) / 2.0
        for block in (ua_q, fa_q):
            small = np.column_stack([np.ones(n), rng.normal(0.0, sigma, (n, 3))])
            block[:] = quat_multiply(block, small / np.linalg.norm(small, axis=1)[:, None])
    lost = rng.random(n) < operator.dropout_probability
    lost[t < 0.2] = False  # keep the very start visible
    for block in (shoulder, elbow, hand, ua_q, fa_q):
        block[lost] = np.nan
    if operator.burst_s > 0.0:
        start = rng.uniform(operator.still_s, max(end_s - operator.burst_s, operator.still_s))
        burst = (t >= start) & (t < start + operator.burst_s)
        hand[burst] = np.nan
        elbow[burst] = np.nan
    return Recording(t, shoulder, elbow, hand, ua_q, fa_q, source=source)
