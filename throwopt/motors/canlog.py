"""CAN logs: every frame the driver sends and receives, in a file the field's tools read, and
decoded back.

:class:`LoggedBus` stands between :class:`~throwopt.motors.driver.AK80Driver` and its python-can
bus. Each frame sent (``is_rx=False``) and received (``is_rx=True``) is handed to a python-can
writer (``can.Logger``: the format by the file's suffix, ``.blf`` Vector binary logging,
``.asc`` Vector ASCII, ``.log`` SocketCAN candump, ``.csv``...) with its wall-clock time.
``python -m can.logconvert`` and ``can.LogReader`` read the file.

:func:`read_can_log` decodes a log with the AK80 codec (:mod:`throwopt.motors.ak80`): a frame
sent to a motor's CAN id is a command (its values as the motor reads them, quantised to the
codec's 12/16 bits) or a special frame (enter/exit motor mode, set zero); a frame received is a
reply, matched to its motor by its first byte. What does not decode is kept, with the reason.
``throwopt replay-can FILE`` prints the per-joint table or writes the records as JSON.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from throwopt.errors import CodecError, ConfigError
from throwopt.motors.ak80 import decode_command, decode_reply, special_frame

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["CanRecord", "LoggedBus", "read_can_log", "summarize_can_log"]


class LoggedBus:
    """A python-can bus whose every frame sent and received is also written to ``path``.

    Args:
        bus: The bus (closed by :meth:`shutdown`).
        path: The log file; its suffix picks the format (``can.Logger``).

    Raises:
        ConfigError: the file cannot be opened, or python-can has no writer for its suffix.
    """

    def __init__(self, bus: can.BusABC, path: str | Path) -> None:
        self._bus = bus
        self.path = Path(path)
        try:
            self._writer = can.Logger(str(self.path))
        except (OSError, ValueError, ImportError) as exc:
            raise ConfigError(f"cannot write the CAN log {self.path}: {exc}") from exc
        self.frames_logged = 0
        self.failed = False  # a write failed: nothing more is logged
        self._is_shutdown = False

    @property
    def channel_info(self) -> str:
        return str(getattr(self._bus, "channel_info", ""))

    def _log(self, message: can.Message, *, is_rx: bool) -> None:
        if self.failed:
            return
        logged = can.Message(
            timestamp=message.timestamp if is_rx and message.timestamp else time.time(),
            arbitration_id=message.arbitration_id,
            is_extended_id=message.is_extended_id,
            is_remote_frame=message.is_remote_frame,
            is_error_frame=message.is_error_frame,
            dlc=message.dlc,
            data=bytes(message.data),
            is_rx=is_rx,
            # the writers' own channel (BLF: 1): a python-can writer reads the digits of a
            # channel name as its number, and a virtual channel's name may hold any
        )
        try:
            self._writer.on_message_received(logged)
        except (OSError, ValueError) as exc:  # a full disk: the log stops, the arm does not
            if not self.failed:
                logger.error(
                    "CAN log %s: writing failed (%s); no more frames logged", self.path, exc
                )
            self.failed = True
            return
        self.frames_logged += 1

    def send(self, message: can.Message, timeout: float | None = None) -> None:
        self._bus.send(message, timeout=timeout)
        self._log(message, is_rx=False)  # only what went out

    def recv(self, timeout: float | None = None) -> can.Message | None:
        message = self._bus.recv(timeout=timeout)
        if message is not None:
            # a virtual bus hands the sender's timestamp on; the log keeps the arrival
            message.timestamp = time.time()
            self._log(message, is_rx=True)
        return message

    def shutdown(self) -> None:
        """Close the log (flushing it), then the bus; again, nothing."""
        if self._is_shutdown:
            return
        self._is_shutdown = True
        try:
            self._writer.stop()
        except (OSError, ValueError) as exc:
            logger.error("CAN log %s: closing failed: %s", self.path, exc)
        finally:
            self._bus.shutdown()


@dataclass(frozen=True, slots=True)
class CanRecord:
    """One logged frame, decoded.

    Attributes:
        t_s: Its time in the log [s].
        direction: ``"tx"`` (sent by the driver) or ``"rx"``.
        can_id: The arbitration id.
        motor_id: The motor it concerns (tx: the arbitration id; rx: the reply's first byte),
            None when unknown.
        kind: ``"command"``, ``"special"``, ``"reply"`` or ``"undecoded"``.
        values: The decoded fields (command: p_rad, v_rad_s, kp, kd, tau_ff_nm; special: frame;
            reply: position_rad, velocity_rad_s, torque_nm, temperature_c, error_code).
        reason: Why an undecoded frame did not decode.
        data: The frame's data bytes, hex.
    """

    t_s: float
    direction: str
    can_id: int
    motor_id: int | None
    kind: str
    values: dict[str, Any]
    reason: str = ""
    data: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "t_s": self.t_s,
            "direction": self.direction,
            "can_id": self.can_id,
            "motor_id": self.motor_id,
            "kind": self.kind,
            "values": self.values,
            "reason": self.reason,
            "data": self.data,
        }


def _decode(
    message: can.Message, models: dict[int, str], tables: dict[int, str] | None = None
) -> CanRecord:
    data = bytes(message.data)
    direction = "rx" if message.is_rx else "tx"
    t_s = float(message.timestamp)
    if direction == "tx":
        motor_id = message.arbitration_id
        model = models.get(motor_id)
        if model is None:
            return CanRecord(
                t_s, direction, motor_id, None, "undecoded", {}, "no motor with this id", data.hex()
            )
        special = special_frame(data)
        if special is not None:
            return CanRecord(
                t_s,
                direction,
                motor_id,
                motor_id,
                "special",
                {"frame": special.name.lower()},
                data=data.hex(),
            )
        try:
            command = decode_command(model, data, table=(tables or {}).get(motor_id))
        except CodecError as exc:
            return CanRecord(
                t_s, direction, motor_id, motor_id, "undecoded", {}, str(exc), data.hex()
            )
        values = {
            "p_rad": command.p_rad,
            "v_rad_s": command.v_rad_s,
            "kp": command.kp,
            "kd": command.kd,
            "tau_ff_nm": command.tau_ff_nm,
        }
        return CanRecord(t_s, direction, motor_id, motor_id, "command", values, data=data.hex())
    reply_id: int | None = data[0] if data else None
    model = models.get(reply_id) if reply_id is not None else None
    if model is None:
        return CanRecord(
            t_s,
            direction,
            message.arbitration_id,
            reply_id,
            "undecoded",
            {},
            "a reply from no known motor",
            data.hex(),
        )
    try:
        table = None if tables is None or reply_id is None else tables.get(reply_id)
        reply = decode_reply(model, data, table=table)
    except CodecError as exc:
        return CanRecord(
            t_s, direction, message.arbitration_id, reply_id, "undecoded", {}, str(exc), data.hex()
        )
    state: dict[str, Any] = {
        "position_rad": reply.position_rad,
        "velocity_rad_s": reply.velocity_rad_s,
        "torque_nm": reply.torque_nm,
        "temperature_c": reply.temperature_c,
        "error_code": reply.error_code,
    }
    return CanRecord(
        t_s, direction, message.arbitration_id, reply_id, "reply", state, data=data.hex()
    )


def read_can_log(
    path: str | Path, models: dict[int, str], tables: dict[int, str] | None = None
) -> list[CanRecord]:
    """Every frame of the log at ``path``, decoded for the motors ``models`` (CAN id -> AK80
    model) with their firmware ``tables`` (CAN id -> firmware label; default: the codec's), in
    the log's order. The values are the motors' own (motor space: no mounting applied).

    Raises:
        ConfigError: the file is missing or python-can cannot read it.
    """
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"{file}: no such CAN log")
    try:
        with can.LogReader(str(file)) as reader:
            messages = list(reader)
    except Exception as exc:  # python-can's readers raise what their parsers meet
        raise ConfigError(
            f"{file}: not a CAN log python-can reads ({type(exc).__name__}: {exc})"
        ) from exc
    return [_decode(m, models, tables) for m in messages if not m.is_error_frame]


def summarize_can_log(records: Iterable[CanRecord], motor_ids: Sequence[int]) -> dict[str, Any]:
    """Per motor: commands, special frames, replies, replies with an error code (and the
    codes), undecoded frames; the first and last time; the commanded position range."""
    table: dict[int, dict[str, Any]] = {
        i: {
            "commands": 0,
            "special": 0,
            "replies": 0,
            "errors": 0,
            "error_codes": [],
            "undecoded": 0,
        }
        for i in motor_ids
    }
    other = 0
    first_s = last_s = None
    p_range: dict[int, list[float]] = {}
    for record in records:
        first_s = record.t_s if first_s is None else min(first_s, record.t_s)
        last_s = record.t_s if last_s is None else max(last_s, record.t_s)
        motor_id = record.motor_id
        row = table.get(motor_id) if motor_id is not None else None
        if row is None or motor_id is None:
            other += 1
            continue
        if record.kind == "command":
            row["commands"] += 1
            p = record.values["p_rad"]
            lo_hi = p_range.setdefault(motor_id, [p, p])
            lo_hi[0], lo_hi[1] = min(lo_hi[0], p), max(lo_hi[1], p)
        elif record.kind == "special":
            row["special"] += 1
        elif record.kind == "reply":
            row["replies"] += 1
            code = record.values.get("error_code")
            if code:
                row["errors"] += 1
                if code not in row["error_codes"]:
                    row["error_codes"].append(code)
        else:
            row["undecoded"] += 1
    for can_id, lo_hi in p_range.items():
        table[can_id]["p_rad_range"] = lo_hi
    return {
        "motors": {str(i): row for i, row in table.items()},
        "other_frames": other,
        "first_s": first_s,
        "last_s": last_s,
    }
