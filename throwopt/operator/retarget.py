"""Manual control: the operator's upper-arm and forearm orientations -> the robot's 4 joint angles.

Chain (``robot/urdf/agile_arm.urdf``): ``R_upper = Ry(-q1) Rx(-q2) Rz(-q3)`` (pitch about -y, roll
about -x, yaw about -z) and ``R_fore = R_upper Ry(-q4)`` (elbow about -y); zero pose hanging.
The mocap segment frame (x proximal->distal, y the elbow hinge axis) sits in the robot's link
frames as ``x_seg = -z_link, y_seg = -y_link, z_seg = -x_link`` (:data:`SEGMENT_IN_LINK`).

Calibration: with the operator's arm hanging still (the gravity-down pose = the robot's zero pose)
the segment orientations ``C_ua``, ``C_fa`` are recorded; afterwards each segment's link
orientation is ``R_link = R_seg C^T`` (any fixed marker-to-bone offset cancels). Without a still
segment, :meth:`Calibration.ideal` assumes the markers sit exactly on the bones
(``C = SEGMENT_IN_LINK``).

Solution: YXZ Euler angles of ``R_upper`` (two branches, ``q2`` and ``pi - q2``) and the angle of
``R_upper^T R_fore`` about y (its off-axis part, e.g. pronation, is dropped). The branch and each
angle's multiple of 2 pi are chosen nearest the previous solution (continuity at wrap-around); at
the Euler singularity (``|cos q2| < singular_cos``: the arm horizontal to the side) pitch is held at
its previous value and only the sum/difference that is defined is solved. Results are clamped to
the joint limits (the :class:`RetargetResult` says which); an occluded frame holds the last value.
A clamp is logged once per joint per episode (until :meth:`Retargeter.reset`); the frames are
counted in :attr:`Retargeter.clamp_counts` (an elbow resting straight clamps on every frame).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from throwopt.errors import RecordingError
from throwopt.operator.recording import ArmFrame, Recording
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "SEGMENT_IN_LINK",
    "Calibration",
    "RetargetResult",
    "Retargeter",
    "is_rotation",
    "joint_angles_to_segments",
    "learn_forward_azimuth_deg",
    "quat_to_matrix",
]

#: Columns: the segment frame's x, y, z axes expressed in the robot link frame.
SEGMENT_IN_LINK = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
SEGMENT_IN_LINK.setflags(write=False)


def quat_to_matrix(quat_wxyz: object) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); normalised first (plain floats: the
    retargeter calls it twice a frame, and scipy's ``Rotation`` takes ~9x as long for one).

    Raises:
        ValueError: a non-finite entry, or a norm too small for a direction (1e-9).
    """
    w, x, y, z = (float(v) for v in np.asarray(quat_wxyz, dtype=float))
    # scaled by its largest entry first: squaring 1e300 overflows to a norm of inf (and the
    # identity rotation), squaring 1e-200 underflows to 0
    scale = max(abs(w), abs(x), abs(y), abs(z))
    if not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(f"quaternion {quat_wxyz} is not a rotation")
    w, x, y, z = w / scale, x / scale, y / scale, z / scale
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not norm * scale > 1e-9:
        raise ValueError(f"quaternion {quat_wxyz} has norm {norm * scale}, not a rotation")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def joint_angles_to_segments(q_rad: object) -> tuple[np.ndarray, np.ndarray]:
    """The robot's upper-arm and forearm link orientations for ``q_rad`` (world = robot base).

    Independent of Pinocchio (the tests compare it with the URDF's kinematics).
    """
    q = np.asarray(q_rad, dtype=float)
    upper = _ry(-q[0]) @ _rx(-q[1]) @ _rz(-q[2])
    return upper, upper @ _ry(-q[3])


