"""What a viewer draws of the arm and a throw, as numbers (no drawing library here).

* :class:`ArmGeometry`: the URDF's ``<visual>`` shapes (cylinders, boxes, spheres, capsules,
  meshes), each placed in the base frame by Pinocchio's forward kinematics at a joint position;
  :func:`chain_points` the arm as a chain of points (each joint's origin, the fingertip, the
  ball); :func:`frame_path` a frame's path over a joint trajectory;
* :class:`PlannedPath`: one plan as drawn: its frames' ball path and its planned flight
  (:func:`ballistic_flight`, from the planned release);
* :class:`SceneTrack`: one run on one clock (the teleop client's ticks): the joint position
  executed and commanded, alpha, the mode, the operator's arm from the mocap, the plans, the
  ball's measured flight when there is one; :meth:`SceneTrack.frame_at` gives the
  :class:`SceneFrame` to draw at an instant.

Base frame: the URDF's (origin at the shoulder centre, x forward, y left, z up) [m]. The mocap's
recording frame has the same axes, with its origin at the operator's throwing shoulder; the
operator is drawn with their shoulder at ``operator_offset_m`` (default 0.8 m to the robot's
left), beside the arm rather than inside it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from throwopt.arrays import readonly
from throwopt.errors import ModelError
from throwopt.operator.recording import Recording
from throwopt.robot.config import GRAVITY_MPS2
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "DEFAULT_OPERATOR_OFFSET_M",
    "DEFAULT_TRAIL_S",
    "ArmGeometry",
    "PlannedPath",
    "SceneFrame",
    "SceneTrack",
    "Shape",
    "ballistic_flight",
    "chain_points",
    "executed_plan",
    "frame_path",
]

#: Where the operator's throwing shoulder is drawn, base frame [m]: beside the arm, to its left.
DEFAULT_OPERATOR_OFFSET_M = (0.0, 0.8, 0.0)
#: How much of the executed path is drawn behind the current instant [s].
DEFAULT_TRAIL_S = 1.5
#: The RGB colour of a shape whose URDF names no material.
_DEFAULT_COLOUR = (150, 150, 160)


@dataclass(frozen=True, slots=True)
class Shape:
    """One ``<visual>`` shape of the URDF, in its own frame.

    Attributes:
        name: Pinocchio's name of the geometry object (``<link>_<index>``).
        kind: ``"cylinder"`` and ``"capsule"`` (axis along the shape's z), ``"box"``,
            ``"sphere"``, ``"mesh"``.
        size_m: cylinder and capsule: (radius, length); box: (x, y, z) side lengths; sphere:
            (radius,); mesh: its scale per axis [m per mesh unit].
        colour_rgb: The URDF material's colour, 0..255.
        mesh_path: The mesh file (``kind == "mesh"``), else ``""``.
        is_ball: Whether it hangs on the ball frame (the held ball: a viewer draws the ball
            where it is instead, in the head or in flight).
    """

    name: str
    kind: str
    size_m: tuple[float, ...]
    colour_rgb: tuple[int, int, int]
    mesh_path: str = ""
    is_ball: bool = False


def _shape(obj: pin.GeometryObject, ball_frame_id: int) -> Shape | None:
    geometry = obj.geometry
    kind = type(geometry).__name__.lower()
    colour = tuple(int(round(255 * float(c))) for c in np.clip(obj.meshColor[:3], 0.0, 1.0))
    if not bool(getattr(obj, "overrideMaterial", True)):
        colour = _DEFAULT_COLOUR
    rgb = (colour[0], colour[1], colour[2])
    if int(obj.parentFrame) == ball_frame_id:
        if kind != "sphere":
            return None
        return Shape(obj.name, "sphere", (float(geometry.radius),), rgb, is_ball=True)
    if kind in ("cylinder", "capsule"):
        size: tuple[float, ...] = (float(geometry.radius), 2.0 * float(geometry.halfLength))
        return Shape(obj.name, kind, size, rgb)
    if kind == "box":
        return Shape(obj.name, "box", tuple(2.0 * float(s) for s in geometry.halfSide), rgb)
    if kind == "sphere":
        return Shape(obj.name, "sphere", (float(geometry.radius),), rgb)
    if obj.meshPath:
        scale = tuple(float(s) for s in obj.meshScale)
        return Shape(obj.name, "mesh", scale, rgb, str(obj.meshPath))
    logger.warning("visual %s: a %s is not drawn", obj.name, kind)
    return None


class ArmGeometry:
    """The arm's visual shapes and where they are at a joint position.

    Built once per model (the shapes of the URDF's ``<visual>`` elements); :meth:`placements`
    makes its own Pinocchio data, so one geometry serves any thread.

    Raises:
        ModelError: the URDF's visuals cannot be read (a mesh file it names is missing...).
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        try:
            geometry = pin.buildGeomFromUrdf(
                model.pin_model,
                str(model.urdf_path),
                pin.GeometryType.VISUAL,
                package_dirs=[str(Path(model.urdf_path).parent)],
            )
        except (RuntimeError, ValueError, OSError) as exc:
            raise ModelError(f"{model.urdf_path}: its visuals cannot be read ({exc})") from exc
        kept: list[int] = []
        shapes: list[Shape] = []
        for index, obj in enumerate(geometry.geometryObjects):
            shape = _shape(obj, model.ball_frame_id)
            if shape is not None:
                kept.append(index)
                shapes.append(shape)
        self._geometry = geometry
        self._kept = tuple(kept)
        #: the shapes drawn, in the order of :meth:`placements`
        self.shapes: tuple[Shape, ...] = tuple(shapes)

    def placements(self, q_rad: np.ndarray) -> np.ndarray:
        """Each shape's pose in the base frame at ``q_rad`` [rad], (S, 4, 4) homogeneous."""
        q = _joint_vector(self.model, q_rad)
        data = self.model.create_data()
        geometry_data = self._geometry.createData()
        pin.forwardKinematics(self.model.pin_model, data, q)
        pin.updateGeometryPlacements(self.model.pin_model, data, self._geometry, geometry_data)
        if not self._kept:
            return np.zeros((0, 4, 4))
        return np.stack([geometry_data.oMg[i].homogeneous for i in self._kept])


def _joint_vector(model: RobotModel, q_rad: np.ndarray) -> np.ndarray:
    q = np.asarray(q_rad, dtype=float).reshape(-1)
    if q.size != model.nq or not np.all(np.isfinite(q)):
        raise ValueError(f"q_rad needs {model.nq} finite joint positions [rad], got {q.tolist()}")
    return q


def chain_points(model: RobotModel, q_rad: np.ndarray) -> np.ndarray:
    """The arm at ``q_rad`` [rad] as a chain of points in the base frame [m]: the base, each
    joint's origin (URDF order), the fingertip and the ball, (n + 3, 3)."""
    q = _joint_vector(model, q_rad)
    data = model.create_data()
    pin.framesForwardKinematics(model.pin_model, data, q)
    points = [np.zeros(3)]
    points += [np.array(data.oMi[j].translation) for j in range(1, model.pin_model.njoints)]
    points.append(np.array(data.oMf[model.fingertip_frame_id].translation))
    points.append(np.array(data.oMf[model.ball_frame_id].translation))
    return np.vstack(points)


def frame_path(model: RobotModel, q_rows: np.ndarray, frame_id: int | None = None) -> np.ndarray:
    """A frame's position (default: the ball's) at each row of ``q_rows`` [rad], (K, 3) in the
    base frame [m]; a row with a non-finite joint position gives a NaN point."""
    rows = np.asarray(q_rows, dtype=float).reshape(-1, model.nq)
    fid = model.ball_frame_id if frame_id is None else int(frame_id)
    data = model.create_data()
    out = np.full((rows.shape[0], 3), math.nan)
    for k, q in enumerate(rows):
        if np.all(np.isfinite(q)):
            pin.framesForwardKinematics(model.pin_model, data, q)
            out[k] = data.oMf[fid].translation
    return out


def ballistic_flight(
    position_m: np.ndarray,
    velocity_mps: np.ndarray,
    *,
    floor_z_m: float,
    step_s: float = 0.01,
    max_duration_s: float = 3.0,
) -> np.ndarray:
    """A ball's flight without drag from ``position_m`` at ``velocity_mps`` (base frame) down
    to the floor plane ``z = floor_z_m`` [m], sampled every ``step_s`` [s]; (F, 3) [m], the
    last point on the floor (empty if the start is not above it or not finite)."""
    p0 = np.asarray(position_m, dtype=float).reshape(3)
    v0 = np.asarray(velocity_mps, dtype=float).reshape(3)
    if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(v0))) or p0[2] <= floor_z_m:
        return np.zeros((0, 3))
    # z(t) = z0 + vz t - g t^2 / 2 reaches the floor at the positive root
    g = GRAVITY_MPS2
    t_floor = (v0[2] + math.sqrt(v0[2] ** 2 + 2.0 * g * (p0[2] - floor_z_m))) / g
    t_end = min(t_floor, max_duration_s)
    t = np.append(np.arange(0.0, t_end, step_s), t_end)
    gravity = np.array([0.0, 0.0, -g])
    return p0 + np.outer(t, v0) + 0.5 * np.outer(t**2, gravity)


