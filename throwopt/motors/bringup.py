"""Bring-up: is every motor there, with the right id, healthy, and where the model expects it?

:func:`check_motors` asks each CAN id in ``scan_ids`` for its state with the
**exit-motor-mode** frame, which leaves a motor limp (it never enables torque) and which an
AK80 answers with its reply (position, velocity, torque; with 8-byte replies also temperature
and error code). Replies are matched to motors by their first byte (the motor's id, spec
pitfall 9), not by the arbitration id, decoded with the joint's firmware table and taken to
joint space by its mounting (direction and zero offset, :mod:`throwopt.motors.mounting`).
Then, for each joint of the configuration:

* ``missing``: no reply from its id;
* ``error``: the reply carries a non-zero error code (named);
* ``outside limits``: its position lies outside the joint's limits by more than
  ``limit_margin_rad`` (a zero offset not set at the hanging pose, a wrong direction);
* ``moving``: it turns faster than ``max_rest_speed_rad_s`` (the arm must hang still);
* ``hot``: it reports ``max_temperature_c`` or more;
* ``motor range``: the joint's limits, through its mounting, reach outside its motor's codec
  position range (:func:`motor_range_problem`: a zero offset so large that part of the joint's
  range cannot be commanded, nor read back, on the motor);
* and, for the bus as a whole, ``unexpected id``: a motor answered on an id of the scan that
  no joint has (a motor flashed with the wrong id, or a second arm on the bus).

:attr:`CheckReport.is_ok` only when every joint answered and none of the above holds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from throwopt.errors import CodecError, ConfigError
from throwopt.motors.ak80 import (
    DEFAULT_FIRMWARE,
    SpecialFrame,
    decode_reply,
    error_code_name,
    parameter_table,
)
from throwopt.motors.mounting import Mounting
from throwopt.robot.robotfile import RobotFile, RobotFileError

__all__ = [
    "CheckReport",
    "JointCheck",
    "JointSpec",
    "check_motor_ranges",
    "check_motors",
    "joint_specs",
    "motor_range_problem",
]


@dataclass(frozen=True, slots=True)
class JointSpec:
    """What the configuration says of one joint's motor (its mounting: +1 and 0 unless given)."""

    name: str
    can_id: int
    model: str
    min_q_rad: float
    max_q_rad: float
    firmware: str = DEFAULT_FIRMWARE
    direction: int = 1
    zero_offset_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class JointCheck:
    """One joint's motor as it answered (``None``: no reply) and what disagrees: the joint's
    position, velocity and torque (``motor_position_rad``: the motor's own reading)."""

    spec: JointSpec
    position_rad: float | None = None
    velocity_rad_s: float | None = None
    torque_nm: float | None = None
    temperature_c: int | None = None
    error_code: int | None = None
    problems: tuple[str, ...] = ()
    motor_position_rad: float | None = None

    @property
    def is_ok(self) -> bool:
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        return {
            "joint": self.spec.name,
            "can_id": self.spec.can_id,
            "model": self.spec.model,
            "position_rad": self.position_rad,
            "motor_position_rad": self.motor_position_rad,
            "velocity_rad_s": self.velocity_rad_s,
            "torque_nm": self.torque_nm,
            "temperature_c": self.temperature_c,
            "error_code": self.error_code,
            "error_name": None if self.error_code is None else error_code_name(self.error_code),
            "problems": list(self.problems),
            "ok": self.is_ok,
        }