@dataclass(frozen=True, slots=True)
class Calibration:
    """The operator's segment orientations in the gravity-down pose (= the robot's zero pose).

    Attributes:
        ua_rotation, fa_rotation: 3x3 rotation matrices (recording frame <- segment frame) of the
            upper arm and forearm with the arm hanging still.
    """

    ua_rotation: np.ndarray = field(repr=False)
    fa_rotation: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        for name in ("ua_rotation", "fa_rotation"):
            m = np.array(getattr(self, name), dtype=float)
            if m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-6):
                raise ValueError(f"Calibration.{name} is not a 3x3 rotation matrix")
            m.setflags(write=False)
            object.__setattr__(self, name, m)

    @classmethod
    def ideal(cls) -> Calibration:
        """Markers exactly on the bones, operator facing +x: segment = link * SEGMENT_IN_LINK."""
        return cls(SEGMENT_IN_LINK, SEGMENT_IN_LINK)

    @classmethod
    def from_quaternions(cls, ua_quat_wxyz: object, fa_quat_wxyz: object) -> Calibration:
        """Given explicitly: the two segment quaternions (w, x, y, z) of the hanging arm."""
        return cls(quat_to_matrix(ua_quat_wxyz), quat_to_matrix(fa_quat_wxyz))

    @classmethod
    def from_still(
        cls,
        recording: Recording,
        *,
        duration_s: float = 1.0,
        max_motion_m: float = 0.03,
        max_tilt_deg: float = 35.0,
    ) -> Calibration:
        """Average the orientations over the first ``duration_s`` of ``recording`` [s].

        The still arm must also *hang*: a pitcher's set position, hands at the chest, is still
        but is not the gravity-down pose, and calibrating on it turns every later angle.

        Raises:
            RecordingError: no orientations there, the hand moved more than ``max_motion_m``
                [m] from its mean (the arm was not still), or the upper arm or the forearm
                (shoulder -> elbow, elbow -> hand) points more than ``max_tilt_deg`` from straight
                down (the arm was not hanging; skipped when those positions are missing).
        """
        if len(recording) == 0:
            raise RecordingError("cannot calibrate from an empty recording", path=recording.source)
        t = recording.t_s
        keep = t <= t[0] + duration_s
        keep &= is_rotation(recording.ua_quat_wxyz) & is_rotation(recording.fa_quat_wxyz)
        if not np.any(keep):
            raise RecordingError(
                f"no segment orientations in the first {duration_s} s to calibrate from "
                "(occluded, or not rotations: a zero or non-finite quaternion)",
                path=recording.source,
            )
        hand = recording.hand_m[keep]
        hand = hand[~np.isnan(hand[:, 0])]
        if hand.size:
            motion = float(np.max(np.linalg.norm(hand - hand.mean(axis=0), axis=1)))
            if motion > max_motion_m:
                raise RecordingError(
                    f"the arm is not still in the first {duration_s} s: the hand moves "
                    f"{motion:.3f} m > max_motion_m={max_motion_m} m",
                    path=recording.source,
                )
        for name, top, bottom in (
            ("upper arm", recording.shoulder_m, recording.elbow_m),
            ("forearm", recording.elbow_m, recording.hand_m),
        ):
            segment = bottom[keep] - top[keep]
            segment = segment[np.all(np.isfinite(segment), axis=1)]
            if not len(segment):
                continue
            mean = segment.mean(axis=0)
            length = float(np.linalg.norm(mean))
            if length < 0.05:
                continue  # no joint centres recorded (or a degenerate segment): nothing to check
            tilt = math.degrees(math.acos(min(1.0, max(-1.0, -mean[2] / length))))
            if tilt > max_tilt_deg:
                raise RecordingError(
                    f"the arm is not hanging in the first {duration_s} s: the {name} points "
                    f"{tilt:.0f} deg from straight down > max_tilt_deg={max_tilt_deg} deg",
                    path=recording.source,
                )
        return cls(
            _mean_rotation(recording.ua_quat_wxyz[keep]),
            _mean_rotation(recording.fa_quat_wxyz[keep]),
        )


def is_rotation(quats_wxyz: np.ndarray) -> np.ndarray:
    """Per row of ``(N, 4)`` quaternions, whether it is one :func:`quat_to_matrix` takes
    (finite, norm above 1e-9 after scaling by its largest entry)."""
    quats = np.asarray(quats_wxyz, dtype=float)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        scale = np.max(np.abs(quats), axis=1)
        finite = np.all(np.isfinite(quats), axis=1) & (scale > 0.0)
        safe = np.where(finite, scale, 1.0)
        norm = np.linalg.norm(np.where(finite[:, None], quats, 0.0) / safe[:, None], axis=1)
    return finite & (norm * safe > 1e-9)