@dataclass(frozen=True, slots=True)
class PlannedPath:
    """One plan as drawn.

    Attributes:
        shown_from_s: From when it is the run's plan, on the track's clock [s] (its reply).
        status: The plan's status (``ok``...).
        ball_m: The ball frame along the plan's frames (their position setpoints), (P, 3) [m].
        release_index: The plan's first frame after the release.
        flight_m: The planned flight from the planned release to the floor, (F, 3) [m]
            (empty without a release).
    """

    shown_from_s: float
    status: str
    ball_m: np.ndarray = field(repr=False)
    release_index: int
    flight_m: np.ndarray = field(repr=False)

    @classmethod
    def from_frames(
        cls,
        model: RobotModel,
        shown_from_s: float,
        status: str,
        frames_q_rad: np.ndarray,
        release_index: int,
        release_position_m: np.ndarray | None,
        release_velocity_mps: np.ndarray | None,
    ) -> PlannedPath:
        """From a plan's frames (their ``q_rad``) and its release (base frame, [m], [m/s])."""
        flight = np.zeros((0, 3))
        if release_position_m is not None and release_velocity_mps is not None:
            flight = ballistic_flight(
                release_position_m,
                release_velocity_mps,
                floor_z_m=-model.arm.shoulder_height_m,
            )
        return cls(
            float(shown_from_s),
            status,
            readonly(frame_path(model, frames_q_rad)),
            int(release_index),
            readonly(flight),
        )


