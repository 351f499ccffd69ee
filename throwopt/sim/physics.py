"""The arm, its four motors and the ball in the lacrosse head, integrated in time.

:class:`ArmSimulator` is the robot that the simulated AK80s (and everything above them) drive:

- **Motors.** Each joint runs the firmware law ``tau = kp (p* - q) + kd (v* - dq) + tau_ff``,
  saturated at the joint's peak torque (``RobotModel.max_tau_nm``). A command is held until the
  next one (:meth:`ArmSimulator.set_command`), exactly like a CAN frame held by the firmware.
- **Arm.** Pinocchio's forward dynamics (``pin.aba``) of the URDF model *without* the ball; the ball
  is a separate body whose contact force acts back on the forearm (``fext``), so the arm feels the
  ball's mass exactly while it is held and not at all after it has left.
- **Hard stops** beyond the URDF limits: a stiff, damped, one-sided spring per joint. Contacts are
  counted (:attr:`ArmSimulator.stop_contacts`) and logged.
- **Joint friction** (viscous and Coulomb), named parameters, default 0 so that plans made on the
  nominal model execute exactly.
- **Ball.** A point mass (``ArmConfig.ball_mass_kg``) in the lacrosse head ("head v3"), a
  deep net bag far wider at its opening than the ball. Let ``d = p_ball - p_pocket`` be the
  ball's offset from the pocket point (the URDF ``ball`` frame), ``n`` the pocket normal (ball
  frame +x, the way out) and ``s = d . n``. While the ball lies on the net, the net holds it
  back along ``-n`` with at most ``F_hold`` (:attr:`PocketContact.retention_weights`, default 2
  ball weights; ``retention_force_n`` to give it in newtons). The ball is in one of three phases:

  - **pressed** (``s <= 0``): on the net. A stiff normal spring-damper pushes it out of the net
    (never pulls), on top of the constant pull ``F_hold``: the normal force is
    ``max(-k s - c s', 0) - F_hold``, so at rest the ball sits ``F_hold / k`` (~2 um) deep and
    the net can carry a pull of at most ``F_hold``. A stiff lateral spring-damper holds the
    lateral offset without bound (bilateral). Both are solved implicitly with the arm (below).
    No drag (the net carries the ball; the arm feels exactly the loaded model's ball).
  - **lifting** (``0 < s < rim_depth_m``, default 30 mm): off the net, inside the head. Nothing
    touches the ball (the opening is far wider than the ball, and the net's hold acts only on a
    ball lying on it): gravity and air drag only (the same drag as in flight, so from lift-off
    the ball moves exactly as a ball in flight). When ``s`` comes back to ``<= 0`` the ball is pressed again: the normal
    spring-damper (near critical damping) re-captures it with the pocket's velocity.
  - **free** for good once ``s >= rim_depth_m``, at the start of that step (:attr:`BallRelease.t_s`).
    The last lift-off before it (``s`` going from ``<= 0`` to ``> 0``, linearly interpolated
    within the step) is :attr:`BallRelease.separation_t_s`, with the pocket point's velocity and
    position then: the planner's release corresponds to lift-off. Then no contact of any kind:
    the ball flies under gravity and quadratic drag (:mod:`throwopt.sim.ball`) to the floor
    (``z = -shoulder_height_m``).

  So a short spell of braking along ``n`` (beyond ``F_hold / m`` ~ 20 m/s^2 plus gravity's
  inward part) lifts the ball a few millimetres and, if the head comes back, it falls back in; a
  sustained braking at ``a`` lifts it out after ``sqrt(2 rim / a)`` (~35 ms at 50 m/s^2), and the
  flight measured from the rim is the flight of a ball let go at lift-off (the planner's
  release). Lateral loads alone never lift it (they do not act along ``n``). Gravity alone keeps
  the ball in every pose where it pulls the ball out along ``n`` by less than ``F_hold``: with the
  default 2 weights, in any pose; a net weaker than the ball's weight loses it facing down. A ball that
  lifts while its weight is lateral (the head's opening vertical) falls inside the head and is
  snapped back onto the pocket point by the lateral spring when re-captured: a hard jolt if it
  fell far (the net has no memory of where in the bag the ball landed).

Integration: semi-implicit (symplectic) Euler at ``dt_s`` (default 0.5 ms): ``v+ = v + dt a``,
``q+ = q + dt v+``, one ``pin.aba`` per step. The joint-space forces that are linear in the state --
the motors' PD terms, the hard stops, viscous friction -- are taken *implicitly* (linearly
implicit Euler, as MuJoCo does for damping): the applied motor torque is the firmware law at the
end-of-step state ``(q+, v+)``, clipped at the peak. This keeps the firmware's full gain range
(kp up to 500 N m/rad, kd up to 5 N m s/rad) stable on joints with an inertia as small as the
shoulder yaw's 1e-3 kg m^2 (``kd dt / I = 2.5`` would blow up explicit Euler); the acceleration is
then ``(I + M^-1 D)^-1 a_aba`` with ``D = dt kd + dt^2 kp`` on the unsaturated joints. The
pressed net is linearly implicit the same way, coupled with the arm: its force is the
spring-damper at the end-of-step offset, ``f = f0 - dt (dt K + C) (a_ball - a_point)`` with ``a_point = J a + drift``
the forearm's acceleration at the ball (point Jacobian ``J``), and the arm's response
``a = a0 - W J^T (f - f0)``, ``W = (I + M^-1 D)^-1 M^-1``: one 3 x 3 solve per step. So the net
can be stiff (1e5 N/m, its modes near 1300 rad/s and higher with a light joint) and stable at
any step up to 1 ms, and the arm feels exactly the force the ball feels (Newton's third law
holds step by step). The normal push is one-sided: if the implicit solve would make it pull, the
step is solved again with the normal force at ``-F_hold`` (an active set, as for the torques). RK4 was not chosen: the contact and the stops are only C0 (one-sided) and
the implicit terms do not fit a multi-stage explicit scheme, so RK4 would cost four ``aba`` per
step for no gain in order there. The scheme is first order; the tests measure it against a
DOP853 reference (0.44 mrad after a 0.3 s swing at 0.5 ms, halving with the step), against energy
conservation of the free arm (error under 2 % of the kinetic energy over 0.5 s, halving with the
step) and a braking of the pocket along ``n`` against ``s = 1/2 a t^2``.
Cost: about 100 us per 0.5 ms step with the ball held, 30 us without (this machine).

Frames and units: the arm's base frame (origin at the shoulder centre, x forward, y left, z up),
SI units, URDF joint order.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from throwopt.errors import ThrowoptError
from throwopt.motors.command import MotorCommand
from throwopt.robot.model import RobotModel
from throwopt.sim.ball import BallDrag, Flight, fly

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "ArmSimulator",
    "BallRelease",
    "BallState",
    "HardStops",
    "PocketContact",
    "SimulationError",
    "SimulationRecord",
]


class SimulationError(ThrowoptError, ValueError):
    """A simulator input is invalid (bad command, joint index, duration...)."""


def _frozen(values: object) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class PocketContact:
    """The lacrosse head's hold on the ball while it is in the head (see the module docstring).

    Attributes:
        normal_stiffness_n_m: Spring of the net along the pocket normal while the ball is
            pressed (``s <= 0``; it only pushes) [N/m].
        normal_damping_n_s_m: Damper along the normal while pressed [N s/m] (critical is
            ``2 sqrt(k m)``, ~155 for the defaults; the net does not bounce).
        lateral_stiffness_n_m: Spring of the net on the lateral offset while pressed [N/m].
        lateral_damping_n_s_m: Damper on the lateral offset while pressed [N s/m].
        retention_force_n: ``F_hold`` [N]: the largest pull the net holds a ball lying on it
            with (a constant preload while pressed; nothing once the ball has lifted);
            ``None`` is ``retention_weights`` times the ball's weight.
        retention_weights: ``F_hold`` in ball weights when ``retention_force_n`` is ``None``
            (default 2: the ball stays in a pocket facing down, and a braking of the head along
            ``n`` beyond ~20 m/s^2 lifts it; the planner pulls away at 40 m/s^2 or more).
        rim_depth_m: Lift ``s`` along the normal at which the ball is out of the head for good
            [m] (default 30 mm, a deep pocket); must be > 0.
        recentre_time_s: Time constant [s] with which a re-captured ball settles back to the
            pocket point: at re-capture the lateral spring's rest point is where the ball landed
            on the net, and it relaxes to the pocket point with this time constant (no snap of
            the stiff lateral spring on a ball that fell centimetres inside the head); must be
            > 0.
    """

    normal_stiffness_n_m: float = 1.0e5
    normal_damping_n_s_m: float = 150.0
    lateral_stiffness_n_m: float = 1.0e5
    lateral_damping_n_s_m: float = 150.0
    retention_force_n: float | None = None
    retention_weights: float = 2.0
    rim_depth_m: float = 0.030
    recentre_time_s: float = 0.05

    def __post_init__(self) -> None:
        for name in (
            "normal_stiffness_n_m",
            "normal_damping_n_s_m",
            "lateral_stiffness_n_m",
            "lateral_damping_n_s_m",
            "retention_weights",
            "rim_depth_m",
            "recentre_time_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise SimulationError(f"PocketContact.{name}={value} must be finite and >= 0")
        for name in ("rim_depth_m", "recentre_time_s"):
            if getattr(self, name) <= 0.0:
                raise SimulationError(f"PocketContact.{name}={getattr(self, name)} must be > 0")
        force = self.retention_force_n
        if force is not None and not (math.isfinite(force) and force >= 0.0):
            raise SimulationError(
                f"PocketContact.retention_force_n={force} must be finite and >= 0 N (or None)"
            )

    def retention_force_for(self, ball_mass_kg: float, gravity_mps2: float) -> float:
        """``F_hold`` [N] for a ball of ``ball_mass_kg`` [kg] under ``gravity_mps2`` [m/s^2]."""
        if self.retention_force_n is not None:
            return float(self.retention_force_n)
        return float(self.retention_weights * ball_mass_kg * gravity_mps2)


@dataclass(frozen=True, slots=True)
class HardStops:
    """The mechanical stops beyond each joint's URDF limit.

    Attributes:
        stiffness_nm_rad: Spring of a stop per radian of penetration [N m/rad].
        damping_nm_s_rad: Damper of a stop while in contact [N m s/rad] (never pulls).
    """

    stiffness_nm_rad: float = 2000.0
    damping_nm_s_rad: float = 5.0


@dataclass(frozen=True, slots=True)
class BallRelease:
    """The ball's leaving the head, base frame.

    Attributes:
        t_s: Release time [s]: the start of the first step with the ball past the rim
            (``s >= rim_depth_m``), free for good from then on.
        position_m, velocity_mps: Ball state at that time [m], [m/s].
        q_rad, dq_rad_s: Arm state at that time [rad], [rad/s].
        separation_t_s: Lift-off [s]: the last time before ``t_s`` that ``s`` went from
            ``<= 0`` to ``> 0`` (interpolated within its step). The planner's release.
        separation_velocity_mps: The pocket point's velocity at lift-off [m/s] (the ball's, to
            within the net's compliance).
        separation_position_m: The pocket point at lift-off [m].
        cause: Always ``"rim"`` (kept for the earlier contract).
    """

    t_s: float
    position_m: np.ndarray = field(repr=False)
    velocity_mps: np.ndarray = field(repr=False)
    q_rad: np.ndarray = field(repr=False)
    dq_rad_s: np.ndarray = field(repr=False)
    separation_t_s: float = math.nan
    separation_velocity_mps: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    separation_position_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    cause: str = "rim"

    def __post_init__(self) -> None:
        for name in (
            "position_m",
            "velocity_mps",
            "q_rad",
            "dq_rad_s",
            "separation_velocity_mps",
            "separation_position_m",
        ):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def speed_mps(self) -> float:
        """Ball speed at release [m/s]."""
        return float(np.linalg.norm(self.velocity_mps))

    @property
    def separation_speed_mps(self) -> float:
        """The pocket point's speed at lift-off [m/s]."""
        return float(np.linalg.norm(self.separation_velocity_mps))