def _unit_rows(quats: np.ndarray) -> np.ndarray:
    scale = np.max(np.abs(quats), axis=1, keepdims=True)
    scaled = quats / scale
    return scaled / np.linalg.norm(scaled, axis=1, keepdims=True)


def _mean_rotation(quats: np.ndarray) -> np.ndarray:
    """Rotation of the sign-aligned mean of the unit quaternions (fine for a still segment)."""
    quats = _unit_rows(np.asarray(quats, dtype=float))
    ref = quats[0]
    aligned = np.where((quats @ ref)[:, None] < 0.0, -quats, quats)
    return quat_to_matrix(aligned.mean(axis=0))


def learn_forward_azimuth_deg(recording: Recording, *, still_s: float = 1.0) -> float:
    """The operator's forward direction [deg] from a still segment with the arm hanging.

    With the arm hanging, the upper arm's segment z axis (x proximal->distal, y the elbow hinge)
    points backwards (the forearm flexes forwards about +y): forward is its horizontal opposite.
    Pass the result as ``DetectorConfig.forward_azimuth_deg``.
    """
    t = recording.t_s
    if len(recording) == 0:
        raise RecordingError("an empty recording has no still segment", path=recording.source)
    keep = (t <= t[0] + still_s) & is_rotation(recording.ua_quat_wxyz)
    if not np.any(keep):
        raise RecordingError(
            f"no upper-arm orientation in the first {still_s} s to learn the forward direction",
            path=recording.source,
        )
    quats = _unit_rows(recording.ua_quat_wxyz[keep])[:, [1, 2, 3, 0]]  # scipy's x, y, z, w
    backward = Rotation.from_quat(quats).as_matrix()[:, :, 2].sum(axis=0)
    return math.degrees(math.atan2(-backward[1], -backward[0]))


@dataclass(frozen=True, slots=True)
class RetargetResult:
    """One retargeted frame.

    Attributes:
        q_rad: Joint angles within the limits [rad] (pitch, roll, yaw, elbow).
        unclamped_q_rad: Before clamping [rad].
        is_clamped: Per joint, whether the limit was applied.
        is_held: True when the frame was occluded and the last value was held.
        is_singular: True when the Euler singularity was handled (pitch held).
    """

    q_rad: np.ndarray
    unclamped_q_rad: np.ndarray
    is_clamped: tuple[bool, ...]
    is_held: bool = False
    is_singular: bool = False


def _nearest(angle: float, reference: float) -> float:
    """``angle + 2 pi k`` nearest ``reference``."""
    return angle + 2.0 * math.pi * round((reference - angle) / (2.0 * math.pi))