def executed_plan(
    model: RobotModel,
    t_s: np.ndarray,
    q_auto_rad: np.ndarray,
    phase: Sequence[str],
) -> PlannedPath | None:
    """The plan a run executed, from its ticks: the blend's automatic input on the ticks whose
    phase is not ``manual`` (the plan's setpoints while it ran), shown from the first of them;
    None when no plan ran."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    q = np.asarray(q_auto_rad, dtype=float).reshape(t.size, model.nq)
    running = np.array([p != "manual" for p in phase], dtype=bool)
    if running.size != t.size or not np.any(running):
        return None
    rows = q[running]
    return PlannedPath.from_frames(
        model, float(t[running][0]), "executed", rows, rows.shape[0], None, None
    )


@dataclass(frozen=True, slots=True)
class SceneFrame:
    """What is drawn at one instant (base frame, [m]).

    Attributes:
        t_s: The instant [s].
        index: The tick shown (the last at or before ``t_s``).
        q_rad: The arm's joint position [rad].
        placements: Each :class:`ArmGeometry` shape's pose, (S, 4, 4).
        alpha: Blend weight of the automatic command (NaN: none).
        mode: The client's mode.
        operator_m: The operator's shoulder, elbow and hand, offset beside the arm, (3, 3)
            (NaN rows where occluded; all NaN before the first frame).
        trail_m, trail_alpha: The executed ball path of the last ``trail_s`` and alpha along
            it, (T, 3) and (T,).
        plan: The plan of that instant, or None.
        ball_m: Where the ball is: in the head, or on its measured flight after the release.
    """

    t_s: float
    index: int
    q_rad: np.ndarray = field(repr=False)
    placements: np.ndarray = field(repr=False)
    alpha: float
    mode: str
    operator_m: np.ndarray = field(repr=False)
    trail_m: np.ndarray = field(repr=False)
    trail_alpha: np.ndarray = field(repr=False)
    plan: PlannedPath | None
    ball_m: np.ndarray = field(repr=False)


@dataclass(frozen=True, slots=True)
class SceneTrack:
    """One run on one clock, as the viewer plays it.

    Attributes:
        t_s: Tick times [s], increasing, (K,).
        q_rad: The joint position executed per tick (measured where the motors answered, else
            the command) [rad], (K, n).
        q_cmd_rad: The joint command per tick [rad], (K, n) (NaN: none sent).
        alpha: Blend weight per tick, (K,) (NaN: none).
        mode: The client's mode per tick.
        ball_m: The ball frame along ``q_rad``, (K, 3) [m] (the executed path).
        operator_t_s: Mocap frame times on the ticks' clock [s], (M,).
        operator_m: The operator's shoulder, elbow and hand per frame in the recording frame
            (origin at their shoulder), (M, 3, 3) [m].
        operator_offset_m: Where the operator's shoulder is drawn (base frame) [m].
        plans: The plans, by ``shown_from_s``.
        flight_t_s, flight_m: The ball's measured flight (track clock [s], base frame [m]),
            empty when none was measured; the ball is drawn on it from its first sample.
    """

    t_s: np.ndarray = field(repr=False)
    q_rad: np.ndarray = field(repr=False)
    q_cmd_rad: np.ndarray = field(repr=False)
    alpha: np.ndarray = field(repr=False)
    mode: tuple[str, ...]
    ball_m: np.ndarray = field(repr=False)
    operator_t_s: np.ndarray = field(repr=False)
    operator_m: np.ndarray = field(repr=False)
    operator_offset_m: tuple[float, float, float] = DEFAULT_OPERATOR_OFFSET_M
    plans: tuple[PlannedPath, ...] = ()
    flight_t_s: np.ndarray = field(default_factory=lambda: readonly(np.zeros(0)), repr=False)
    flight_m: np.ndarray = field(default_factory=lambda: readonly(np.zeros((0, 3))), repr=False)

    @classmethod
    def build(
        cls,
        model: RobotModel,
        t_s: Sequence[float] | np.ndarray,
        q_cmd_rad: np.ndarray,
        *,
        measured_q_rad: np.ndarray | None = None,
        alpha: Sequence[float] | np.ndarray | None = None,
        mode: Sequence[str] | None = None,
        operator: Recording | None = None,
        operator_clock_offset_s: float = 0.0,
        operator_offset_m: Sequence[float] = DEFAULT_OPERATOR_OFFSET_M,
        plans: Sequence[PlannedPath] = (),
        flight_t_s: np.ndarray | None = None,
        flight_m: np.ndarray | None = None,
    ) -> SceneTrack:
        """A track from per-tick rows. The executed position is ``measured_q_rad`` where a row
        is finite, else the command; ``operator`` (a mocap recording) is put on the ticks'
        clock by adding ``operator_clock_offset_s`` to its times.

        Raises:
            ValueError: no tick, times not increasing, or rows of the wrong shape.
        """
        t = np.asarray(t_s, dtype=float).reshape(-1)
        count = t.size
        if count == 0:
            raise ValueError("a scene track needs at least one tick")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
            raise ValueError("tick times must be finite and increasing")
        n = model.nq
        q_cmd = np.asarray(q_cmd_rad, dtype=float).reshape(count, n)
        executed = q_cmd.copy()
        if measured_q_rad is not None:
            measured = np.asarray(measured_q_rad, dtype=float).reshape(count, n)
            good = np.all(np.isfinite(measured), axis=1)
            executed[good] = measured[good]
        executed = _hold_last(executed)
        a = np.full(count, math.nan) if alpha is None else np.asarray(alpha, float).reshape(-1)
        if a.size != count:
            raise ValueError(f"{a.size} alpha values for {count} ticks")
        modes = ("",) * count if mode is None else tuple(str(m) for m in mode)
        if len(modes) != count:
            raise ValueError(f"{len(modes)} modes for {count} ticks")
        if operator is not None and len(operator) > 0:
            op_t = np.asarray(operator.t_s, dtype=float) + float(operator_clock_offset_s)
            op_m = np.stack([operator.shoulder_m, operator.elbow_m, operator.hand_m], axis=1)
        else:
            op_t, op_m = np.zeros(0), np.zeros((0, 3, 3))
        offset = tuple(float(v) for v in operator_offset_m)
        if len(offset) != 3:
            raise ValueError(f"operator_offset_m needs 3 numbers, got {len(offset)}")
        ft = np.zeros(0) if flight_t_s is None else np.asarray(flight_t_s, float).reshape(-1)
        fm = np.zeros((0, 3)) if flight_m is None else np.asarray(flight_m, float).reshape(-1, 3)
        if ft.size != fm.shape[0]:
            raise ValueError(f"{ft.size} flight times for {fm.shape[0]} flight points")
        return cls(
            t_s=readonly(t),
            q_rad=readonly(executed),
            q_cmd_rad=readonly(q_cmd),
            alpha=readonly(a),
            mode=modes,
            ball_m=readonly(frame_path(model, executed)),
            operator_t_s=readonly(op_t),
            operator_m=readonly(op_m),
            operator_offset_m=(offset[0], offset[1], offset[2]),
            plans=tuple(sorted(plans, key=lambda p: p.shown_from_s)),
            flight_t_s=readonly(ft),
            flight_m=readonly(fm),
        )

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def index_at(self, t_s: float) -> int:
        """The last tick at or before ``t_s`` (the first before the track starts)."""
        return max(int(np.searchsorted(self.t_s, t_s, side="right")) - 1, 0)

    def plan_at(self, t_s: float) -> PlannedPath | None:
        """The last plan shown at or before ``t_s``, or None."""
        shown = [p for p in self.plans if p.shown_from_s <= t_s]
        return shown[-1] if shown else None

    def operator_at(self, t_s: float) -> np.ndarray:
        """The operator's shoulder, elbow and hand at ``t_s``, drawn beside the arm, (3, 3) [m]:
        the last frame at or before it (all NaN before the first)."""
        k = int(np.searchsorted(self.operator_t_s, t_s, side="right")) - 1
        if k < 0:
            return np.full((3, 3), math.nan)
        return self.operator_m[k] + np.asarray(self.operator_offset_m)

    def frame_at(
        self, geometry: ArmGeometry, t_s: float, *, trail_s: float = DEFAULT_TRAIL_S
    ) -> SceneFrame:
        """What to draw at ``t_s`` [s] (the last tick at or before it)."""
        k = self.index_at(t_s)
        q = np.array(self.q_rad[k])
        start = int(np.searchsorted(self.t_s, self.t_s[k] - trail_s, side="left"))
        ball = np.array(geometry.model.frame_position(q))
        if self.flight_t_s.size and t_s >= self.flight_t_s[0]:
            j = int(np.searchsorted(self.flight_t_s, t_s, side="right")) - 1
            ball = np.array(self.flight_m[j])
        return SceneFrame(
            t_s=float(t_s),
            index=k,
            q_rad=readonly(q),
            placements=readonly(geometry.placements(q)),
            alpha=float(self.alpha[k]),
            mode=self.mode[k],
            operator_m=readonly(self.operator_at(t_s)),
            trail_m=readonly(np.array(self.ball_m[start : k + 1])),
            trail_alpha=readonly(np.array(self.alpha[start : k + 1])),
            plan=self.plan_at(t_s),
            ball_m=readonly(ball),
        )


def _hold_last(rows: np.ndarray) -> np.ndarray:
    """Rows with a non-finite entry replaced by the last finite row before them (the first
    finite row for those before it); all-NaN input is returned as is."""
    good = np.all(np.isfinite(rows), axis=1)
    if not np.any(good):
        return rows
    index = np.where(good, np.arange(rows.shape[0]), -1)
    index = np.maximum.accumulate(index)
    index[index < 0] = int(np.argmax(good))
    return rows[index]
