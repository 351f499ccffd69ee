"""The plan check's view from the motors: a joint's position setpoints as its motor gets them.

A motor mounted reversed or off zero gets ``p = direction * q + zero_offset``
(:mod:`throwopt.motors.mounting`), and its codec carries ``|p| <= max_p_rad`` only (12.5 rad on
the AK80 tables; the codec clamps beyond). With a large zero offset, a setpoint inside the
joint's range and inside the codec's range as a joint angle can lie outside it on the motor:
the motor would get the clamped position, a jump. :func:`check_motor_positions` refuses such a
plan (kind ``motor_range``, :data:`~throwopt.teleop.recompute.REJECTION_KINDS`); the plan check
(:class:`~throwopt.teleop.plancheck.PlanChecker`) runs it with the codec ranges.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from throwopt.errors import ConfigError
from throwopt.motors.ak80 import ParameterTable
from throwopt.robot.model import RobotModel
from throwopt.teleop.recompute import _Reject

__all__ = ["check_motor_positions"]


def check_motor_positions(
    q_rad: np.ndarray, model: RobotModel, tables: Sequence[ParameterTable]
) -> None:
    """Every position setpoint ``q_rad`` (frames x joints) [rad, joint side], mapped through
    its joint's mounting (``model.arm``: ``motor_directions``, ``zero_offsets_rad``), within
    its motor's codec position range (``tables``, one per joint).

    Raises:
        _Reject: the first setpoint outside, kind ``motor_range`` (the frame, the joint, both
            positions, the mounting and the range).
        ConfigError: a model with mountings has not one direction and offset per joint.
    """
    directions = np.asarray(model.arm.motor_directions, dtype=float)
    offsets = np.asarray(model.arm.zero_offsets_rad, dtype=float)
    n = model.nv
    if np.all(directions == 1.0) and np.all(offsets == 0.0):
        return  # every motor turns with its joint (also the defaults of a model of other size)
    if directions.shape != (n,) or offsets.shape != (n,) or len(tables) != n:
        raise ConfigError(
            f"{directions.size} motor directions, {offsets.size} zero offsets and "
            f"{len(tables)} codec tables for {n} joints"
        )
    for j, table in enumerate(tables):
        d, p0 = directions[j], offsets[j]
        if d == 1.0 and p0 == 0.0:  # the joint's own setpoints: the codec range check's
            continue
        p_motor = d * q_rad[:, j] + p0
        outside = np.flatnonzero(np.abs(p_motor) > table.max_p_rad)
        if outside.size:
            k = int(outside[0])
            raise _Reject(
                f"frame {k} p of {model.joint_names[j]} = {q_rad[k, j]:.4f} rad is "
                f"{p_motor[k]:.4f} rad on its motor (direction {d:+.0f}, zero offset {p0:g} "
                f"rad), outside the {table.name} codec range [{-table.max_p_rad}, "
                f"{table.max_p_rad}] rad",
                "motor_range",
            )
