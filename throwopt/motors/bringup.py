"""Bring-up: is every motor there, with the right id, healthy, and where the model expects it?

:func:`check_motors` asks each CAN id in ``scan_ids`` for its state with the
**exit-motor-mode** frame, which leaves a motor limp (it never enables torque) and which an
AK80 answers with its reply (position, velocity, torque; with 8-byte replies also temperature
and error code). Replies are matched to motors by their first byte (the motor's id, spec
pitfall 9), not by the arbitration id. Then, for each joint of the configuration:

* ``missing``: no reply from its id;
* ``error``: the reply carries a non-zero error code (named);
* ``outside limits``: its position lies outside the joint's limits by more than
  ``limit_margin_rad`` (a zero offset not set at the hanging pose, a wrong direction);
* ``moving``: it turns faster than ``max_rest_speed_rad_s`` (the arm must hang still);
* ``hot``: it reports ``max_temperature_c`` or more;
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
from throwopt.motors.ak80 import SpecialFrame, decode_reply, error_code_name

__all__ = ["CheckReport", "JointCheck", "JointSpec", "check_motors"]


@dataclass(frozen=True, slots=True)
class JointSpec:
    """What the configuration says of one joint's motor."""

    name: str
    can_id: int
    model: str
    min_q_rad: float
    max_q_rad: float


@dataclass(frozen=True, slots=True)
class JointCheck:
    """One joint's motor as it answered (``None``: no reply) and what disagrees."""

    spec: JointSpec
    position_rad: float | None = None
    velocity_rad_s: float | None = None
    torque_nm: float | None = None
    temperature_c: int | None = None
    error_code: int | None = None
    problems: tuple[str, ...] = ()

    @property
    def is_ok(self) -> bool:
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        return {
            "joint": self.spec.name,
            "can_id": self.spec.can_id,
            "model": self.spec.model,
            "position_rad": self.position_rad,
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
    models = {j.can_id: j.model for j in joints}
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
        try:
            answers[motor_id] = decode_reply(models.get(motor_id, "AK80-9"), data)
        except CodecError:
            answers[motor_id] = None  # something answered on that id, not a motor reply
    checks = [
        _judge(j, answers.get(j.can_id), limit_margin_rad, max_rest_speed_rad_s, max_temperature_c)
        for j in joints
    ]
    unexpected = tuple(i for i in sorted(answers) if i not in models)
    return CheckReport(tuple(checks), unexpected, tuple(scan))


def _judge(
    spec: JointSpec,
    reply: Any,
    limit_margin_rad: float,
    max_rest_speed_rad_s: float,
    max_temperature_c: int,
) -> JointCheck:
    if reply is None:
        return JointCheck(spec, problems=(f"missing: no reply from id {spec.can_id}",))
    problems = []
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
    )
