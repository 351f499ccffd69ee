"""The robot model: the URDF loaded once into an immutable object.

``RobotModel`` knows the joint names and limits, the actuator of each joint and the frames the
rest of throwopt needs (``fingertip``, ``ball``). Per-call scratch lives in a Pinocchio ``Data``
made by :meth:`RobotModel.create_data` (model is immutable, data is scratch).

The Pinocchio model carries the motors' reflected rotor inertia in ``pin_model.armature``
(:class:`~throwopt.robot.config.ArmConfig`), so that ``pinocchio.rnea``, ``crba``, ``aba`` and
the symbolic dynamics (:mod:`throwopt.robot.symbolic`) all include it.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from throwopt.arrays import readonly
from throwopt.errors import ModelError, StateError
from throwopt.robot.config import ACTUATOR_FIGURES, DEFAULT_ARM, DEFAULT_URDF, ArmConfig

logger = logging.getLogger(__name__)

__all__ = [
    "RobotModel",
    "example_robot_urdf",
    "load_model",
]

#: Gear reduction named in a URDF <transmission> -> the AK80 model it means.
_ACTUATOR_BY_REDUCTION = {9.0: "AK80-9", 6.0: "AK80-6"}


@dataclass(frozen=True, slots=True)
class RobotModel:
    """An arm loaded from a URDF. Immutable; share it across threads and requests.

    Attributes:
        urdf_path: The URDF this model was loaded from.
        pin_model: The Pinocchio model of the arm without the ball. Treat as read-only.
        joint_names: Names of the actuated joints, in URDF (Pinocchio) order.
        min_q_rad, max_q_rad: Joint position limits [rad].
        max_dq_rad_s: Joint velocity limits [rad/s] (the motors' physical speed).
        max_tau_nm: Joint torque limits [N m] (the actuators' peak torque).
        actuators: Actuator model per joint (``"AK80-9"``, ``"AK80-6"``), or ``None`` where the
            URDF does not say.
        ball_frame_id, fingertip_frame_id: Pinocchio frame ids.
        arm: The figures the URDF does not carry (ball, shoulder height, CAN ids, armature).
    """

    urdf_path: Path
    pin_model: pin.Model = field(repr=False)
    joint_names: tuple[str, ...]
    min_q_rad: np.ndarray = field(repr=False)
    max_q_rad: np.ndarray = field(repr=False)
    max_dq_rad_s: np.ndarray = field(repr=False)
    max_tau_nm: np.ndarray = field(repr=False)
    actuators: tuple[str | None, ...]
    ball_frame_id: int
    fingertip_frame_id: int
    arm: ArmConfig

    # ------------------------------------------------------------------ sizes and data
    @property
    def nq(self) -> int:
        """Number of configuration coordinates."""
        return int(self.pin_model.nq)

    @property
    def nv(self) -> int:
        """Number of velocity coordinates (= actuated joints for the arms we use)."""
        return int(self.pin_model.nv)

    def create_data(self) -> pin.Data:
        """A fresh Pinocchio workspace for this model."""
        return self.pin_model.createData()

    def loaded_model(self) -> pin.Model:
        """A copy of the Pinocchio model with the ball's mass added at the ball frame.

        This is the arm while it holds the ball (before release).
        """
        loaded = pin.Model(self.pin_model)
        frame = loaded.frames[self.ball_frame_id]
        ball = pin.Inertia.FromSphere(self.arm.ball_mass_kg, self.arm.ball_radius_m)
        loaded.inertias[frame.parentJoint] = loaded.inertias[
            frame.parentJoint
        ] + frame.placement.act(ball)
        return loaded

    # ------------------------------------------------------------------ figures
    @property
    def armature_kgm2(self) -> np.ndarray:
        """Reflected rotor inertia of each joint [kg m^2] (``pin_model.armature``, a copy)."""
        return readonly(self.pin_model.armature)

    def perturbed(
        self,
        *,
        mass_scale: float | Sequence[float] = 1.0,
        armature_scale: float | Sequence[float] = 1.0,
    ) -> RobotModel:
        """The same arm with other dynamics: each moving link's mass and inertia times
        ``mass_scale`` (scalar or one per joint's link, URDF order; the centres of mass stay) and
        each joint's armature times ``armature_scale``. Kinematics and limits are unchanged.

        This is the arm a simulator runs when the real robot differs from the model the planner
        knows (``armature_scale=0`` is the bare URDF).

        Raises:
            ModelError: a scale of the wrong length, negative or not finite.
        """
        masses = _scale_vector(mass_scale, self.nv, "mass_scale")
        armatures = _scale_vector(armature_scale, self.nv, "armature_scale")
        pin_model = pin.Model(self.pin_model)
        for i in range(1, pin_model.njoints):
            inertia = pin_model.inertias[i]
            s = float(masses[pin_model.joints[i].idx_v])
            pin_model.inertias[i] = pin.Inertia(
                s * inertia.mass, np.array(inertia.lever), s * np.array(inertia.inertia)
            )
        armature = np.array(pin_model.armature, dtype=float) * armatures
        pin_model.armature = armature
        arm = replace(self.arm, armature_kgm2=tuple(float(a) for a in armature))
        return replace(self, pin_model=pin_model, arm=arm)

    def with_limits(
        self,
        *,
        actuators: Sequence[str] | None = None,
        max_tau_nm: float | Sequence[float] | None = None,
        max_dq_rad_s: float | Sequence[float] | None = None,
    ) -> RobotModel:
        """The same arm with other actuators or lower limits (kinematics and links unchanged).

        Args:
            actuators: One actuator model per joint, URDF order (:data:`ACTUATOR_FIGURES` keys,
                e.g. ``("AK80-9", "AK80-9", "AK80-9", "AK80-6")``). A joint whose actuator
                changes takes that actuator's peak torque, speed and reflected rotor inertia
                (``pin_model.armature``).
            max_tau_nm: Torque limit per joint [N m] (or one for all), each in ``(0, peak]``.
            max_dq_rad_s: Velocity limit per joint [rad/s] (or one for all), each in
                ``(0, max speed]``.

        The ceilings are each joint's actuator's peak torque and speed, or the URDF's limits
        where the joint's actuator is not known. ``pin_model.effortLimit`` and
        ``velocityLimit`` keep the URDF's figures; :attr:`max_tau_nm` and :attr:`max_dq_rad_s`
        are the limits in force (what the planner and every check use).

        Raises:
            ModelError: an unknown actuator, a wrong count, or a limit that is not finite and
                positive or exceeds its ceiling (the message names the joint, value and bound).
        """
        names = self.actuators
        if actuators is not None:
            given = tuple(str(a) for a in actuators)
            if len(given) != self.nv:
                raise ModelError(f"actuators: {len(given)} given, the arm has {self.nv} joints")
            for i, given_name in enumerate(given):
                if given_name not in ACTUATOR_FIGURES:
                    raise ModelError(
                        f"actuators[{i}] ({self.joint_names[i]}) = {given_name!r} is not one of "
                        f"{sorted(ACTUATOR_FIGURES)}"
                    )
            names = given
        changed = [names[i] != self.actuators[i] for i in range(self.nv)]
        peak_tau = np.array(self.pin_model.effortLimit, dtype=float)
        peak_dq = np.array(self.pin_model.velocityLimit, dtype=float)
        for i, name in enumerate(names):
            if name is not None:
                peak_tau[i] = ACTUATOR_FIGURES[name].peak_torque_nm
                peak_dq[i] = ACTUATOR_FIGURES[name].max_speed_rad_s
        tau = np.where(changed, peak_tau, self.max_tau_nm)
        dq = np.where(changed, peak_dq, self.max_dq_rad_s)
        if max_tau_nm is not None:
            tau = _limit_vector(max_tau_nm, peak_tau, names, self.joint_names, "max_tau_nm", "N m")
        if max_dq_rad_s is not None:
            dq = _limit_vector(
                max_dq_rad_s, peak_dq, names, self.joint_names, "max_dq_rad_s", "rad/s"
            )
        pin_model, arm = self.pin_model, self.arm
        if any(changed):
            pin_model = pin.Model(self.pin_model)
            armature = np.array(pin_model.armature, dtype=float)
            for i, name in enumerate(names):
                if changed[i] and name is not None:
                    armature[i] = ACTUATOR_FIGURES[name].armature_kgm2
            pin_model.armature = armature
            arm = replace(self.arm, armature_kgm2=tuple(float(a) for a in armature))
        return replace(
            self,
            pin_model=pin_model,
            arm=arm,
            actuators=names,
            max_tau_nm=readonly(tau),
            max_dq_rad_s=readonly(dq),
        )

    @property
    def has_urdf_limits(self) -> bool:
        """Whether the torque and velocity limits and the actuators are the URDF's own (no
        :meth:`with_limits` changed them): tables computed for the URDF hold for this model."""
        return (
            np.array_equal(self.max_tau_nm, self.pin_model.effortLimit)
            and np.array_equal(self.max_dq_rad_s, self.pin_model.velocityLimit)
            and self.actuators == _actuators_from_urdf(self.urdf_path, self.joint_names)
        )

    @property
    def total_mass_kg(self) -> float:
        """Mass of every link in the URDF, the fixed base included [kg]."""
        return float(sum(inertia.mass for inertia in self.pin_model.inertias))

    def frame_id(self, name: str) -> int:
        """The id of a named frame; :class:`ModelError` if the model has none."""
        if not self.pin_model.existFrame(name):
            raise ModelError(f"frame {name!r} is not in {self.urdf_path}")
        return int(self.pin_model.getFrameId(name))

    def segment_lengths_m(self) -> tuple[float, ...]:
        """Distances between consecutive joint origins and from the last joint to the fingertip,
        at the zero pose [m]. For the agile arm: (0, 0, 0.3375, 0.284)."""
        data = self.create_data()
        pin.framesForwardKinematics(self.pin_model, data, pin.neutral(self.pin_model))
        origins = [data.oMi[i].translation for i in range(1, self.pin_model.njoints)]
        origins.append(data.oMf[self.fingertip_frame_id].translation)
        return tuple(
            float(np.linalg.norm(b - a)) for a, b in zip(origins[:-1], origins[1:], strict=True)
        )

    def joint_axes(self) -> tuple[tuple[float, float, float], ...]:
        """Each joint's axis in its parent's frame at the zero pose (revolute/prismatic)."""
        axes: list[tuple[float, float, float]] = []
        for joint in self.pin_model.joints[1:]:
            short = joint.shortname()
            if short.endswith(("RX", "PX")):
                axes.append((1.0, 0.0, 0.0))
            elif short.endswith(("RY", "PY")):
                axes.append((0.0, 1.0, 0.0))
            elif short.endswith(("RZ", "PZ")):
                axes.append((0.0, 0.0, 1.0))
            else:
                x, y, z = (float(a) for a in joint.extract().axis)
                axes.append((x, y, z))
        return tuple(axes)

    # ------------------------------------------------------------------ checks
    def check_state(
        self,
        q_rad: object,
        dq_rad_s: object | None = None,
        *,
        check_limits: bool = True,
        what: str = "state",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Validate a joint state and return it as float arrays.

        Raises:
            StateError: wrong length, a non-finite entry, or (with ``check_limits``) a position
                outside the joint limits or a velocity above the velocity limit. The message names
                the joint, the value, the bound and the unit.
        """
        q = _as_vector(q_rad, self.nq, f"{what} q_rad")
        dq = (
            np.zeros(self.nv)
            if dq_rad_s is None
            else _as_vector(dq_rad_s, self.nv, f"{what} dq_rad_s")
        )
        if check_limits:
            for i, name in enumerate(self.joint_names):
                if not (self.min_q_rad[i] - 1e-9 <= q[i] <= self.max_q_rad[i] + 1e-9):
                    raise StateError(
                        f"{what}: q_rad[{i}] ({name}) = {q[i]:.4f} rad is outside "
                        f"[{self.min_q_rad[i]:.4f}, {self.max_q_rad[i]:.4f}] rad"
                    )
                if abs(dq[i]) > self.max_dq_rad_s[i] + 1e-9:
                    raise StateError(
                        f"{what}: dq_rad_s[{i}] ({name}) = {dq[i]:.4f} rad/s exceeds the limit "
                        f"{self.max_dq_rad_s[i]:.2f} rad/s"
                    )
        return q, dq

    # ------------------------------------------------------------------ kinematics
    def frame_position(self, q_rad: np.ndarray, frame_id: int | None = None) -> np.ndarray:
        """Position of a frame (default: the ball) in the base frame [m]."""
        fid = self.ball_frame_id if frame_id is None else frame_id
        data = self.create_data()
        pin.framesForwardKinematics(self.pin_model, data, np.asarray(q_rad, dtype=float))
        return np.array(data.oMf[fid].translation)

    def ball_state(
        self, q_rad: np.ndarray, dq_rad_s: np.ndarray, data: pin.Data | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ball-frame position [m], linear velocity [m/s] and pocket normal, all in the base frame.

        ``data`` is a workspace of this model (:meth:`create_data`) to compute in, reused by a
        caller that asks often (a fresh one costs about 25 us); default: a fresh one. The
        results never alias it.
        """
        data = self.create_data() if data is None else data
        q = np.asarray(q_rad, dtype=float)
        dq = np.asarray(dq_rad_s, dtype=float)
        pin.forwardKinematics(self.pin_model, data, q, dq)
        pin.updateFramePlacements(self.pin_model, data)
        placement = data.oMf[self.ball_frame_id]
        velocity = pin.getFrameVelocity(
            self.pin_model, data, self.ball_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        normal = placement.rotation @ np.asarray(self.arm.pocket_normal_local)
        return np.array(placement.translation), np.array(velocity.linear), normal

    def gravity_torque(self, q_rad: np.ndarray, *, loaded: bool = False) -> np.ndarray:
        """Joint torques that hold ``q_rad`` still against gravity [N m]."""
        model = self.loaded_model() if loaded else self.pin_model
        return np.array(
            pin.computeGeneralizedGravity(model, model.createData(), np.asarray(q_rad, float))
        )


def _as_vector(values: object, size: int, what: str) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise StateError(f"{what} must be {size} numbers, got {values!r}") from exc
    if array.size != size:
        raise StateError(f"{what} must have {size} entries, got {array.size}")
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise StateError(f"{what}[{bad[0]}] is {array[bad[0]]}: every entry must be finite")
    return array


def _scale_vector(values: float | Sequence[float], size: int, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.size == 1:
        array = np.full(size, float(array[0]))
    if array.size != size:
        raise ModelError(f"{what} must be one number or {size}, got {array.size}")
    bad = np.flatnonzero(~(np.isfinite(array) & (array >= 0)))
    if bad.size:
        raise ModelError(f"{what}[{bad[0]}] = {array[bad[0]]} must be finite and >= 0")
    return array


def _limit_vector(
    values: float | Sequence[float],
    ceiling: np.ndarray,
    actuators: tuple[str | None, ...],
    joint_names: tuple[str, ...],
    what: str,
    unit: str,
) -> np.ndarray:
    """A per-joint limit in ``(0, ceiling]``; :class:`ModelError` naming the joint otherwise."""
    try:
        array = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{what} must be numbers, got {values!r}") from exc
    if array.size == 1:
        array = np.full(ceiling.size, float(array[0]))
    if array.size != ceiling.size:
        raise ModelError(f"{what}: {array.size} given, the arm has {ceiling.size} joints")
    for i, value in enumerate(array):
        source = actuators[i] or "the URDF"
        if not (np.isfinite(value) and value > 0):
            raise ModelError(f"{what}[{i}] ({joint_names[i]}) = {value} {unit} must be > 0")
        if value > ceiling[i] + 1e-12:
            raise ModelError(
                f"{what}[{i}] ({joint_names[i]}) = {value:g} {unit} exceeds the peak "
                f"{ceiling[i]:g} {unit} of {source}"
            )
    return array


def _armature(
    arm: ArmConfig, actuators: tuple[str | None, ...], joint_names: tuple[str, ...], path: Path
) -> np.ndarray:
    """Each joint's reflected rotor inertia [kg m^2]: ``arm``'s, else its actuator's."""
    if arm.armature_kgm2 is None:
        return np.array(
            [
                ACTUATOR_FIGURES[name].armature_kgm2 if name in ACTUATOR_FIGURES else 0.0
                for name in actuators
            ]
        )
    armature = np.asarray(arm.armature_kgm2, dtype=float).reshape(-1)
    if armature.size != len(joint_names):
        raise ModelError(
            f"armature_kgm2 has {armature.size} entries; {path} has {len(joint_names)} joints"
        )
    for i, name in enumerate(joint_names):
        if not (np.isfinite(armature[i]) and armature[i] >= 0):
            raise ModelError(
                f"armature_kgm2[{i}] ({name}) = {armature[i]} kg m^2 must be finite and >= 0"
            )
    return armature


def _actuators_from_urdf(path: Path, joint_names: tuple[str, ...]) -> tuple[str | None, ...]:
    """Read the AK80 model of each joint from the URDF's <transmission> reductions."""
    by_joint: dict[str, str | None] = {}
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"{path} is not valid XML: {exc}") from exc
    for transmission in root.iter("transmission"):
        joint = transmission.find("joint")
        reduction = transmission.find("actuator/mechanicalReduction")
        if joint is None or reduction is None or reduction.text is None:
            continue
        try:
            ratio = float(reduction.text)
        except ValueError:
            continue
        by_joint[joint.get("name", "")] = _ACTUATOR_BY_REDUCTION.get(ratio)
    return tuple(by_joint.get(name) for name in joint_names)


def load_model(
    urdf_path: str | Path | None = None,
    *,
    arm: ArmConfig = DEFAULT_ARM,
    ball_frame: str | None = None,
    fingertip_frame: str | None = None,
    locked_joints: tuple[str, ...] = (),
) -> RobotModel:
    """Load a URDF into a :class:`RobotModel`.

    Args:
        urdf_path: The URDF (default: the agile arm, :data:`~throwopt.robot.config.DEFAULT_URDF`,
            shipped in the package; a checkout's ``robot/urdf/agile_arm.urdf`` links to it).
        arm: Figures the URDF does not carry.
        ball_frame, fingertip_frame: Override ``arm``'s frame names (for other robots, e.g.
            ``"tool0"`` on a UR5).
        locked_joints: Joints to lock at their neutral position (e.g. a gripper's fingers).

    Raises:
        ModelError: the file does not exist or cannot be parsed, a named frame or joint is missing.
    """
    path = Path(DEFAULT_URDF if urdf_path is None else urdf_path)
    if not path.is_file():
        raise ModelError(f"URDF not found: {path} (give an existing .urdf file)")
    try:
        pin_model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"cannot parse URDF {path}: {exc}") from exc
    if locked_joints:
        ids = []
        for name in locked_joints:
            if not pin_model.existJointName(name):
                raise ModelError(f"joint {name!r} to lock is not in {path}")
            ids.append(pin_model.getJointId(name))
        pin_model = pin.buildReducedModel(pin_model, ids, pin.neutral(pin_model))
    if pin_model.nq != pin_model.nv:
        raise ModelError(
            f"{path}: nq={pin_model.nq} != nv={pin_model.nv}; only revolute/prismatic joints are supported"
        )
    ball_name = ball_frame or arm.ball_frame
    tip_name = fingertip_frame or arm.fingertip_frame
    for name in (ball_name, tip_name):
        if not pin_model.existFrame(name):
            raise ModelError(f"{path} has no frame {name!r}; the planner needs it")
    joint_names = tuple(pin_model.names[1:])
    velocity = np.array(pin_model.velocityLimit, dtype=float)
    effort = np.array(pin_model.effortLimit, dtype=float)
    for i, name in enumerate(joint_names):
        if not (np.isfinite(velocity[i]) and velocity[i] > 0):
            raise ModelError(f"{path}: joint {name} has no positive velocity limit")
        if not (np.isfinite(effort[i]) and effort[i] > 0):
            raise ModelError(f"{path}: joint {name} has no positive effort limit")
    actuators = _actuators_from_urdf(path, joint_names)
    pin_model.armature = _armature(arm, actuators, joint_names, path)
    model = RobotModel(
        urdf_path=path.resolve(),
        pin_model=pin_model,
        joint_names=joint_names,
        min_q_rad=readonly(pin_model.lowerPositionLimit),
        max_q_rad=readonly(pin_model.upperPositionLimit),
        max_dq_rad_s=readonly(velocity),
        max_tau_nm=readonly(effort),
        actuators=actuators,
        ball_frame_id=int(pin_model.getFrameId(ball_name)),
        fingertip_frame_id=int(pin_model.getFrameId(tip_name)),
        arm=arm,
    )
    logger.debug(
        "loaded %s: %d joints, armature %s kg m^2", path, model.nq, model.armature_kgm2.tolist()
    )
    return model


def example_robot_urdf(robot: str) -> Path:
    """Path of a URDF shipped by the ``example-robot-data`` package.

    ``robot`` is ``"ur5"``, ``"panda"`` or a path relative to its ``robots`` folder.
    """
    import importlib.util

    known = {
        "ur5": "ur_description/urdf/ur5_robot.urdf",
        "panda": "panda_description/urdf/panda.urdf",
        "z1": "z1_description/urdf/z1.urdf",
    }
    relative = known.get(robot, robot)
    spec = importlib.util.find_spec("example_robot_data")
    roots: list[Path] = []
    import sys

    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if candidate.is_dir():
            roots.append(candidate)
    if spec is not None and spec.origin is not None:
        roots.append(Path(spec.origin).parent / "robots")
    for root in roots:
        path = root / relative
        if path.is_file():
            return path
    raise ModelError(
        f"example-robot-data has no {relative!r} (looked in {[str(r) for r in roots]})"
    )