class Retargeter:
    """Stateful retargeting (continuity needs the previous solution).

    Usage::

        retargeter = Retargeter(model, Calibration.from_still(recording))
        for frame in recording.frames():
            q = retargeter.retarget(frame)  # (4,) rad, clamped to the joint limits

    Args:
        model: The robot model (joint limits).
        calibration: The gravity-down pose; default :meth:`Calibration.ideal`.
        singular_cos: Below this ``|cos q2|`` pitch is held (Euler singularity).
        initial_q_rad: The "previous" solution before the first frame (default zero pose).
    """

    def __init__(
        self,
        model: RobotModel,
        calibration: Calibration | None = None,
        *,
        singular_cos: float = 1e-6,
        initial_q_rad: object | None = None,
    ) -> None:
        self.model = model
        self.calibration = calibration or Calibration.ideal()
        self.singular_cos = float(singular_cos)
        self._min = np.asarray(model.min_q_rad, dtype=float)
        self._max = np.asarray(model.max_q_rad, dtype=float)
        start = np.zeros(4) if initial_q_rad is None else np.asarray(initial_q_rad, dtype=float)
        self._previous = start.copy()  # unclamped, for continuity
        self._last_q = np.clip(start, self._min, self._max)
        self._warned = [False] * 4
        #: Per joint, how many frames were clamped since construction or :meth:`reset`.
        self.clamp_counts = [0, 0, 0, 0]

    def reset(self, q_rad: object | None = None) -> None:
        """Forget the previous solution (start again from ``q_rad`` or zero)."""
        start = np.zeros(4) if q_rad is None else np.asarray(q_rad, dtype=float)
        self._previous = start.copy()
        self._last_q = np.clip(start, self._min, self._max)
        self._warned = [False] * 4
        self.clamp_counts = [0, 0, 0, 0]

    def retarget(self, frame: ArmFrame) -> np.ndarray:
        """Joint angles [rad] for ``frame``, clamped to the limits (a copy)."""
        return self.solve(frame).q_rad.copy()

    def solve(self, frame: ArmFrame) -> RetargetResult:
        """Like :meth:`retarget` with the details (clamped joints, held, singular)."""
        if not frame.has_orientations:
            q = self._last_q.copy()
            q.setflags(write=False)
            return RetargetResult(q, q, (False,) * 4, is_held=True)
        try:
            ua = quat_to_matrix(frame.ua_quat_wxyz)
            fa = quat_to_matrix(frame.fa_quat_wxyz)
        except ValueError:
            q = self._last_q.copy()
            q.setflags(write=False)
            return RetargetResult(q, q, (False,) * 4, is_held=True)
        return self.solve_rotations(ua, fa)

    def solve_rotations(self, ua_rotation: np.ndarray, fa_rotation: np.ndarray) -> RetargetResult:
        """Retarget segment rotation matrices (recording frame <- segment frame)."""
        cal = self.calibration
        upper = ua_rotation @ cal.ua_rotation.T
        fore = fa_rotation @ cal.fa_rotation.T
        previous = self._previous
        # R = Ry(a) Rx(b) Rz(c) with a = -q1, b = -q2, c = -q3
        sin_b = -upper[1, 2]
        cos_b_abs = math.hypot(upper[0, 2], upper[2, 2])
        singular = cos_b_abs < self.singular_cos
        candidates = []
        if singular:
            b = math.copysign(math.pi / 2.0, sin_b)
            a = -previous[0]
            # pitch and yaw turn about the same axis here: keep pitch, solve yaw from
            # Ry(a)^T R = Rx(b) Rz(c), whose first row is (cos c, -sin c, 0)
            r = _ry(a).T @ upper
            c = math.atan2(-r[0, 1], r[0, 0])
            candidates.append((a, b, c))
        else:
            b = math.atan2(sin_b, cos_b_abs)
            a = math.atan2(upper[0, 2], upper[2, 2])
            c = math.atan2(upper[1, 0], upper[1, 1])
            candidates.append((a, b, c))
            candidates.append((a + math.pi, math.pi - b, c + math.pi))
        best = np.zeros(3)
        best_cost = math.inf
        for a, b, c in candidates:
            q = np.array(
                [
                    _nearest(-a, previous[0]),
                    _nearest(-b, previous[1]),
                    _nearest(-c, previous[2]),
                ]
            )
            inside = np.clip(q, self._min[:3], self._max[:3])
            cost = float(np.sum((q - previous[:3]) ** 2)) + 100.0 * float(np.sum((q - inside) ** 2))
            if cost < best_cost:
                best, best_cost = q, cost
        elbow_rel = upper.T @ fore  # ~ Ry(-q4)
        q4 = _nearest(-math.atan2(elbow_rel[0, 2], elbow_rel[0, 0]), previous[3])
        unclamped = np.array([best[0], best[1], best[2], q4])
        self._previous = unclamped.copy()
        q = np.clip(unclamped, self._min, self._max)
        clamped = tuple(bool(v) for v in (q != unclamped))
        for i, flag in enumerate(clamped):
            if not flag:
                continue
            self.clamp_counts[i] += 1
            if not self._warned[i]:
                logger.warning(
                    "joint %s=%.3f rad outside [%.2f, %.2f] rad: clamped (logged once until "
                    "reset(); Retargeter.clamp_counts counts the frames)",
                    self.model.joint_names[i],
                    unclamped[i],
                    self._min[i],
                    self._max[i],
                )
                self._warned[i] = True
        self._last_q = q.copy()
        q.setflags(write=False)
        unclamped.setflags(write=False)
        return RetargetResult(q, unclamped, clamped, is_singular=singular)
