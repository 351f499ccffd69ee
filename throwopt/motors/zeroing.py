"""Zeroing: each motor's zero offset measured with the arm hanging still at a known pose.

:func:`measure_zero_offsets` reads every joint's motor twice, ``settle_s`` apart, with the
exit-motor-mode frame of :func:`throwopt.motors.bringup.check_motors` (the motors stay limp:
no torque is ever enabled). It refuses (:class:`ZeroingRefusedError`, one line) when a motor is
missing, reports an error code, or moves: turning faster than ``max_rest_speed_rad_s`` in a
reply, or its position changing by more than ``max_drift_rad`` between the two reads. Then,
with ``d`` the joint's direction and ``q_ref`` the joint's position at the reference pose, the
offset is what the motor reads there less what the joint contributes (``throwopt.motors.mounting``)::

    zero_offset_rad = p_motor - d * q_ref

so that afterwards the driver reads ``q_ref`` at that pose. It refuses an offset that would put
part of the joint's range outside its motor's codec position range
(:func:`throwopt.motors.bringup.motor_range_problem`): there the codec would clamp a command
and a reply's position wrap. The reference is the arm hanging
(``throwopt.teleop.park.rest_pose``) or the URDF's zero; ``throwopt robot zero`` chooses.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from throwopt.errors import ConfigError, MotorError
from throwopt.motors.ak80 import error_code_name
from throwopt.motors.bringup import JointCheck, JointSpec, check_motors, motor_range_problem

__all__ = ["ZeroReading", "ZeroingRefusedError", "measure_zero_offsets"]


class ZeroingRefusedError(MotorError):
    """The arm is not ready to be zeroed (a motor missing, moving or reporting an error)."""


@dataclass(frozen=True, slots=True)
class ZeroReading:
    """What zeroing measured and what it would write.

    Attributes:
        joints: The joints, as configured (their current offsets in ``zero_offset_rad``).
        motor_position_rad: Each motor's reading at the reference pose (second read) [rad].
        reference_q_rad: The reference pose [rad].
        zero_offsets_rad: The offsets that make the motors read the reference pose [rad].
    """

    joints: tuple[JointSpec, ...]
    motor_position_rad: tuple[float, ...]
    reference_q_rad: tuple[float, ...]
    zero_offsets_rad: tuple[float, ...]

    def table(self) -> str:
        """One row per joint: the reading, the pose, the offset now and the one to write."""
        rows = [
            f"{'joint':<16} {'id':>3} {'motor [rad]':>11} {'pose [rad]':>10} "
            f"{'offset now':>10} {'new offset':>10} {'change':>8}"
        ]
        for j, p, q, new in zip(
            self.joints,
            self.motor_position_rad,
            self.reference_q_rad,
            self.zero_offsets_rad,
            strict=True,
        ):
            rows.append(
                f"{j.name:<16} {j.can_id:>3} {p:>+11.4f} {q:>+10.4f} "
                f"{j.zero_offset_rad:>+10.4f} {new:>+10.4f} {new - j.zero_offset_rad:>+8.4f}"
            )
        return "\n".join(rows)


def measure_zero_offsets(
    bus: Any,
    joints: Sequence[JointSpec],
    reference_q_rad: Sequence[float] | np.ndarray,
    *,
    settle_s: float = 0.2,
    timeout_s: float = 0.05,
    max_rest_speed_rad_s: float = 0.05,
    max_drift_rad: float = 0.005,
    sleep: Callable[[float], None] = time.sleep,
) -> ZeroReading:
    """Read each motor at rest at ``reference_q_rad`` and compute its offset (module docstring).

    Raises:
        ZeroingRefusedError: a motor missing, reporting an error code or moving.
        ConfigError: two joints with one id, or a reference of the wrong length.
    """
    specs = tuple(joints)
    reference = np.asarray(reference_q_rad, dtype=float)
    if reference.shape != (len(specs),):
        raise ConfigError(f"{reference.size} reference positions for {len(specs)} joints")
    ids = [j.can_id for j in specs]
    first = check_motors(bus, specs, scan_ids=ids, timeout_s=timeout_s)
    _refuse_if_not_ready(first.joints, max_rest_speed_rad_s)
    sleep(settle_s)
    second = check_motors(bus, specs, scan_ids=ids, timeout_s=timeout_s)
    _refuse_if_not_ready(second.joints, max_rest_speed_rad_s)
    before = _readings(first.joints)
    motor_q = _readings(second.joints)
    for b, p_before, p_after in zip(second.joints, before, motor_q, strict=True):
        drift = p_after - p_before
        if abs(drift) > max_drift_rad:
            raise ZeroingRefusedError(
                f"motor id {b.spec.can_id} ({b.spec.name}) is moving: {drift:+.4f} rad in "
                f"{settle_s:g} s (let the arm hang still)",
                motor_id=b.spec.can_id,
            )
    offsets = tuple(
        float(p - j.direction * q) for p, j, q in zip(motor_q, specs, reference, strict=True)
    )
    for spec, offset in zip(specs, offsets, strict=True):
        problem = motor_range_problem(spec, offset)
        if problem is not None:
            raise ZeroingRefusedError(
                f"motor id {spec.can_id} ({spec.name}) at the measured zero offset: {problem} "
                "(set the motor's own zero nearer the joint's with its vendor's tool, then zero "
                "again)",
                motor_id=spec.can_id,
            )
    return ZeroReading(specs, tuple(motor_q), tuple(float(q) for q in reference), offsets)


def _readings(checks: Sequence[JointCheck]) -> list[float]:
    """Each motor's own position [rad] (every one answered: :func:`_refuse_if_not_ready`)."""
    return [float("nan") if c.motor_position_rad is None else c.motor_position_rad for c in checks]


def _refuse_if_not_ready(checks: Sequence[JointCheck], max_rest_speed_rad_s: float) -> None:
    for check in checks:
        name, can_id = check.spec.name, check.spec.can_id
        if check.motor_position_rad is None or check.velocity_rad_s is None:
            raise ZeroingRefusedError(
                f"motor id {can_id} ({name}) is missing: no reply", motor_id=can_id
            )
        if check.error_code not in (None, 0):
            code = int(check.error_code)
            raise ZeroingRefusedError(
                f"motor id {can_id} ({name}) reports error code {code} ({error_code_name(code)})",
                motor_id=can_id,
                error_code=check.error_code,
            )
        if not abs(check.velocity_rad_s) <= max_rest_speed_rad_s:
            raise ZeroingRefusedError(
                f"motor id {can_id} ({name}) is moving: {check.velocity_rad_s:+.3f} rad/s "
                "(let the arm hang still)",
                motor_id=can_id,
            )