@dataclass(frozen=True, slots=True)
class CheckReport:
    """The whole bus: each joint's :class:`JointCheck` and the ids that should not answer."""

    joints: tuple[JointCheck, ...]
    unexpected_ids: tuple[int, ...] = ()
    scanned_ids: tuple[int, ...] = field(default_factory=tuple)

    @property
    def is_ok(self) -> bool:
        return all(j.is_ok for j in self.joints) and not self.unexpected_ids

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.is_ok,
            "joints": [j.to_json() for j in self.joints],
            "unexpected_ids": list(self.unexpected_ids),
            "scanned_ids": list(self.scanned_ids),
        }

    def table(self) -> str:
        """The report as a text table, one row per joint, then the verdict."""
        rows = [
            f"{'joint':<16} {'id':>3} {'model':<7} {'q [rad]':>8} {'dq [rad/s]':>10} "
            f"{'tau [N m]':>9} {'temp':>5} {'error':>6}  verdict"
        ]

        def number(value: float | None, width: int, digits: int) -> str:
            return f"{'-':>{width}}" if value is None else f"{value:>{width}.{digits}f}"

        for j in self.joints:
            code = "-" if j.error_code is None else str(j.error_code)
            temp = "-" if j.temperature_c is None else f"{j.temperature_c}C"
            verdict = "ok" if j.is_ok else "; ".join(j.problems)
            rows.append(
                f"{j.spec.name:<16} {j.spec.can_id:>3} {j.spec.model:<7} "
                f"{number(j.position_rad, 8, 3)} {number(j.velocity_rad_s, 10, 3)} "
                f"{number(j.torque_nm, 9, 2)} {temp:>5} {code:>6}  {verdict}"
            )
        if self.unexpected_ids:
            ids = ", ".join(map(str, self.unexpected_ids))
            rows.append(f"unexpected id(s) answering: {ids} (no joint has them)")
        rows.append("all motors agree with the configuration" if self.is_ok else "check FAILED")
        return "\n".join(rows)


def check_motors(
    bus: Any,
    joints: Sequence[JointSpec],
    *,
    scan_ids: Iterable[int] = range(1, 9),
    timeout_s: float = 0.05,
    limit_margin_rad: float = 0.1,
    max_rest_speed_rad_s: float = 0.5,
    max_temperature_c: int = 70,
) -> CheckReport:
    """Ask every id of ``scan_ids`` (and every joint's) for its state and compare the answers
    with ``joints`` (the module docstring says how). ``bus``: a python-can bus.

    Raises:
        ConfigError: two joints with one id, or an id outside 1..0x7FF.
    """
    ids = [j.can_id for j in joints]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"two joints share a CAN id: {ids}")
    scan = sorted(set(int(i) for i in scan_ids) | set(ids))
    for can_id in scan:
        if not 1 <= can_id <= 0x7FF:
            raise ConfigError(f"CAN id {can_id} is outside 1..0x7FF")
    specs = {j.can_id: j for j in joints}
    while bus.recv(timeout=0.0) is not None:  # nothing stale is taken for an answer
        pass
    for can_id in scan:
        bus.send(
            can.Message(
                arbitration_id=can_id,
                data=SpecialFrame.EXIT_MOTOR_MODE.value,
                is_extended_id=False,
            )
        )
    answers: dict[int, Any] = {}
    deadline = time.monotonic() + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            break
        message = bus.recv(timeout=remaining)
        if message is None:
            break
        data = bytes(message.data)
        if not data or message.is_error_frame:
            continue
        motor_id = data[0]
        spec = specs.get(motor_id)
        try:
            if spec is None:  # not a joint's: only that it answered counts
                answers[motor_id] = decode_reply("AK80-9", data)
            else:
                answers[motor_id] = decode_reply(spec.model, data, table=spec.firmware)
        except CodecError:
            answers[motor_id] = None  # something answered on that id, not a motor reply
    checks = [
        _judge(j, answers.get(j.can_id), limit_margin_rad, max_rest_speed_rad_s, max_temperature_c)
        for j in joints
    ]
    unexpected = tuple(i for i in sorted(answers) if i not in specs)
    return CheckReport(tuple(checks), unexpected, tuple(scan))


