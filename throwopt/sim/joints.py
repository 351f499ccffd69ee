"""The torques on the arm's joints: the motors' firmware law and the passive stops and friction.

- **Motors** (:class:`FirmwareLaw`). Each joint runs the firmware law
  ``tau = kp (p* - q) + kd (v* - dq) + tau_ff`` on its held command: a command is held until the
  next one, exactly like a CAN frame held by the firmware. The law is taken at the end-of-step
  state (linear in the step's acceleration; the peak-torque clip is the integrator's,
  :mod:`throwopt.sim.physics`).
- **Hard stops** (:class:`HardStops`) beyond the URDF limits: a stiff, damped, one-sided spring
  per joint. Contacts are counted and logged.
- **Joint friction** (viscous and Coulomb), default 0 so that plans made on the nominal model
  execute exactly.

Each torque is given as its value at zero acceleration and the coefficient of ``-a`` (the
implicit part, as MuJoCo takes damping). Joint order: the URDF's; units SI.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from throwopt.errors import SimulationError
from throwopt.motors.command import MotorCommand
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["FirmwareLaw", "HardStops", "PassiveJoints"]


@dataclass(frozen=True, slots=True)
class HardStops:
    """The mechanical stops beyond each joint's URDF limit.

    Attributes:
        stiffness_nm_rad: Spring of a stop per radian of penetration [N m/rad].
        damping_nm_s_rad: Damper of a stop while in contact [N m s/rad] (never pulls).
    """

    stiffness_nm_rad: float = 2000.0
    damping_nm_s_rad: float = 5.0


class FirmwareLaw:
    """The motors' held commands and their PD law, one motor per joint (``nv`` of them).

    The motors start with the zero command (no torque).
    """

    def __init__(self, nv: int) -> None:
        self._nv = nv
        self._p_cmd = np.zeros(nv)
        self._v_cmd = np.zeros(nv)
        self._kp = np.zeros(nv)
        self._kd = np.zeros(nv)
        self._ff = np.zeros(nv)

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

    def hold(self, joint_index: int, command: MotorCommand) -> None:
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

    def torque(self, q: np.ndarray, v: np.ndarray, dt_s: float) -> np.ndarray:
        """The law [N m] at the end-of-step state ``(q + dt v, v)`` at zero acceleration, from
        the joint state ``q`` [rad], ``v`` [rad/s] and the step ``dt_s`` [s]."""
        return self._kp * (self._p_cmd - q - dt_s * v) + self._kd * (self._v_cmd - v) + self._ff

    def gain(self, dt_s: float) -> np.ndarray:
        """The law's coefficient of ``-a`` [N m s^2/rad] over a step ``dt_s`` [s]."""
        return dt_s * self._kd + dt_s * dt_s * self._kp


def _per_joint(value: float | Sequence[float], nv: int, what: str) -> np.ndarray:
    array = np.broadcast_to(np.asarray(value, dtype=float), (nv,)).copy()
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise SimulationError(f"{what} must be finite and >= 0 per joint, got {value!r}")
    return array


class PassiveJoints:
    """The hard stops and the friction of the arm's joints.

    Args:
        model: The robot model (the joint limits and names).
        stops: The hard stops beyond the URDF limits.
        damping_nm_s_rad: Viscous joint friction [N m s/rad], scalar or per joint.
        friction_nm: Coulomb joint friction [N m], scalar or per joint; linear below
            ``friction_velocity_rad_s`` so that it can stop a joint without chattering.
        friction_velocity_rad_s: Width of that linear region [rad/s] (validated by the caller).
    """

    def __init__(
        self,
        model: RobotModel,
        stops: HardStops,
        *,
        damping_nm_s_rad: float | Sequence[float],
        friction_nm: float | Sequence[float],
        friction_velocity_rad_s: float,
    ) -> None:
        nv = model.nv
        self._joint_names = model.joint_names
        self._lower = np.array(model.min_q_rad, dtype=float)
        self._upper = np.array(model.max_q_rad, dtype=float)
        self._stops = stops
        self._damping = _per_joint(damping_nm_s_rad, nv, "damping_nm_s_rad")
        self._friction = _per_joint(friction_nm, nv, "friction_nm")
        self._friction_slope = self._friction / friction_velocity_rad_s
        self._friction_velocity = float(friction_velocity_rad_s)
        self._in_stop = np.zeros(nv, dtype=bool)
        self._stop_contacts = np.zeros(nv, dtype=int)
        self._zeros = np.zeros(nv)
        self._zeros.setflags(write=False)
        self._has_friction = bool(self._damping.any() or self._friction.any())

    @property
    def stop_contacts(self) -> tuple[int, ...]:
        """How many times each joint has hit a hard stop."""
        return tuple(int(c) for c in self._stop_contacts)

    def torques(
        self, q: np.ndarray, v: np.ndarray, dt_s: float, t_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The passive torque at zero acceleration [N m] and its coefficient of ``-a``
        [N m s^2/rad] over the step ``dt_s`` [s] from ``(q, v)`` [rad], [rad/s] at ``t_s`` [s]
        (noting the stops hit then)."""
        passive = self._zeros
        passive_gain = self._zeros
        if self._has_friction:
            slow = np.abs(v) < self._friction_velocity
            passive = -self._damping * v - np.where(
                slow, self._friction_slope * v, self._friction * np.sign(v)
            )
            passive_gain = dt_s * self._damping + np.where(slow, dt_s * self._friction_slope, 0.0)
        above = q - self._upper
        below = q - self._lower
        if (above > 0).any() or (below < 0).any() or self._in_stop.any():
            stops = self._stops
            penetration = np.where(above > 0, above, np.minimum(below, 0.0))
            stop_torque = -stops.stiffness_nm_rad * penetration - stops.damping_nm_s_rad * v
            # A stop pushes, never pulls: no contact while its damper would hold the joint in.
            in_stop = ((above > 0) & (stop_torque <= 0)) | ((below < 0) & (stop_torque >= 0))
            self._note_stops(in_stop, q, t_s)
            passive = passive + np.where(
                in_stop, stop_torque - dt_s * stops.stiffness_nm_rad * v, 0.0
            )
            passive_gain = passive_gain + np.where(
                in_stop, dt_s * stops.damping_nm_s_rad + dt_s * dt_s * stops.stiffness_nm_rad, 0.0
            )
        return passive, passive_gain

    def _note_stops(self, in_stop: np.ndarray, q: np.ndarray, t_s: float) -> None:
        new = in_stop & ~self._in_stop
        for i in np.flatnonzero(new):
            self._stop_contacts[i] += 1
            logger.info(
                "joint %d (%s) hit its stop at t=%.4f s: q=%.4f rad, limits [%.4f, %.4f] rad",
                i,
                self._joint_names[i],
                t_s,
                q[i],
                self._lower[i],
                self._upper[i],
            )
        self._in_stop = in_stop.copy()