@dataclass(frozen=True, slots=True)
class BallState:
    """A snapshot of the ball.

    Attributes:
        t_s: Simulation time [s].
        position_m, velocity_mps: Ball centre and velocity, base frame [m], [m/s].
        is_held: Still in the head (pressed or lifting).
        has_landed: Reached the floor; it then lies still at ``landing_position_m``.
        contact_force_n: Force of the net on the ball during the last step, base frame [N].
        normal_offset_m: Offset ``s`` from the pocket centre along the pocket normal at the
            start of the last step [m] (``<= 0`` pressed, ``> 0`` lifting; ``nan`` once free).
        release: The release, once it happened.
        landing_t_s, landing_position_m: When and where it reached the floor, once it did.
        is_lifting: In the head but off the net (``0 < s < rim``) during the last step.
    """

    t_s: float
    position_m: np.ndarray = field(repr=False)
    velocity_mps: np.ndarray = field(repr=False)
    is_held: bool
    has_landed: bool
    contact_force_n: np.ndarray = field(repr=False)
    normal_offset_m: float
    release: BallRelease | None = None
    landing_t_s: float | None = None
    landing_position_m: np.ndarray | None = field(default=None, repr=False)
    is_lifting: bool = False

    def __post_init__(self) -> None:
        for name in ("position_m", "velocity_mps", "contact_force_n"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        if self.landing_position_m is not None:
            object.__setattr__(self, "landing_position_m", _frozen(self.landing_position_m))

    @property
    def is_free(self) -> bool:
        """The ball has left the head."""
        return not self.is_held


@dataclass(frozen=True, slots=True)
class SimulationRecord:
    """Every integration step since the simulator was made (``record=True``).

    Row ``k`` is the state at ``t_s[k]`` and what acted over the step ``[t_s[k], t_s[k] + dt]``:
    the acceleration used, the motor torque (the firmware law at the end of the step, clipped),
    the passive joint torque (stops and friction) and the ball's contact force. With them,
    ``rnea(q, dq, ddq) + J_ball^T contact_force = tau + tau_passive`` holds row by row.

    Attributes:
        t_s: (K,) [s]; q_rad, dq_rad_s, ddq_rad_s2, tau_nm, tau_passive_nm: (K, n);
        ball_position_m, ball_velocity_mps, contact_force_n: (K, 3), base frame ([m], [m/s], [N]);
        NaN when there is no ball.
    """

    t_s: np.ndarray
    q_rad: np.ndarray = field(repr=False)
    dq_rad_s: np.ndarray = field(repr=False)
    ddq_rad_s2: np.ndarray = field(repr=False)
    tau_nm: np.ndarray = field(repr=False)
    tau_passive_nm: np.ndarray = field(repr=False)
    ball_position_m: np.ndarray = field(repr=False)
    ball_velocity_mps: np.ndarray = field(repr=False)
    contact_force_n: np.ndarray = field(repr=False)


_RECORD_FIELDS = SimulationRecord.__dataclass_fields__.keys()

# The ball's phase in a step.
_FREE, _PRESSED, _LIFTING = 0, 1, 2


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs ~10 us of Python per call)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _per_joint(value: float | Sequence[float], nv: int, what: str) -> np.ndarray:
    array = np.broadcast_to(np.asarray(value, dtype=float), (nv,)).copy()
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise SimulationError(f"{what} must be finite and >= 0 per joint, got {value!r}")
    return array