def motor_range_problem(spec: JointSpec, zero_offset_rad: float | None = None) -> str | None:
    """What is wrong with ``spec``'s joint range on its motor, or ``None``: every joint angle in
    ``[min_q_rad, max_q_rad]``, through the joint's direction and zero offset (``zero_offset_rad``
    when given, else ``spec``'s), must lie within its motor's codec position range
    (``|p_motor| <= max_p_rad`` of its firmware table); beyond it the codec clamps a command and
    a reply's position wraps.
    """
    table = parameter_table(spec.model, spec.firmware)
    offset = spec.zero_offset_rad if zero_offset_rad is None else float(zero_offset_rad)
    mounting = Mounting(spec.direction, offset)
    lo, hi = sorted(
        (mounting.motor_position(spec.min_q_rad), mounting.motor_position(spec.max_q_rad))
    )
    if max(abs(lo), abs(hi)) <= table.max_p_rad:
        return None
    return (
        f"motor range: limits [{spec.min_q_rad:+.2f}, {spec.max_q_rad:+.2f}] rad are "
        f"[{lo:+.2f}, {hi:+.2f}] rad on the motor (direction {int(spec.direction):+d}, zero offset "
        f"{offset:+.3f} rad), outside its codec's +-{table.max_p_rad:g} rad"
    )


def joint_specs(robot: RobotFile) -> list[JointSpec]:
    """What the robot configuration ``robot`` says of each joint's motor, URDF order."""
    model = robot.model
    return [
        JointSpec(
            j.name,
            j.motor_id,
            j.model,
            float(model.min_q_rad[i]),
            float(model.max_q_rad[i]),
            firmware=j.firmware,
            direction=j.direction,
            zero_offset_rad=j.zero_offset_rad,
        )
        for i, j in enumerate(robot.joints)
    ]


def check_motor_ranges(robot: RobotFile) -> RobotFile:
    """``robot`` when every joint's limits, through its direction and zero offset, lie within
    its motor's codec position range (:func:`motor_range_problem`): then no command inside the
    limits (manual, hold, parking, a plan's) is clamped by the codec. Every program that reads
    a robot file for the arm applies it (the codec sits a layer above the file's reader).

    Raises:
        RobotFileError: the first joint that does not (one line: the file, the joint, its
            limits on the motor, its mounting, the codec's range).
    """
    for i, spec in enumerate(joint_specs(robot)):
        problem = motor_range_problem(spec)
        if problem is not None:
            raise RobotFileError(
                robot.path,
                f"joints[{i}] ({spec.name}): {problem}: a command there would be clamped; give "
                "it a smaller zero_offset_rad (set the motor's own zero near the joint's with "
                "its vendor's tool, then `throwopt robot zero`) or narrower limits",
            )
    return robot


def _judge(
    spec: JointSpec,
    reply: Any,
    limit_margin_rad: float,
    max_rest_speed_rad_s: float,
    max_temperature_c: int,
) -> JointCheck:
    range_problem = motor_range_problem(spec)
    configured = () if range_problem is None else (range_problem,)
    if reply is None:
        return JointCheck(spec, problems=(f"missing: no reply from id {spec.can_id}", *configured))
    problems = list(configured)
    motor_q = float(reply.position_rad)
    reply = Mounting(spec.direction, spec.zero_offset_rad).reply_to_joint(reply)
    if reply.has_error:
        problems.append(f"error code {reply.error_code} ({reply.error_name})")
    q = float(reply.position_rad)
    if not (spec.min_q_rad - limit_margin_rad <= q <= spec.max_q_rad + limit_margin_rad):
        problems.append(
            f"outside limits: {q:+.3f} rad not in [{spec.min_q_rad:+.2f}, {spec.max_q_rad:+.2f}]"
        )
    dq = float(reply.velocity_rad_s)
    if not abs(dq) <= max_rest_speed_rad_s:
        problems.append(f"moving: {dq:+.2f} rad/s")
    if reply.temperature_c is not None and reply.temperature_c >= max_temperature_c:
        problems.append(f"hot: {reply.temperature_c} C")
    if not all(math.isfinite(x) for x in (q, dq, float(reply.torque_nm))):
        problems.append("a non-finite value")
    return JointCheck(
        spec,
        q,
        dq,
        float(reply.torque_nm),
        reply.temperature_c,
        reply.error_code,
        tuple(problems),
        motor_q,
    )
