"""The arm, its four motors and the ball in the lacrosse head, integrated in time.

:class:`ArmSimulator` is the robot that the simulated AK80s (and everything above them) drive:

- **Motors** (:class:`throwopt.sim.joints.FirmwareLaw`). Each joint runs the firmware law
  ``tau = kp (p* - q) + kd (v* - dq) + tau_ff``, saturated at the joint's peak torque
  (``RobotModel.max_tau_nm``). A command is held until the next one
  (:meth:`ArmSimulator.set_command`), exactly like a CAN frame held by the firmware.
- **Arm.** Pinocchio's forward dynamics (``pin.aba``) of the URDF model *without* the ball, with
  the motors' reflected rotor inertia (``model.pin_model.armature``, which ``aba`` and
  ``computeMinverse`` count); the ball is a separate body whose contact force acts back on the
  forearm (``fext``), so the arm feels the ball's mass exactly while it is held and not at all
  after it has left. An arm that differs from the planner's model is simulated by giving the
  simulator :meth:`~throwopt.robot.model.RobotModel.perturbed` of it.
- **Hard stops and joint friction** (:class:`throwopt.sim.joints.PassiveJoints`): a stiff,
  damped, one-sided spring per joint beyond the URDF limits (contacts counted in
  :attr:`ArmSimulator.stop_contacts` and logged); viscous and Coulomb friction, default 0 so that
  plans made on the nominal model execute exactly.
- **Ball** (:class:`throwopt.sim.head.LacrosseHead`): pressed on the net, lifting inside the
  head, or free for good past the rim, then flying under gravity and drag to the floor.

Integration: semi-implicit (symplectic) Euler at ``dt_s`` (default 0.5 ms): ``v+ = v + dt a``,
``q+ = q + dt v+``, one ``pin.aba`` per step. The joint-space forces that are linear in the state --
the motors' PD terms, the hard stops, viscous friction -- are taken *implicitly* (linearly
implicit Euler, as MuJoCo does for damping): the applied motor torque is the firmware law at the
end-of-step state ``(q+, v+)``, clipped at the peak. This keeps the firmware's full gain range
(kp up to 500 N m/rad, kd up to 5 N m s/rad) stable on joints with an inertia as small as the
shoulder yaw's 1e-3 kg m^2 of link (elbow straight, rotor not counted) (``kd dt / I = 2.5`` would blow up explicit Euler); the acceleration is
then ``(I + M^-1 D)^-1 a_aba`` with ``D = dt kd + dt^2 kp`` on the unsaturated joints. The
pressed net is linearly implicit the same way, coupled with the arm: its force is the
spring-damper at the end-of-step offset, ``f = f0 - dt (dt K + C) (a_ball - a_point)`` with
``a_point = J a + drift`` the forearm's acceleration at the ball (point Jacobian ``J``), and the
arm's response ``a = a0 - W J^T (f - f0)``, ``W = (I + M^-1 D)^-1 M^-1``: one 3 x 3 solve per
step. So the net can be stiff (1e5 N/m, its modes near 1300 rad/s and higher with a light joint)
and stable at any step up to 1 ms, and the arm feels exactly the force the ball feels (Newton's
third law holds step by step). The normal push is one-sided: if the implicit solve would make it
pull, the step is solved again with the normal force at ``-F_hold`` (an active set, as for the
torques). RK4 was not chosen: the contact and the stops are only C0 (one-sided) and the implicit
terms do not fit a multi-stage explicit scheme, so RK4 would cost four ``aba`` per step for no
gain in order there. The scheme is first order; the tests measure it against a DOP853 reference
(0.44 mrad after a 0.3 s swing at 0.5 ms, halving with the step), against energy conservation of
the free arm (error under 2 % of the kinetic energy over 0.5 s, halving with the step) and a
braking of the pocket along ``n`` against ``s = 1/2 a t^2``.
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

from throwopt.errors import SimulationError
from throwopt.motors.command import MotorCommand
from throwopt.robot.model import RobotModel
from throwopt.sim.ball import BallDrag, Flight
from throwopt.sim.head import FREE, LIFTING, PRESSED, BallState, LacrosseHead, PocketContact
from throwopt.sim.joints import FirmwareLaw, HardStops, PassiveJoints

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["ArmSimulator", "SimulationRecord"]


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


class ArmSimulator:
    """The arm with its four motors and the ball, stepped at ``dt_s``.

    Args:
        model: The arm to simulate (its dynamics, armature included; the ball's figures come from
            ``model.arm``). ``model.perturbed(...)`` simulates an arm other than the planner's.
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

    The motors start with the zero command (no torque). Raises
    :class:`throwopt.errors.SimulationError` or :class:`throwopt.errors.StateError` on bad
    input.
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
        # A private copy: the step puts its implicit gains on this model's armature.
        self._pin = pin.Model(model.pin_model)
        self._data = self._pin.createData()
        self._armature = np.array(model.pin_model.armature, dtype=float)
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
        self._motors = FirmwareLaw(nv)
        self._passive = PassiveJoints(
            model,
            stops or HardStops(),
            damping_nm_s_rad=damping_nm_s_rad,
            friction_nm=friction_nm,
            friction_velocity_rad_s=friction_velocity_rad_s,
        )
        self._upper_mask = np.triu(np.ones((nv, nv), dtype=bool))
        self._no_force = np.zeros(3)
        self._no_force.setflags(write=False)
        if isinstance(drag, str) and drag != "default":
            raise SimulationError(f"drag={drag!r}: give a BallDrag, None or 'default'")
        self._head = LacrosseHead(
            model,
            self._data,
            dt_s=self._dt,
            contact=contact or PocketContact(),
            drag=BallDrag.for_arm(model.arm) if isinstance(drag, str) else drag,
        )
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
        return self._passive.stop_contacts

    @property
    def commands(self) -> tuple[MotorCommand, ...]:
        """The commands the motors hold now."""
        return self._motors.commands

    @property
    def ball(self) -> BallState | None:
        """The ball's state, or ``None`` if there is no ball."""
        return self._head.state(self.t_s)

    @property
    def contact(self) -> PocketContact:
        """The net's parameters."""
        return self._head.contact

    @property
    def retention_force_n(self) -> float:
        """``F_hold``: the largest tension the net pulls the ball back with [N]."""
        return self._head.retention_force_n

    @property
    def floor_z_m(self) -> float:
        """Floor height in the base frame [m]."""
        return self._head.floor_z_m

    # ------------------------------------------------------------------ inputs
    def set_command(self, joint_index: int, command: MotorCommand) -> None:
        """Give one motor a new command, held until the next one.

        Raises:
            SimulationError: an index outside ``0..n-1``, a non-finite field, a negative gain.
        """
        self._motors.hold(joint_index, command)

    def set_commands(self, commands: Sequence[MotorCommand]) -> None:
        """Give every motor a new command (one per joint, URDF order)."""
        if len(commands) != self._nv:
            raise SimulationError(f"set_commands needs {self._nv} commands, got {len(commands)}")
        for i, command in enumerate(commands):
            self.set_command(i, command)

    def load_ball(self) -> None:
        """Put a (new) ball at rest in the pocket, moving with the head."""
        self._head.load(self._q, self._v)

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
        return self._head.flight(dt_s=dt_s)

    def record(self) -> SimulationRecord:
        """Every step so far (needs ``record=True``)."""
        if self._record is None:
            raise SimulationError("make the simulator with record=True to keep its steps")
        nv = self._nv
        arrays = {}
        for name, rows in self._record.items():
            width = 1 if name == "t_s" else (3 if name.startswith(("ball", "contact")) else nv)
            array = np.array(rows, dtype=float).reshape(len(rows), width)
            array = array[:, 0].copy() if name == "t_s" else array
            array.setflags(write=False)
            arrays[name] = array
        return SimulationRecord(**arrays)

    # ------------------------------------------------------------------ one step
    def _joint_acceleration(
        self, law: np.ndarray, passive: np.ndarray, passive_gain: np.ndarray, phase: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The step's joint acceleration, motor torque and net force on the ball (implicit PD
        and pressed net, peak-torque active set)."""
        q, v = self._q, self._v
        motor_gain = self._motors.gain(self._dt)
        saturated = np.zeros(self._nv, dtype=bool)
        saturated_torque = np.zeros(self._nv)
        head = self._head
        fext = head.fext if phase != FREE else None
        held = phase == PRESSED
        force = head.force_n if phase == LIFTING else self._no_force
        # Active set on the peak torque: clip the joints whose law exceeds it, solve again.
        for _ in range(self._nv + 1):
            gain = passive_gain + np.where(saturated, 0.0, motor_gain)
            explicit = np.where(saturated, saturated_torque, law) + passive
            # The implicit part, (M + G) a = tau - nle with G = diag(gain), is an inertia on the
            # diagonal: on the private model's armature, aba gives the implicit acceleration
            # and computeMinverse the mobility (M + G)^-1 the pressed net responds with.
            self._pin.armature = self._armature + gain
            if fext is None:
                a = pin.aba(self._pin, self._data, q, v, explicit)
            else:
                a = pin.aba(self._pin, self._data, q, v, explicit, fext)
            if held:
                mobility = pin.computeMinverse(self._pin, self._data, q)
                mobility = np.where(self._upper_mask, mobility, mobility.T)  # upper half only
                a, force = head.respond(a, mobility)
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
        head = self._head
        phase = head.begin_step(q, v, self.t_s)
        # Passive joint torques: their value at a = 0 and the coefficient of -a (implicit part).
        passive, passive_gain = self._passive.torques(q, v, dt, self.t_s)
        # Motors: the firmware law at the end-of-step state, linear in a.
        law = self._motors.torque(q, v, dt)
        a, motor, force = self._joint_acceleration(law, passive, passive_gain, phase)
        if phase == PRESSED and head.pushes_off(force):
            # The implicit push came out as a pull: the push is off for this step (active set).
            head.release_push()
            a, motor, force = self._joint_acceleration(law, passive, passive_gain, phase)
        head.end_step(phase, a, force)
        tau_passive = passive - (passive_gain * a)
        if self._record is not None:
            self._append_record(a, motor, tau_passive, phase != FREE)
        self._a = a
        self._tau = motor
        self._tau_passive = tau_passive
        self._v = v + dt * a
        self._q = q + dt * self._v
        head.advance(phase, self.t_s)
        self._steps += 1

    def _append_record(
        self, a: np.ndarray, motor: np.ndarray, tau_passive: np.ndarray, held: bool
    ) -> None:
        row = self._record
        if row is None:
            return
        head = self._head
        row["t_s"].append(self.t_s)
        row["q_rad"].append(self._q.copy())
        row["dq_rad_s"].append(self._v.copy())
        row["ddq_rad_s2"].append(a.copy())
        row["tau_nm"].append(motor.copy())
        row["tau_passive_nm"].append(tau_passive.copy())
        row["ball_position_m"].append(head.position_m.copy())
        row["ball_velocity_mps"].append(head.velocity_mps.copy())
        row["contact_force_n"].append(head.force_n.copy() if held else np.zeros(3))