class ArmSimulator:
    """The arm with its four motors and the ball, stepped at ``dt_s``.

    Args:
        model: The robot model (the ball's figures come from ``model.arm``).
        q0_rad: Start joint positions [rad], URDF order.
        dq0_rad_s: Start joint velocities [rad/s]; ``None`` is rest.
        dt_s: Integration step [s] (1 kHz or finer; default 0.5 ms).
        with_ball: Put the ball in the pocket at the start.
        contact: The head's hold on the ball.
        stops: The hard stops beyond the URDF limits.
        damping_nm_s_rad: Viscous joint friction [N m s/rad], scalar or per joint (default 0).
        friction_nm: Coulomb joint friction [N m], scalar or per joint (default 0); linear below
            ``friction_velocity_rad_s`` so that it can stop a joint without chattering.
        friction_velocity_rad_s: Width of that linear region [rad/s].
        drag: Air drag of the free ball; ``None`` is drag-free. Default: the arm's ball, Cd 0.5.
        t0_s: Time of the start [s].
        record: Keep every step for :meth:`record` (costs memory and a little time).

    The motors start with the zero command (no torque). Raises :class:`SimulationError` or
    :class:`throwopt.errors.StateError` on bad input.
    """

    def __init__(
        self,
        model: RobotModel,
        q0_rad: object,
        dq0_rad_s: object | None = None,
        *,
        dt_s: float = 5e-4,
        with_ball: bool = True,
        contact: PocketContact | None = None,
        stops: HardStops | None = None,
        damping_nm_s_rad: float | Sequence[float] = 0.0,
        friction_nm: float | Sequence[float] = 0.0,
        friction_velocity_rad_s: float = 0.05,
        drag: BallDrag | str | None = "default",
        t0_s: float = 0.0,
        record: bool = False,
    ) -> None:
        if not (math.isfinite(dt_s) and 0 < dt_s <= 1e-3):
            raise SimulationError(
                f"dt_s={dt_s} must be in (0, 0.001] s (physics at 1 kHz or finer)"
            )
        if not (math.isfinite(friction_velocity_rad_s) and friction_velocity_rad_s > 0):
            raise SimulationError(f"friction_velocity_rad_s={friction_velocity_rad_s} must be > 0")
        q, dq = model.check_state(q0_rad, dq0_rad_s, check_limits=False, what="start state")
        self._model = model
        self._pin = model.pin_model
        self._data = self._pin.createData()
        nv = model.nv
        self._nv = nv
        self._dt = float(dt_s)
        self._t0 = float(t0_s)
        self._steps = 0
        self._q = q.copy()
        self._v = dq.copy()
        self._a = np.zeros(nv)
        self._tau = np.zeros(nv)
        self._tau_passive = np.zeros(nv)
        self._peak = np.array(model.max_tau_nm, dtype=float)
        self._lower = np.array(model.min_q_rad, dtype=float)
        self._upper = np.array(model.max_q_rad, dtype=float)
        # Held commands.
        self._p_cmd = np.zeros(nv)
        self._v_cmd = np.zeros(nv)
        self._kp = np.zeros(nv)
        self._kd = np.zeros(nv)
        self._ff = np.zeros(nv)
        # Passive joint forces.
        self._stops = stops or HardStops()
        self._damping = _per_joint(damping_nm_s_rad, nv, "damping_nm_s_rad")
        self._friction = _per_joint(friction_nm, nv, "friction_nm")
        self._friction_slope = self._friction / friction_velocity_rad_s
        self._friction_velocity = float(friction_velocity_rad_s)
        self._in_stop = np.zeros(nv, dtype=bool)
        self._stop_contacts = np.zeros(nv, dtype=int)
        self._identity = np.eye(nv)
        self._upper_mask = np.triu(np.ones((nv, nv), dtype=bool))
        self._zeros = np.zeros(nv)
        self._zeros.setflags(write=False)
        self._has_friction = bool(self._damping.any() or self._friction.any())
        # Ball.
        arm = model.arm
        self._contact = contact or PocketContact()
        self._rim = float(self._contact.rim_depth_m)
        self._recentre_rate = 1.0 / float(self._contact.recentre_time_s)
        self._anchor_local = np.zeros(3)  # the lateral spring's rest point, forearm frame
        self._anchored = False
        self._ball_mass = float(arm.ball_mass_kg)
        if isinstance(drag, str) and drag != "default":
            raise SimulationError(f"drag={drag!r}: give a BallDrag, None or 'default'")
        resolved_drag = BallDrag.for_arm(arm) if isinstance(drag, str) else drag
        self._drag = resolved_drag
        self._drag_factor = 0.0 if resolved_drag is None else resolved_drag.factor_per_m
        self._floor_z = -float(arm.shoulder_height_m)
        self._gravity = np.array(self._pin.gravity.linear, dtype=float)
        self._retention = self._contact.retention_force_for(
            self._ball_mass, float(np.linalg.norm(self._gravity))
        )
        self._normal = np.zeros(3)
        self._eye3 = np.eye(3)
        self._no_force = np.zeros(3)
        self._no_force.setflags(write=False)
        self._point_jacobian = np.zeros((3, self._nv))
        self._point_drift = np.zeros(3)
        self._lever_local = np.zeros(3)
        self._contact_gain = np.zeros((3, 3))
        self._normal_local = np.asarray(arm.pocket_normal_local, dtype=float)
        self._ball_frame = model.ball_frame_id
        self._ball_joint = int(self._pin.frames[model.ball_frame_id].parentJoint)
        self._fext = pin.StdVec_Force()
        for _ in range(self._pin.njoints):
            self._fext.append(pin.Force.Zero())
        self._has_ball = False
        self._ball_p = np.full(3, np.nan)
        self._ball_v = np.full(3, np.nan)
        self._ball_f = np.zeros(3)
        self._ball_s = math.nan
        self._held = False
        self._phase = _FREE
        self._lateral_f = np.zeros(3)
        self._lateral_gain = 0.0
        self._normal_active = False
        self._point_acceleration = np.zeros(3)
        self._separation: tuple[float, np.ndarray, np.ndarray] | None = None
        self._landed = False
        self._release: BallRelease | None = None
        self._landing_t: float | None = None
        self._landing_p: np.ndarray | None = None
        self._record: dict[str, list[np.ndarray | float]] | None = (
            {name: [] for name in _RECORD_FIELDS} if record else None
        )
        if with_ball:
            self.load_ball()

    # ------------------------------------------------------------------ read-only state
    @property
    def model(self) -> RobotModel:
        return self._model

    @property
    def dt_s(self) -> float:
        """Integration step [s]."""
        return self._dt

    @property
    def t_s(self) -> float:
        """Simulation time [s]."""
        return self._t0 + self._steps * self._dt

    @property
    def q_rad(self) -> np.ndarray:
        """Joint positions [rad] (a copy)."""
        return self._q.copy()

    @property
    def dq_rad_s(self) -> np.ndarray:
        """Joint velocities [rad/s] (a copy)."""
        return self._v.copy()

    @property
    def ddq_rad_s2(self) -> np.ndarray:
        """Joint accelerations of the last step [rad/s^2] (a copy)."""
        return self._a.copy()

    @property
    def tau_nm(self) -> np.ndarray:
        """Motor torque applied over the last step [N m]: the firmware law, clipped at the peak."""
        return self._tau.copy()

    @property
    def tau_passive_nm(self) -> np.ndarray:
        """Stop and friction torque of the last step [N m]."""
        return self._tau_passive.copy()

    @property
    def stop_contacts(self) -> tuple[int, ...]:
        """How many times each joint has hit a hard stop."""
        return tuple(int(c) for c in self._stop_contacts)

    @property
    def commands(self) -> tuple[MotorCommand, ...]:
        """The commands the motors hold now."""
        return tuple(
            MotorCommand(
                p_rad=float(self._p_cmd[i]),
                v_rad_s=float(self._v_cmd[i]),
                kp=float(self._kp[i]),
                kd=float(self._kd[i]),
                tau_ff_nm=float(self._ff[i]),
            )
            for i in range(self._nv)
        )

    @property
    def ball(self) -> BallState | None:
        """The ball's state, or ``None`` if there is no ball."""
        if not self._has_ball:
            return None
        return BallState(
            t_s=self.t_s,
            position_m=self._ball_p,
            velocity_mps=self._ball_v,
            is_held=self._held,
            has_landed=self._landed,
            contact_force_n=self._ball_f,
            normal_offset_m=self._ball_s if self._held else math.nan,
            release=self._release,
            landing_t_s=self._landing_t,
            landing_position_m=self._landing_p,
            is_lifting=self._held and self._phase == _LIFTING,
        )

    @property
    def contact(self) -> PocketContact:
        """The net's parameters."""
        return self._contact

    @property
    def retention_force_n(self) -> float:
        """``F_hold``: the largest tension the net pulls the ball back with [N]."""
        return self._retention

    @property
    def floor_z_m(self) -> float:
        """Floor height in the base frame [m]."""
        return self._floor_z

    # ------------------------------------------------------------------ inputs
    def set_command(self, joint_index: int, command: MotorCommand) -> None:
        """Give one motor a new command, held until the next one.

        Raises:
            SimulationError: an index outside ``0..n-1``, a non-finite field, a negative gain.
        """
        if not (isinstance(joint_index, int | np.integer) and 0 <= joint_index < self._nv):
            raise SimulationError(
                f"joint_index={joint_index!r} must be an int in 0..{self._nv - 1}"
            )
        values = (command.p_rad, command.v_rad_s, command.kp, command.kd, command.tau_ff_nm)
        if not all(math.isfinite(v) for v in values):
            raise SimulationError(f"joint {joint_index}: command {command} has a non-finite field")
        if command.kp < 0 or command.kd < 0:
            raise SimulationError(
                f"joint {joint_index}: gains kp={command.kp}, kd={command.kd} must be >= 0"
            )
        i = int(joint_index)
        self._p_cmd[i] = command.p_rad
        self._v_cmd[i] = command.v_rad_s
        self._kp[i] = command.kp
        self._kd[i] = command.kd
        self._ff[i] = command.tau_ff_nm

    def set_commands(self, commands: Sequence[MotorCommand]) -> None:
        """Give every motor a new command (one per joint, URDF order)."""
        if len(commands) != self._nv:
            raise SimulationError(f"set_commands needs {self._nv} commands, got {len(commands)}")
        for i, command in enumerate(commands):
            self.set_command(i, command)

    def load_ball(self) -> None:
        """Put a (new) ball at rest in the pocket, moving with the head."""
        position, velocity = self._pocket_point_state()
        self._has_ball = True
        self._ball_p = position
        self._ball_v = velocity
        self._ball_f = np.zeros(3)
        self._ball_s = 0.0
        self._held = True
        self._phase = _PRESSED
        self._anchored = False
        self._separation = None
        self._landed = False
        self._release = None
        self._landing_t = None
        self._landing_p = None

    def _pocket_point_state(self) -> tuple[np.ndarray, np.ndarray]:
        pin.forwardKinematics(self._pin, self._data, self._q, self._v)
        placement = pin.updateFramePlacement(self._pin, self._data, self._ball_frame)
        velocity = pin.getFrameVelocity(
            self._pin, self._data, self._ball_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.array(placement.translation), np.array(velocity.linear)

    # ------------------------------------------------------------------ time
    def advance(self, duration_s: float) -> None:
        """Integrate for ``duration_s`` [s] with the commands held, rounded to whole steps."""
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise SimulationError(f"duration_s={duration_s} must be finite and >= 0 [s]")
        target = round((self.t_s + duration_s - self._t0) / self._dt)
        for _ in range(max(0, target - self._steps)):
            self._step()

    def ball_flight(self, *, dt_s: float = 1e-3) -> Flight | None:
        """The ball's flight from its release to the floor (gravity and drag), or ``None`` if it
        has not been released. Independent of how far the simulation has run."""
        if self._release is None:
            return None
        return fly(
            self._release.position_m,
            self._release.velocity_mps,
            floor_z_m=self._floor_z,
            drag=self._drag,
            gravity_mps2=float(-self._gravity[2]),
            dt_s=dt_s,
            t0_s=self._release.t_s,
        )

    def record(self) -> SimulationRecord:
        """Every step so far (needs ``record=True``)."""
        if self._record is None:
            raise SimulationError("make the simulator with record=True to keep its steps")
        nv = self._nv
        arrays = {}
        for name, rows in self._record.items():
            width = 1 if name == "t_s" else (3 if name.startswith(("ball", "contact")) else nv)
            array = np.array(rows, dtype=float).reshape(len(rows), width)
            arrays[name] = _frozen(array[:, 0] if name == "t_s" else array)
        return SimulationRecord(**arrays)

    # ------------------------------------------------------------------ one step
    def _ball_contact(self) -> int:
        """The head at the start of the step: the ball's phase (``_FREE`` if it is past the
        rim: it is then released and nothing is applied), the net's explicit force on the ball
        (``self._ball_f``; pressed: at the end-of-step offset), the point Jacobian and drift
        acceleration of the forearm at the ball and the implicit coefficients (pressed)."""
        model, data = self._pin, self._data
        pin.forwardKinematics(model, data, self._q, self._v, self._zeros)
        frame = pin.updateFramePlacement(model, data, self._ball_frame)
        normal = frame.rotation @ self._normal_local
        offset = self._ball_p - frame.translation
        s = float(offset @ normal)
        previous_s = self._ball_s
        self._ball_s = s
        self._normal = normal
        if s >= self._rim:
            self._free_ball("rim")
            return _FREE
        joint = self._ball_joint
        placement = data.oMi[joint]
        rotation = placement.rotation
        lever_local = rotation.T @ (self._ball_p - placement.translation)
        self._lever_local = lever_local
        twist = data.v[joint]
        omega_local = twist.angular
        if s > 0.0:
            if previous_s <= 0.0:
                self._note_lift_off(s, previous_s, frame.translation, rotation, placement, twist)
            # Lifting: off the net, nothing touches the ball (the arm feels nothing either).
            self._ball_f = np.zeros(3)
            self._set_reaction(self._ball_f)
            return _LIFTING
        point_velocity_local = twist.linear + _cross(omega_local, lever_local)
        drift = data.a[joint]  # the acceleration at a = 0 (velocity product terms only)
        drift_local = (
            drift.linear
            + _cross(drift.angular, lever_local)
            + _cross(omega_local, point_velocity_local)
        )
        jacobian = pin.computeJointJacobian(model, data, self._q, joint)
        linear, angular = jacobian[:3], jacobian[3:]
        skew = np.array(
            [
                [0.0, -lever_local[2], lever_local[1]],
                [lever_local[2], 0.0, -lever_local[0]],
                [-lever_local[1], lever_local[0], 0.0],
            ]
        )
        self._point_jacobian = rotation @ (linear - skew @ angular)
        self._point_drift = rotation @ drift_local
        relative = self._ball_v - rotation @ point_velocity_local
        s_dot = float(relative @ normal)
        contact = self._contact
        dt = self._dt
        # Linearly implicit Euler, as for the motors' PD: the force at the end-of-step offset
        # d + dt d' (explicit part) plus (dt k + c) dt (relative acceleration) (implicit part).
        push = (
            -contact.normal_stiffness_n_m * (s + dt * s_dot) - contact.normal_damping_n_s_m * s_dot
        )
        lateral_offset = offset - s * normal
        lateral_velocity = relative - s_dot * normal
        if self._phase == _LIFTING:  # re-captured: the rest point is where the ball landed
            self._anchor_local = rotation.T @ lateral_offset
            self._anchored = True
        if self._anchored:
            anchor = rotation @ self._anchor_local
            anchor = anchor - float(anchor @ normal) * normal
            # The rest point slides back to the pocket point, and the damper acts about its motion.
            lateral_offset = lateral_offset - anchor
            lateral_velocity = lateral_velocity + self._recentre_rate * anchor
            self._anchor_local *= math.exp(-dt * self._recentre_rate)
            if float(self._anchor_local @ self._anchor_local) < 1e-18:  # under 1 nm: settled
                self._anchored = False
        self._lateral_f = (
            -contact.lateral_stiffness_n_m * (lateral_offset + dt * lateral_velocity)
            - contact.lateral_damping_n_s_m * lateral_velocity
        )
        self._lateral_gain = dt * contact.lateral_stiffness_n_m + contact.lateral_damping_n_s_m
        self._set_pressed_force(push, active=push > 0.0)
        return _PRESSED

    def _set_pressed_force(self, push: float, *, active: bool) -> None:
        """The pressed net's explicit force and implicit gain: the push ``push`` [N] (taken
        implicitly) if ``active``, else none; always the pull ``F_hold`` and the lateral hold."""
        normal = self._normal
        outer = np.outer(normal, normal)
        self._normal_active = active
        along = (push if active else 0.0) - self._retention
        self._ball_f = along * normal + self._lateral_f
        gain = self._lateral_gain * (self._eye3 - outer)
        if active:
            contact = self._contact
            gain = (
                gain
                + (self._dt * contact.normal_stiffness_n_m + contact.normal_damping_n_s_m) * outer
            )
        self._contact_gain = self._dt * gain
        self._set_reaction(self._ball_f)

    def _note_lift_off(
        self,
        s: float,
        previous_s: float,
        pocket: np.ndarray,
        rotation: np.ndarray,
        placement: pin.SE3,
        twist: pin.Motion,
    ) -> None:
        """Record a lift-off (``s`` went from ``previous_s <= 0`` to ``s > 0`` over the last
        step): its time interpolated in that step, the pocket point's position and velocity
        then (from this step's start, less the last step's acceleration over the fraction)."""
        fraction = -previous_s / (s - previous_s) if s > previous_s else 1.0
        back_s = (1.0 - fraction) * self._dt
        lever = rotation.T @ (pocket - placement.translation)
        velocity = rotation @ (twist.linear + _cross(twist.angular, lever))
        velocity = velocity - back_s * self._point_acceleration
        position = pocket - back_s * velocity
        self._separation = (self.t_s - back_s, position, velocity)
        logger.debug("ball lifted off the net at t=%.4f s", self.t_s - back_s)

    def _set_reaction(self, force: np.ndarray) -> None:
        """The ball's reaction ``-force`` [N, base frame] on the forearm, at the ball."""
        rotation = self._data.oMi[self._ball_joint].rotation
        linear_local = rotation.T @ (-force)
        self._fext[self._ball_joint] = pin.Force(
            linear_local, _cross(self._lever_local, linear_local)
        )

    def _joint_acceleration(
        self, law: np.ndarray, passive: np.ndarray, passive_gain: np.ndarray, phase: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The step's joint acceleration, motor torque and net force on the ball (implicit PD
        and pressed net, peak-torque active set)."""
        dt = self._dt
        q, v = self._q, self._v
        motor_gain = dt * self._kd + dt * dt * self._kp
        saturated = np.zeros(self._nv, dtype=bool)
        saturated_torque = np.zeros(self._nv)
        fext = self._fext if phase != _FREE else None
        held = phase == _PRESSED
        force = self._ball_f if phase == _LIFTING else self._no_force
        minv: np.ndarray | None = None
        # Active set on the peak torque: clip the joints whose law exceeds it, solve again.
        for _ in range(self._nv + 1):
            gain = passive_gain + np.where(saturated, 0.0, motor_gain)
            explicit = np.where(saturated, saturated_torque, law) + passive
            if fext is None:
                a = pin.aba(self._pin, self._data, q, v, explicit)
            else:
                a = pin.aba(self._pin, self._data, q, v, explicit, fext)
            has_gain = bool(gain.any())
            if (has_gain or held) and minv is None:
                minv = pin.computeMinverse(self._pin, self._data, q)
                minv = np.where(self._upper_mask, minv, minv.T)  # pin fills the upper half
            mobility = minv
            if has_gain and minv is not None:
                inverse = np.linalg.inv(self._identity + minv * gain)
                a = inverse @ a
                mobility = inverse @ minv
            if held and mobility is not None:
                # The net's implicit part: df = -H (a_ball - a_point) with the arm's response
                # a = a0 - W J^T df, W = (I + M^-1 G)^-1 M^-1 (mobility), solved for df (3 x 3).
                jacobian = self._point_jacobian
                jw = jacobian @ mobility
                gain3 = self._contact_gain
                relative = (
                    self._gravity
                    + self._ball_f / self._ball_mass
                    - (jacobian @ a + self._point_drift)
                )
                compliance = self._eye3 / self._ball_mass + jw @ jacobian.T
                df = -np.linalg.solve(self._eye3 + gain3 @ compliance, gain3 @ relative)
                a = a - jw.T @ df
                force = self._ball_f + df
            motor = np.where(saturated, saturated_torque, law - motor_gain * a)
            over = ~saturated & (np.abs(motor) > self._peak)
            if not over.any():
                break
            saturated_torque = np.where(over, np.sign(motor) * self._peak, saturated_torque)
            saturated |= over
        return a, motor, force

    def _step(self) -> None:
        dt = self._dt
        q, v = self._q, self._v
        phase = self._ball_contact() if self._has_ball and self._held else _FREE
        self._phase = phase
        # Passive joint torques: their value at a = 0 and the coefficient of -a (implicit part).
        passive = self._zeros
        passive_gain = self._zeros
        if self._has_friction:
            slow = np.abs(v) < self._friction_velocity
            passive = -self._damping * v - np.where(
                slow, self._friction_slope * v, self._friction * np.sign(v)
            )
            passive_gain = dt * self._damping + np.where(slow, dt * self._friction_slope, 0.0)
        above = q - self._upper
        below = q - self._lower
        if (above > 0).any() or (below < 0).any() or self._in_stop.any():
            stops = self._stops
            penetration = np.where(above > 0, above, np.minimum(below, 0.0))
            stop_torque = -stops.stiffness_nm_rad * penetration - stops.damping_nm_s_rad * v
            # A stop pushes, never pulls: no contact while its damper would hold the joint in.
            in_stop = ((above > 0) & (stop_torque <= 0)) | ((below < 0) & (stop_torque >= 0))
            self._note_stops(in_stop)
            passive = passive + np.where(
                in_stop, stop_torque - dt * stops.stiffness_nm_rad * v, 0.0
            )
            passive_gain = passive_gain + np.where(
                in_stop, dt * stops.damping_nm_s_rad + dt * dt * stops.stiffness_nm_rad, 0.0
            )
        # Motors: the firmware law at the end-of-step state, linear in a.
        law = self._kp * (self._p_cmd - q - dt * v) + self._kd * (self._v_cmd - v) + self._ff
        a, motor, force = self._joint_acceleration(law, passive, passive_gain, phase)
        if (
            phase == _PRESSED
            and self._normal_active
            and float(force @ self._normal) < -self._retention
        ):
            # The implicit push came out as a pull: the push is off for this step (active set).
            self._set_pressed_force(0.0, active=False)
            a, motor, force = self._joint_acceleration(law, passive, passive_gain, phase)
        held = phase != _FREE
        if held:
            self._ball_f = force  # what the ball and the arm felt over the step
        if phase == _PRESSED:
            self._point_acceleration = self._point_jacobian @ a + self._point_drift
        tau_passive = passive - (passive_gain * a)
        if self._record is not None:
            self._append_record(a, motor, tau_passive, held)
        self._a = a
        self._tau = motor
        self._tau_passive = tau_passive
        self._v = v + dt * a
        self._q = q + dt * self._v
        if self._has_ball and not self._landed:
            self._step_ball(phase)
        self._steps += 1

    def _step_ball(self, phase: int) -> None:
        dt = self._dt
        velocity = self._ball_v
        held = phase != _FREE
        acceleration = self._gravity + self._ball_f / self._ball_mass if held else self._gravity
        if phase != _PRESSED and self._drag_factor:
            speed = math.sqrt(float(velocity @ velocity))
            acceleration = acceleration - self._drag_factor * speed * velocity
        new_velocity = velocity + dt * acceleration
        new_position = self._ball_p + dt * new_velocity
        if not held and new_position[2] <= self._floor_z:
            fraction = (self._ball_p[2] - self._floor_z) / max(
                self._ball_p[2] - new_position[2], 1e-300
            )
            landing = self._ball_p + fraction * (new_position - self._ball_p)
            landing[2] = self._floor_z
            self._landed = True
            self._landing_t = float(self.t_s + fraction * dt)
            self._landing_p = landing
            self._ball_p = landing.copy()
            self._ball_v = np.zeros(3)
            logger.info("ball landed at t=%.4f s, (%.3f, %.3f) m", self._landing_t, *landing[:2])
            return
        self._ball_v = new_velocity
        self._ball_p = new_position

    def _free_ball(self, cause: str) -> None:
        self._held = False
        self._phase = _FREE
        self._ball_f = np.zeros(3)
        if self._separation is None:  # out in one step from pressed: lift-off is now
            position, velocity = self._pocket_point_state()
            self._separation = (self.t_s, position, velocity)
        separation_t, separation_p, separation_v = self._separation
        self._release = BallRelease(
            t_s=self.t_s,
            position_m=self._ball_p,
            velocity_mps=self._ball_v,
            q_rad=self._q,
            dq_rad_s=self._v,
            separation_t_s=separation_t,
            separation_velocity_mps=separation_v,
            separation_position_m=separation_p,
            cause=cause,
        )
        self._fext[self._ball_joint] = pin.Force.Zero()
        logger.info(
            "ball released (%s) at t=%.4f s, speed %.3f m/s (lift-off at t=%.4f s, %.3f m/s)",
            cause,
            self._release.t_s,
            self._release.speed_mps,
            separation_t,
            self._release.separation_speed_mps,
        )

    def _note_stops(self, in_stop: np.ndarray) -> None:
        new = in_stop & ~self._in_stop
        for i in np.flatnonzero(new):
            self._stop_contacts[i] += 1
            logger.info(
                "joint %d (%s) hit its stop at t=%.4f s: q=%.4f rad, limits [%.4f, %.4f] rad",
                i,
                self._model.joint_names[i],
                self.t_s,
                self._q[i],
                self._lower[i],
                self._upper[i],
            )
        self._in_stop = in_stop.copy()

    def _append_record(
        self, a: np.ndarray, motor: np.ndarray, tau_passive: np.ndarray, held: bool
    ) -> None:
        row = self._record
        if row is None:
            return
        row["t_s"].append(self.t_s)
        row["q_rad"].append(self._q.copy())
        row["dq_rad_s"].append(self._v.copy())
        row["ddq_rad_s2"].append(a.copy())
        row["tau_nm"].append(motor.copy())
        row["tau_passive_nm"].append(tau_passive.copy())
        row["ball_position_m"].append(self._ball_p.copy())
        row["ball_velocity_mps"].append(self._ball_v.copy())
        row["contact_force_n"].append(self._ball_f.copy() if held else np.zeros(3))
