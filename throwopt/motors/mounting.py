"""How a motor is mounted on its joint: its direction and its zero offset.

A motor's shaft turns with its joint, but it may be mounted reversed (``direction`` -1) and its
encoder's zero need not sit at the joint's zero (``zero_offset_rad``). With ``d`` the direction
and ``p0`` the offset, joint and motor meet as::

    p_motor = d * q_joint + p0        v_motor = d * dq_joint        tau_motor = d * tau_joint

and back: ``q_joint = d * (p_motor - p0)`` (``d`` is +1 or -1, its own inverse). The gains are
the same on both sides (a reversed axis flips the error and the torque together). The offset is
what the motor reads when its joint is at 0; ``throwopt robot zero`` measures it.

:class:`Mounting` converts commands (joint -> motor) and replies (motor -> joint); the driver
applies it to every frame (:class:`throwopt.motors.driver.AK80Driver`, ``mountings``), so the
rest of throwopt sees joint angles only. :class:`MountedSimulator` is the other side, for
simulated motors: joint physics seen through motors mounted that way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from throwopt.errors import ConfigError
from throwopt.motors.ak80 import MotorReply
from throwopt.motors.command import MotorCommand

__all__ = ["IDENTITY", "MountedSimulator", "Mounting", "mountings"]


@dataclass(frozen=True, slots=True)
class Mounting:
    """One motor's direction and zero offset on its joint (module docstring).

    Attributes:
        direction: +1 (the motor turns with the joint's axis) or -1 (mounted reversed).
        zero_offset_rad: The motor's position when its joint is at 0 [rad, motor side].
    """

    direction: int = 1
    zero_offset_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            raise ConfigError(f"direction={self.direction!r} must be +1 or -1")
        if not math.isfinite(self.zero_offset_rad):
            raise ConfigError(f"zero_offset_rad={self.zero_offset_rad} is not finite")

    @property
    def is_identity(self) -> bool:
        """Whether motor and joint are the same (direction +1, no offset)."""
        return self.direction == 1 and self.zero_offset_rad == 0.0

    def motor_position(self, q_rad: float) -> float:
        """The motor's position at joint position ``q_rad`` [rad]."""
        return self.direction * q_rad + self.zero_offset_rad

    def joint_position(self, p_rad: float) -> float:
        """The joint's position at motor position ``p_rad`` [rad]."""
        return self.direction * (p_rad - self.zero_offset_rad)

    def command_to_motor(self, command: MotorCommand) -> MotorCommand:
        """A joint-space command as the motor must receive it."""
        if self.is_identity:
            return command
        d = self.direction
        return MotorCommand(
            d * command.p_rad + self.zero_offset_rad,
            d * command.v_rad_s,
            command.kp,
            command.kd,
            d * command.tau_ff_nm,
        )

    def command_to_joint(self, command: MotorCommand) -> MotorCommand:
        """What a command the motor received means at its joint."""
        if self.is_identity:
            return command
        d = self.direction
        return MotorCommand(
            d * (command.p_rad - self.zero_offset_rad),
            d * command.v_rad_s,
            command.kp,
            command.kd,
            d * command.tau_ff_nm,
        )

    def reply_to_joint(self, reply: MotorReply) -> MotorReply:
        """A motor's reply in joint space (position, velocity and torque of the joint)."""
        if self.is_identity:
            return reply
        d = self.direction
        return MotorReply(
            reply.motor_id,
            d * (reply.position_rad - self.zero_offset_rad),
            d * reply.velocity_rad_s,
            d * reply.torque_nm,
            reply.temperature_c,
            reply.error_code,
            reply.bus_voltage_v,
        )


#: Motor and joint are the same.
IDENTITY = Mounting()


def mountings(
    directions: Sequence[int] | None, zero_offsets_rad: Sequence[float] | None, count: int
) -> tuple[Mounting, ...]:
    """One :class:`Mounting` per motor from the two sequences (``None``: +1 / 0 for all).

    Raises:
        ConfigError: a sequence of another length than ``count``, or a bad value.
    """
    dirs = (1,) * count if directions is None else tuple(int(d) for d in directions)
    offsets = (0.0,) * count if zero_offsets_rad is None else tuple(map(float, zero_offsets_rad))
    if len(dirs) != count or len(offsets) != count:
        raise ConfigError(
            f"{count} motors but {len(dirs)} directions and {len(offsets)} zero offsets"
        )
    return tuple(Mounting(d, p0) for d, p0 in zip(dirs, offsets, strict=True))


class MountedSimulator:
    """Joint physics seen through motors mounted as ``mountings`` say: what simulated motors
    (:class:`throwopt.sim.motors.SimulatedMotors`) drive to stand for an arm whose motors are
    mounted reversed or off zero.

    Commands arrive in motor space and reach ``simulator`` in joint space; the state
    (``q_rad``, ``dq_rad_s``, ``tau_nm``) reads in motor space. Every other attribute is
    ``simulator``'s.
    """

    def __init__(self, simulator: Any, mountings: Sequence[Mounting]) -> None:
        self.inner = simulator
        self.mountings = tuple(mountings)
        self._d = np.array([m.direction for m in self.mountings], dtype=float)
        self._p0 = np.array([m.zero_offset_rad for m in self.mountings], dtype=float)

    def set_command(self, joint_index: int, command: MotorCommand) -> None:
        self.inner.set_command(joint_index, self.mountings[joint_index].command_to_joint(command))

    @property
    def q_rad(self) -> np.ndarray:
        return self._d * np.asarray(self.inner.q_rad, dtype=float) + self._p0

    @property
    def dq_rad_s(self) -> np.ndarray:
        return self._d * np.asarray(self.inner.dq_rad_s, dtype=float)

    @property
    def tau_nm(self) -> np.ndarray:
        return self._d * np.asarray(self.inner.tau_nm, dtype=float)

    def __getattr__(self, name: str) -> Any:  # t_s, advance, load_ball...: the physics'
        return getattr(self.inner, name)
