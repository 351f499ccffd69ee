"""The lacrosse head ("head v3") and the ball in it: the net's hold, lift-off, release, landing.

The ball is a point mass (``ArmConfig.ball_mass_kg``) in a deep net bag far wider at its opening
than the ball. Let ``d = p_ball - p_pocket`` be the ball's offset from the pocket point (the URDF
``ball`` frame), ``n`` the pocket normal (ball frame +x, the way out) and ``s = d . n``. While
the ball lies on the net, the net holds it back along ``-n`` with at most ``F_hold``
(:attr:`PocketContact.retention_weights`, default 2 ball weights; ``retention_force_n`` to give
it in newtons). The ball is in one of three phases:

- **pressed** (``s <= 0``): on the net. A stiff normal spring-damper pushes it out of the net
  (never pulls), on top of the constant pull ``F_hold``: the normal force is
  ``max(-k s - c s', 0) - F_hold``, so at rest the ball sits ``F_hold / k`` (~2 um) deep and the
  net can carry a pull of at most ``F_hold``. A stiff lateral spring-damper holds the lateral
  offset without bound (bilateral). Both are solved implicitly with the arm
  (:mod:`throwopt.sim.physics`). No drag (the net carries the ball; the arm feels exactly the
  loaded model's ball).
- **lifting** (``0 < s < rim_depth_m``, default 30 mm): off the net, inside the head. Nothing
  touches the ball (the opening is far wider than the ball, and the net's hold acts only on a
  ball lying on it): gravity and air drag only (the same drag as in flight, so from lift-off the
  ball moves exactly as a ball in flight). When ``s`` comes back to ``<= 0`` the ball is pressed
  again: the normal spring-damper (near critical damping) re-captures it with the pocket's
  velocity.
- **free** for good once ``s >= rim_depth_m``, at the start of that step (:attr:`BallRelease.t_s`).
  The last lift-off before it (``s`` going from ``<= 0`` to ``> 0``, linearly interpolated within
  the step) is :attr:`BallRelease.separation_t_s`, with the pocket point's velocity and position
  then: the planner's release corresponds to lift-off. Then no contact of any kind: the ball
  flies under gravity and quadratic drag (:mod:`throwopt.sim.ball`) to the floor
  (``z = -shoulder_height_m``).

So a short spell of braking along ``n`` (beyond ``F_hold / m`` ~ 20 m/s^2 plus gravity's inward
part) lifts the ball a few millimetres and, if the head comes back, it falls back in; a sustained
braking at ``a`` lifts it out after ``sqrt(2 rim / a)`` (~35 ms at 50 m/s^2), and the flight
measured from the rim is the flight of a ball let go at lift-off (the planner's release). Lateral
loads alone never lift it (they do not act along ``n``). Gravity alone keeps the ball in every
pose where it pulls the ball out along ``n`` by less than ``F_hold``: with the default 2 weights,
in any pose; a net weaker than the ball's weight loses it facing down. A ball that lifts while its
weight is lateral (the head's opening vertical) falls inside the head and is snapped back onto the
pocket point by the lateral spring when re-captured: a hard jolt if it fell far (the net has no
memory of where in the bag the ball landed).

:class:`LacrosseHead` is the ball's side of a step of :class:`throwopt.sim.physics.ArmSimulator`.
Frames and units: the arm's base frame (origin at the shoulder centre, x forward, y left, z up), SI.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, fields

import numpy as np
import pinocchio as pin

from throwopt.arrays import readonly
from throwopt.errors import SimulationError
from throwopt.robot.model import RobotModel
from throwopt.sim.ball import BallDrag, Flight, fly

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["BallRelease", "BallState", "LacrosseHead", "PocketContact"]

#: The ball's phase in a step: no ball or out of the head, on the net, off the net in the head.
FREE, PRESSED, LIFTING = 0, 1, 2


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs ~10 us of Python per call)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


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
        for name in (f.name for f in fields(self) if f.name != "retention_force_n"):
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
        cause: Always ``"rim"``: the ball left over the rim.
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
            object.__setattr__(self, name, readonly(getattr(self, name)))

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
            object.__setattr__(self, name, readonly(getattr(self, name)))
        if self.landing_position_m is not None:
            object.__setattr__(self, "landing_position_m", readonly(self.landing_position_m))

    @property
    def is_free(self) -> bool:
        """The ball has left the head."""
        return not self.is_held


class LacrosseHead:
    """The ball in the lacrosse head of one arm, stepped with it (see the module docstring).

    Args:
        model: The robot model (the ball's mass, the floor and the pocket frame come from it).
        data: The arm's Pinocchio data, shared with the arm's integrator (scratch).
        dt_s: Integration step [s].
        contact: The head's hold on the ball.
        drag: Air drag of the ball once off the net; ``None`` is drag-free.

    Starts without a ball (:meth:`load`). The arm reads (never writes) ``has_ball``, ``is_held``,
    ``has_landed``, ``release``, ``position_m`` and ``velocity_mps`` (the ball's, base frame [m],
    [m/s]), ``force_n`` (the net's on the ball over the step [N]) and ``fext`` (its reaction on
    the arm's joints, Pinocchio's external forces).
    """

    def __init__(
        self,
        model: RobotModel,
        data: pin.Data,
        *,
        dt_s: float,
        contact: PocketContact,
        drag: BallDrag | None,
    ) -> None:
        arm = model.arm
        self._pin = model.pin_model
        self._data = data
        self._dt = float(dt_s)
        self._zeros = np.zeros(model.nv)
        self._zeros.setflags(write=False)
        self._contact = contact
        self._rim = float(contact.rim_depth_m)
        self._recentre_rate = 1.0 / float(contact.recentre_time_s)
        self._anchor_local = np.zeros(3)  # the lateral spring's rest point, forearm frame
        self._anchored = False
        self._ball_mass = float(arm.ball_mass_kg)
        self._drag = drag
        self._drag_factor = 0.0 if drag is None else drag.factor_per_m
        self._floor_z = -float(arm.shoulder_height_m)
        self._gravity = np.array(self._pin.gravity.linear, dtype=float)
        self._retention = contact.retention_force_for(
            self._ball_mass, float(np.linalg.norm(self._gravity))
        )
        self._normal = np.zeros(3)
        self._eye3 = np.eye(3)
        self._point_jacobian = np.zeros((3, model.nv))
        self._point_drift = np.zeros(3)
        self._lever_local = np.zeros(3)
        self._contact_gain = np.zeros((3, 3))
        self._normal_local = np.asarray(arm.pocket_normal_local, dtype=float)
        self._ball_frame = model.ball_frame_id
        self._ball_joint = int(self._pin.frames[model.ball_frame_id].parentJoint)
        self.fext = pin.StdVec_Force()
        for _ in range(self._pin.njoints):
            self.fext.append(pin.Force.Zero())
        self.has_ball = False
        self.position_m = np.full(3, np.nan)
        self.velocity_mps = np.full(3, np.nan)
        self.force_n = np.zeros(3)
        self._ball_s = math.nan
        self.is_held = False
        self.has_landed = False
        self._phase = FREE
        self._lateral_f = np.zeros(3)
        self._lateral_gain = 0.0
        self._normal_active = False
        self._point_acceleration = np.zeros(3)
        self._separation: tuple[float, np.ndarray, np.ndarray] | None = None
        self.release: BallRelease | None = None
        self._landing_t: float | None = None
        self._landing_p: np.ndarray | None = None

    # ------------------------------------------------------------------ read-only state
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

    def state(self, t_s: float) -> BallState | None:
        """The ball's state at the simulation time ``t_s`` [s], or ``None`` without a ball."""
        if not self.has_ball:
            return None
        return BallState(
            t_s=t_s,
            position_m=self.position_m,
            velocity_mps=self.velocity_mps,
            is_held=self.is_held,
            has_landed=self.has_landed,
            contact_force_n=self.force_n,
            normal_offset_m=self._ball_s if self.is_held else math.nan,
            release=self.release,
            landing_t_s=self._landing_t,
            landing_position_m=self._landing_p,
            is_lifting=self.is_held and self._phase == LIFTING,
        )

    def flight(self, *, dt_s: float = 1e-3) -> Flight | None:
        """The ball's flight from its release to the floor (gravity and drag), sampled every
        ``dt_s`` [s], or ``None`` if it has not been released."""
        if self.release is None:
            return None
        return fly(
            self.release.position_m,
            self.release.velocity_mps,
            floor_z_m=self._floor_z,
            drag=self._drag,
            gravity_mps2=float(-self._gravity[2]),
            dt_s=dt_s,
            t0_s=self.release.t_s,
        )

    # ------------------------------------------------------------------ inputs
    def load(self, q: np.ndarray, v: np.ndarray) -> None:
        """Put a (new) ball at rest in the pocket of the arm at ``(q, v)``, moving with it."""
        position, velocity = self._pocket_point_state(q, v)
        self.has_ball = True
        self.position_m = position
        self.velocity_mps = velocity
        self.force_n = np.zeros(3)
        self._ball_s = 0.0
        self.is_held = True
        self._phase = PRESSED
        self._anchored = False
        self._separation = None
        self.has_landed = False
        self.release = None
        self._landing_t = None
        self._landing_p = None

    def _pocket_point_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pin.forwardKinematics(self._pin, self._data, q, v)
        placement = pin.updateFramePlacement(self._pin, self._data, self._ball_frame)
        velocity = pin.getFrameVelocity(
            self._pin, self._data, self._ball_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.array(placement.translation), np.array(velocity.linear)

    # ------------------------------------------------------------------ one step
    def begin_step(self, q: np.ndarray, v: np.ndarray, t_s: float) -> int:
        """The ball's phase over the step from the arm's state ``(q, v)`` at ``t_s`` [s]:
        ``FREE`` without a held ball (released here if it is past the rim), else ``PRESSED`` or
        ``LIFTING`` with the net's explicit force (:attr:`force_n`; pressed: at the end-of-step
        offset), the forearm's point Jacobian and drift acceleration at the ball and the
        implicit coefficients (pressed)."""
        phase = self._contact_phase(q, v, t_s) if self.has_ball and self.is_held else FREE
        self._phase = phase
        return phase

    def _contact_phase(self, q: np.ndarray, v: np.ndarray, t_s: float) -> int:
        model, data = self._pin, self._data
        pin.forwardKinematics(model, data, q, v, self._zeros)
        frame = pin.updateFramePlacement(model, data, self._ball_frame)
        normal = frame.rotation @ self._normal_local
        offset = self.position_m - frame.translation
        s = float(offset @ normal)
        previous_s = self._ball_s
        self._ball_s = s
        self._normal = normal
        if s >= self._rim:
            self._free(q, v, t_s)
            return FREE
        joint = self._ball_joint
        placement = data.oMi[joint]
        rotation = placement.rotation
        lever_local = rotation.T @ (self.position_m - placement.translation)
        self._lever_local = lever_local
        twist = data.v[joint]
        omega_local = twist.angular
        if s > 0.0:
            if previous_s <= 0.0:
                self._note_lift_off(
                    s, previous_s, t_s, frame.translation, rotation, placement, twist
                )
            # Lifting: off the net, nothing touches the ball (the arm feels nothing either).
            self.force_n = np.zeros(3)
            self._set_reaction(self.force_n)
            return LIFTING
        point_velocity_local = twist.linear + _cross(omega_local, lever_local)
        drift = data.a[joint]  # the acceleration at a = 0 (velocity product terms only)
        drift_local = (
            drift.linear
            + _cross(drift.angular, lever_local)
            + _cross(omega_local, point_velocity_local)
        )
        jacobian = pin.computeJointJacobian(model, data, q, joint)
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
        relative = self.velocity_mps - rotation @ point_velocity_local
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
        if self._phase == LIFTING:  # re-captured: the rest point is where the ball landed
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
        return PRESSED

    def _set_pressed_force(self, push: float, *, active: bool) -> None:
        """The pressed net's explicit force and implicit gain: the push ``push`` [N] (taken
        implicitly) if ``active``, else none; always the pull ``F_hold`` and the lateral hold."""
        normal = self._normal
        outer = np.outer(normal, normal)
        self._normal_active = active
        along = (push if active else 0.0) - self._retention
        self.force_n = along * normal + self._lateral_f
        gain = self._lateral_gain * (self._eye3 - outer)
        if active:
            contact = self._contact
            gain = (
                gain
                + (self._dt * contact.normal_stiffness_n_m + contact.normal_damping_n_s_m) * outer
            )
        self._contact_gain = self._dt * gain
        self._set_reaction(self.force_n)

    def respond(self, a: np.ndarray, mobility: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pressed net's implicit part solved with the arm: from the arm's acceleration ``a``
        [rad/s^2] without it and its mobility ``W = (I + M^-1 G)^-1 M^-1``, the arm's acceleration
        and the net's force [N]: ``df = -H (a_ball - a_point)``, ``a = a0 - W J^T df`` (3 x 3)."""
        jacobian = self._point_jacobian
        jw = jacobian @ mobility
        gain3 = self._contact_gain
        relative = (
            self._gravity + self.force_n / self._ball_mass - (jacobian @ a + self._point_drift)
        )
        compliance = self._eye3 / self._ball_mass + jw @ jacobian.T
        df = -np.linalg.solve(self._eye3 + gain3 @ compliance, gain3 @ relative)
        return a - jw.T @ df, self.force_n + df

    def pushes_off(self, force: np.ndarray) -> bool:
        """Whether the implicit push came out as a pull (the net's ``force`` [N] along the
        normal beyond ``-F_hold``): :meth:`release_push` and solve the step again."""
        return self._normal_active and float(force @ self._normal) < -self._retention

    def release_push(self) -> None:
        """Take the normal push off for this step (an active set, as for the torques)."""
        self._set_pressed_force(0.0, active=False)

    def end_step(self, phase: int, a: np.ndarray, force: np.ndarray) -> None:
        """Keep what the ball and the arm felt over the step: the net's ``force`` [N] and the
        pocket point's acceleration under the arm's ``a`` [rad/s^2] (pressed)."""
        if phase != FREE:
            self.force_n = force
        if phase == PRESSED:
            self._point_acceleration = self._point_jacobian @ a + self._point_drift

    def advance(self, phase: int, t_s: float) -> None:
        """The ball's semi-implicit Euler step from ``t_s`` [s] under gravity, the net's force
        (held) and drag (off the net), landing on the floor once free."""
        if not self.has_ball or self.has_landed:
            return
        dt = self._dt
        velocity = self.velocity_mps
        held = phase != FREE
        acceleration = self._gravity + self.force_n / self._ball_mass if held else self._gravity
        if phase != PRESSED and self._drag_factor:
            speed = math.sqrt(float(velocity @ velocity))
            acceleration = acceleration - self._drag_factor * speed * velocity
        new_velocity = velocity + dt * acceleration
        new_position = self.position_m + dt * new_velocity
        if not held and new_position[2] <= self._floor_z:
            fraction = (self.position_m[2] - self._floor_z) / max(
                self.position_m[2] - new_position[2], 1e-300
            )
            landing = self.position_m + fraction * (new_position - self.position_m)
            landing[2] = self._floor_z
            self.has_landed = True
            self._landing_t = float(t_s + fraction * dt)
            self._landing_p = landing
            self.position_m = landing.copy()
            self.velocity_mps = np.zeros(3)
            logger.info("ball landed at t=%.4f s, (%.3f, %.3f) m", self._landing_t, *landing[:2])
            return
        self.velocity_mps = new_velocity
        self.position_m = new_position

    def _note_lift_off(
        self,
        s: float,
        previous_s: float,
        t_s: float,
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
        self._separation = (t_s - back_s, position, velocity)
        logger.debug("ball lifted off the net at t=%.4f s", t_s - back_s)

    def _set_reaction(self, force: np.ndarray) -> None:
        """The ball's reaction ``-force`` [N, base frame] on the forearm, at the ball."""
        rotation = self._data.oMi[self._ball_joint].rotation
        linear_local = rotation.T @ (-force)
        self.fext[self._ball_joint] = pin.Force(
            linear_local, _cross(self._lever_local, linear_local)
        )

    def _free(self, q: np.ndarray, v: np.ndarray, t_s: float) -> None:
        self.is_held = False
        self._phase = FREE
        self.force_n = np.zeros(3)
        if self._separation is None:  # out in one step from pressed: lift-off is now
            position, velocity = self._pocket_point_state(q, v)
            self._separation = (t_s, position, velocity)
        separation_t, separation_p, separation_v = self._separation
        self.release = BallRelease(
            t_s=t_s,
            position_m=self.position_m,
            velocity_mps=self.velocity_mps,
            q_rad=q,
            dq_rad_s=v,
            separation_t_s=separation_t,
            separation_velocity_mps=separation_v,
            separation_position_m=separation_p,
            cause="rim",
        )
        self.fext[self._ball_joint] = pin.Force.Zero()
        logger.info(
            "ball released (rim) at t=%.4f s, speed %.3f m/s (lift-off at t=%.4f s, %.3f m/s)",
            self.release.t_s,
            self.release.speed_mps,
            separation_t,
            self.release.separation_speed_mps,
        )
