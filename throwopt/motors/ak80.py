"""The AK80-6 / AK80-9 MIT-mode CAN codec: pure functions between values and data bytes.

Facts and pitfalls: ``docs/ak80.md``, the actuators' spec sheet and protocol with their sources
(section numbers below refer to it).

- Commands (host -> motor, 8 bytes, standard id = motor CAN id) and replies (motor -> host, 6, 7
  or 8 bytes, D0 = motor id) use the layouts of spec section 3.
- Every field is converted with the **firmware** formula (spec section 3, Katz ``math_ops.c``)::

      float_to_uint(x, lo, hi, bits) = int((x - lo) * (2**bits - 1) / (hi - lo))
      uint_to_float(u, lo, hi, bits) = u * (hi - lo) / (2**bits - 1) + lo

  not TMotorCANControl's encoder, which differs by about one LSB per field (pitfall 4).
- The firmware does not clamp, so saturation is the host's job (pitfall 6): every encoder here
  saturates to the table's range; non-finite values raise :class:`CodecError` (a ``ValueError``).
- The ranges come from a :class:`ParameterTable` per motor model and firmware version (section 2).
  The default is the CubeMars manual V1.0.8 table (pitfall 11); ``"V1"``, ``"V1.1"`` and ``"V2"``
  are the DFKI driver's tables. V3 firmware uses another frame altogether (pitfall 10) and is
  refused.

Host-side functions: :func:`encode_command`, :func:`decode_reply`, the special frames
(:func:`enter_motor_mode`, :func:`exit_motor_mode`, :func:`set_zero_position`). Motor-side
functions, for simulated motors: :func:`decode_command`, :func:`encode_reply`.
"""

from __future__ import annotations

import enum
import logging
import math
import numbers
from dataclasses import dataclass
from typing import Final

from throwopt.errors import CodecError
from throwopt.motors.command import MotorCommand

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "DEFAULT_FIRMWARE",
    "ERROR_CODE_NAMES",
    "FIRMWARE_VERSIONS",
    "MOTOR_MODELS",
    "REPLY_LENGTHS",
    "MotorReply",
    "ParameterTable",
    "SpecialFrame",
    "decode_command",
    "decode_reply",
    "encode_command",
    "encode_reply",
    "enter_motor_mode",
    "error_code_name",
    "exit_motor_mode",
    "float_to_uint",
    "is_special_frame",
    "parameter_table",
    "set_zero_position",
    "special_frame",
    "uint_to_float",
]

#: Motor models this codec knows.
MOTOR_MODELS: Final = ("AK80-6", "AK80-9")

#: The default firmware table: CubeMars "AK Series Actuator Driver Manual V1.0.8" (spec pitfall 11).
DEFAULT_FIRMWARE: Final = "V1.0.8"

#: Error codes in D7 of an 8-byte reply (spec section 3; TMCC ``MIT_Params['ERROR_CODES']``).
ERROR_CODE_NAMES: Final[dict[int, str]] = {
    0: "no error",
    1: "over-temperature",
    2: "over-current",
    3: "over-voltage",
    4: "under-voltage",
    5: "encoder fault",
    6: "phase-current unbalance",
}

#: Reply lengths seen in public firmware: 6 (Katz mbed, DFKI), 7 (Katz STM32: D6 bus voltage),
#: 8 (CubeMars manual: D6 temperature, D7 error code).
REPLY_LENGTHS: Final = (6, 7, 8)

#: Bus-voltage scale of the 7-byte Katz STM32 reply: 8 bit over 0..40 V.
_MAX_BUS_VOLTAGE_V: Final = 40.0

_P_BITS: Final = 16
_FIELD_BITS: Final = 12
#: Largest torque code that keeps an all-max command from reading as a special frame.
_MAX_SAFE_T_CODE_WHEN_ALL_MAX: Final = 0xFFB


@dataclass(frozen=True, slots=True)
class ParameterTable:
    """MIT-mode ranges of one motor model under one firmware version (spec section 2).

    Attributes:
        model: ``"AK80-6"`` or ``"AK80-9"``.
        firmware: Firmware label (``"V1.0.8"``, ``"V1"``, ``"V1.1"``, ``"V2"``).
        source: Where the figures come from.
        max_p_rad: Position range is [-max_p_rad, max_p_rad] [rad].
        max_v_rad_s: Velocity range is [-max_v_rad_s, max_v_rad_s] [rad/s].
        max_t_nm: Torque range is [-max_t_nm, max_t_nm] [N m] (feed-forward and reply).
        max_kp: Position gain range is [0, max_kp] [N m / rad].
        max_kd: Velocity gain range is [0, max_kd] [N m s / rad].
        axis_direction: +1, or -1 where the DFKI driver flips p, v and t for this firmware
            (spec pitfall 7). Applied by the codec to p, v and t in both directions.
    """

    model: str
    firmware: str
    source: str
    max_p_rad: float
    max_v_rad_s: float
    max_t_nm: float
    max_kp: float = 500.0
    max_kd: float = 5.0
    axis_direction: int = 1

    @property
    def name(self) -> str:
        """``"<model>/<firmware>"``, e.g. ``"AK80-9/V1.0.8"``."""
        return f"{self.model}/{self.firmware}"


def _table(
    model: str, firmware: str, source: str, p: float, v: float, t: float, axis: int = 1
) -> ParameterTable:
    return ParameterTable(model, firmware, source, p, v, t, axis_direction=axis)


_MAN = "CubeMars AK Series Actuator Driver Manual V1.0.8 p.50 (= TMotorCANControl 1.2.6)"
_DFKI = "DFKI mini-cheetah-tmotor-python-can canmotorlib.py"
_TABLES: Final[dict[tuple[str, str], ParameterTable]] = {
    ("AK80-6", "V1.0.8"): _table("AK80-6", "V1.0.8", _MAN, 12.5, 76.0, 12.0),
    ("AK80-9", "V1.0.8"): _table("AK80-9", "V1.0.8", _MAN, 12.5, 50.0, 18.0),
    ("AK80-6", "V1"): _table("AK80-6", "V1", _DFKI + " AK80_6_V1", 95.5, 45.0, 18.0, -1),
    ("AK80-6", "V1.1"): _table("AK80-6", "V1.1", _DFKI + " AK80_6_V1p1", 12.5, 22.5, 12.0, -1),
    ("AK80-9", "V1.1"): _table("AK80-9", "V1.1", _DFKI + " AK80_9_V1p1", 12.5, 22.5, 18.0),
    ("AK80-6", "V2"): _table(
        "AK80-6", "V2", _DFKI + " AK80_6_V2 (since a7a392d)", 12.5, 76.0, 12.0
    ),
    ("AK80-9", "V2"): _table("AK80-9", "V2", _DFKI + " AK80_9_V2", 12.5, 25.64, 18.0),
}

#: Firmware labels with a table (for at least one model).
FIRMWARE_VERSIONS: Final = ("V1.0.8", "V1", "V1.1", "V2")


def _check_model(model: str) -> str:
    if model not in MOTOR_MODELS:
        raise CodecError(
            f"motor model {model!r} is unknown; known models: {', '.join(MOTOR_MODELS)}"
        )
    return model


def parameter_table(model: str, firmware: str = DEFAULT_FIRMWARE) -> ParameterTable:
    """The MIT-mode ranges of ``model`` under ``firmware``.

    Raises:
        CodecError: unknown model, or no table for this model and firmware (V3 firmware uses
            another frame format, spec pitfall 10).
    """
    _check_model(model)
    if firmware == "V3":
        raise CodecError(
            "firmware 'V3' uses another frame format (extended ids, reordered fields; spec "
            "pitfall 10): the MIT tables and frames of this codec do not apply to it"
        )
    try:
        return _TABLES[(model, firmware)]
    except KeyError:
        have = sorted(fw for (m, fw) in _TABLES if m == model)
        raise CodecError(
            f"no parameter table for {model} firmware {firmware!r}; available: {', '.join(have)}"
        ) from None


def _resolve_table(model: str, table: ParameterTable | str | None) -> ParameterTable:
    _check_model(model)
    if table is None:
        return parameter_table(model)
    if isinstance(table, str):
        return parameter_table(model, table)
    if table.model != model:
        raise CodecError(f"parameter table {table.name} is for {table.model}, not for {model}")
    return table


# ---------------------------------------------------------------------- float <-> uint


def _finite(name: str, value: float) -> float:
    if not isinstance(value, numbers.Real):
        raise CodecError(f"{name}={value!r} is not a number")
    x = float(value)
    if not math.isfinite(x):
        raise CodecError(f"{name}={x} is not finite; refusing to encode it")
    return x


def float_to_uint(x: float, min_x: float, max_x: float, bits: int) -> int:
    """The firmware conversion of ``x`` to a ``bits``-bit code, saturating ``x`` to the range.

    ``int((x - min_x) * (2**bits - 1) / (max_x - min_x))`` after clamping ``x`` to
    ``[min_x, max_x]`` (the firmware itself does not clamp: spec pitfall 6). The code decodes
    to a value in ``(x - 1 LSB, x]``.

    Raises:
        CodecError: ``x`` is not finite.
    """
    x = _finite("value", x)
    if not max_x > min_x:
        raise CodecError(f"empty range [{min_x}, {max_x}]")
    top = (1 << bits) - 1
    x = min(max(x, min_x), max_x)
    code = int((x - min_x) * top / (max_x - min_x))
    return min(max(code, 0), top)


def uint_to_float(code: int, min_x: float, max_x: float, bits: int) -> float:
    """The firmware conversion of a ``bits``-bit code back to a value in ``[min_x, max_x]``."""
    return code * (max_x - min_x) / ((1 << bits) - 1) + min_x


def _encode_field(name: str, value: float, min_x: float, max_x: float, bits: int, unit: str) -> int:
    x = _finite(name, value)
    if x < min_x or x > max_x:
        logger.debug("%s=%g %s saturated to [%g, %g]", name, x, unit, min_x, max_x)
    return float_to_uint(x, min_x, max_x, bits)


# ---------------------------------------------------------------------- special frames


class SpecialFrame(enum.Enum):
    """The three special frames (spec section 3), valued by their 8 data bytes."""

    ENTER_MOTOR_MODE = bytes((0xFF,) * 7 + (0xFC,))
    EXIT_MOTOR_MODE = bytes((0xFF,) * 7 + (0xFD,))
    SET_ZERO_POSITION = bytes((0xFF,) * 7 + (0xFE,))


_SPECIAL_BY_DATA: Final = {frame.value: frame for frame in SpecialFrame}


def enter_motor_mode() -> bytes:
    """Data bytes of "enter motor (MIT) mode": ``FF FF FF FF FF FF FF FC``. The motor replies."""
    return SpecialFrame.ENTER_MOTOR_MODE.value


def exit_motor_mode() -> bytes:
    """Data bytes of "exit motor mode": ``FF FF FF FF FF FF FF FD``."""
    return SpecialFrame.EXIT_MOTOR_MODE.value


def set_zero_position() -> bytes:
    """Data bytes of "set the current position as zero": ``FF FF FF FF FF FF FF FE``."""
    return SpecialFrame.SET_ZERO_POSITION.value


def special_frame(data: bytes | bytearray) -> SpecialFrame | None:
    """Which special frame ``data`` is, or ``None`` for any other payload."""
    return _SPECIAL_BY_DATA.get(bytes(data))


def is_special_frame(data: bytes | bytearray) -> bool:
    """Whether ``data`` is one of the three special frames."""
    return special_frame(data) is not None


# ---------------------------------------------------------------------- commands


def encode_command(
    model: str,
    p: float,
    v: float,
    kp: float,
    kd: float,
    t: float,
    *,
    table: ParameterTable | str | None = None,
) -> bytes:
    """The 8 data bytes of one MIT command (spec section 3).

    Args:
        model: ``"AK80-6"`` or ``"AK80-9"``.
        p: Position setpoint [rad].
        v: Velocity setpoint [rad/s].
        kp: Position gain [N m / rad].
        kd: Velocity gain [N m s / rad].
        t: Feed-forward torque [N m].
        table: A :class:`ParameterTable`, a firmware label, or ``None`` for the V1.0.8 default.

    Every value saturates to the table's range. If saturation makes the frame one of the special
    frames (all fields at their maximum and the torque code 0xFFC..0xFFE), the torque code is
    lowered to 0xFFB (at most 3 LSB) so that the motor does not read it as enter/exit/zero.

    Raises:
        CodecError: unknown model or table, or a non-finite value.
    """
    tab = _resolve_table(model, table)
    axis = tab.axis_direction
    p_code = _encode_field(
        "p", axis * _finite("p", p), -tab.max_p_rad, tab.max_p_rad, _P_BITS, "rad"
    )
    v_code = _encode_field(
        "v", axis * _finite("v", v), -tab.max_v_rad_s, tab.max_v_rad_s, _FIELD_BITS, "rad/s"
    )
    kp_code = _encode_field("kp", kp, 0.0, tab.max_kp, _FIELD_BITS, "N m/rad")
    kd_code = _encode_field("kd", kd, 0.0, tab.max_kd, _FIELD_BITS, "N m s/rad")
    t_code = _encode_field(
        "t", axis * _finite("t", t), -tab.max_t_nm, tab.max_t_nm, _FIELD_BITS, "N m"
    )
    data = _pack_command(p_code, v_code, kp_code, kd_code, t_code)
    if is_special_frame(data):
        logger.warning(
            "command to %s saturates to the special frame %s; torque code lowered from 0x%03X "
            "to 0x%03X",
            model,
            data.hex().upper(),
            t_code,
            _MAX_SAFE_T_CODE_WHEN_ALL_MAX,
        )
        data = _pack_command(p_code, v_code, kp_code, kd_code, _MAX_SAFE_T_CODE_WHEN_ALL_MAX)
    return data


def _pack_command(p_code: int, v_code: int, kp_code: int, kd_code: int, t_code: int) -> bytes:
    return bytes(
        (
            p_code >> 8,
            p_code & 0xFF,
            v_code >> 4,
            ((v_code & 0xF) << 4) | (kp_code >> 8),
            kp_code & 0xFF,
            kd_code >> 4,
            ((kd_code & 0xF) << 4) | (t_code >> 8),
            t_code & 0xFF,
        )
    )


def decode_command(
    model: str, data: bytes | bytearray, *, table: ParameterTable | str | None = None
) -> MotorCommand:
    """What a motor makes of 8 command bytes (the firmware's ``unpack_cmd``).

    The result carries the quantised values the motor applies.

    Raises:
        CodecError: unknown model or table, ``data`` is not 8 bytes, or it is a special frame
            (check :func:`special_frame` first).
    """
    tab = _resolve_table(model, table)
    raw = bytes(data)
    if len(raw) != 8:
        raise CodecError(f"a command frame has 8 data bytes, got {len(raw)}: {raw.hex()}")
    if is_special_frame(raw):
        raise CodecError(f"{raw.hex().upper()} is a special frame, not a command")
    p_code = (raw[0] << 8) | raw[1]
    v_code = (raw[2] << 4) | (raw[3] >> 4)
    kp_code = ((raw[3] & 0xF) << 8) | raw[4]
    kd_code = (raw[5] << 4) | (raw[6] >> 4)
    t_code = ((raw[6] & 0xF) << 8) | raw[7]
    axis = tab.axis_direction
    return MotorCommand(
        p_rad=axis * uint_to_float(p_code, -tab.max_p_rad, tab.max_p_rad, _P_BITS),
        v_rad_s=axis * uint_to_float(v_code, -tab.max_v_rad_s, tab.max_v_rad_s, _FIELD_BITS),
        kp=uint_to_float(kp_code, 0.0, tab.max_kp, _FIELD_BITS),
        kd=uint_to_float(kd_code, 0.0, tab.max_kd, _FIELD_BITS),
        tau_ff_nm=axis * uint_to_float(t_code, -tab.max_t_nm, tab.max_t_nm, _FIELD_BITS),
    )


# ---------------------------------------------------------------------- replies


@dataclass(frozen=True, slots=True)
class MotorReply:
    """One decoded motor reply (spec section 3).

    Attributes:
        motor_id: D0, the motor's id (replies are matched on it: spec pitfall 9).
        position_rad: Output position [rad].
        velocity_rad_s: Output velocity [rad/s].
        torque_nm: Output torque estimate [N m] (spec pitfall 8).
        temperature_c: Temperature [deg C] (8-byte replies), else ``None``.
        error_code: Error code (8-byte replies; names in :data:`ERROR_CODE_NAMES`), else ``None``.
        bus_voltage_v: Bus voltage [V] (7-byte Katz STM32 replies), else ``None``.
    """

    motor_id: int
    position_rad: float
    velocity_rad_s: float
    torque_nm: float
    temperature_c: int | None = None
    error_code: int | None = None
    bus_voltage_v: float | None = None

    @property
    def has_error(self) -> bool:
        """Whether the reply carries a non-zero error code."""
        return self.error_code not in (None, 0)

    @property
    def error_name(self) -> str | None:
        """The error code's name, or ``None`` without an error code."""
        return None if self.error_code is None else error_code_name(self.error_code)


def error_code_name(code: int) -> str:
    """Name of a reply error code (``"unknown error code N"`` for codes not in the table)."""
    return ERROR_CODE_NAMES.get(code, f"unknown error code {code}")


def decode_reply(
    model: str, data: bytes | bytearray, *, table: ParameterTable | str | None = None
) -> MotorReply:
    """Decode a motor's reply (6, 7 or 8 data bytes).

    6 bytes: id, p, v, t. 7 bytes: also D6 = bus voltage (8 bit over 0..40 V). 8 bytes: also
    D6 = temperature [deg C] and D7 = error code.

    Raises:
        CodecError: unknown model or table, or a length other than 6, 7 or 8.
    """
    tab = _resolve_table(model, table)
    raw = bytes(data)
    if len(raw) not in REPLY_LENGTHS:
        raise CodecError(
            f"a reply has 6, 7 or 8 data bytes, got {len(raw)}: {raw.hex().upper() or '(empty)'}"
        )
    p_code = (raw[1] << 8) | raw[2]
    v_code = (raw[3] << 4) | (raw[4] >> 4)
    t_code = ((raw[4] & 0xF) << 8) | raw[5]
    axis = tab.axis_direction
    temperature_c = error_code = None
    bus_voltage_v = None
    if len(raw) == 8:
        temperature_c = raw[6]
        error_code = raw[7]
    elif len(raw) == 7:
        bus_voltage_v = uint_to_float(raw[6], 0.0, _MAX_BUS_VOLTAGE_V, 8)
    return MotorReply(
        motor_id=raw[0],
        position_rad=axis * uint_to_float(p_code, -tab.max_p_rad, tab.max_p_rad, _P_BITS),
        velocity_rad_s=axis * uint_to_float(v_code, -tab.max_v_rad_s, tab.max_v_rad_s, _FIELD_BITS),
        torque_nm=axis * uint_to_float(t_code, -tab.max_t_nm, tab.max_t_nm, _FIELD_BITS),
        temperature_c=temperature_c,
        error_code=error_code,
        bus_voltage_v=bus_voltage_v,
    )


def encode_reply(
    model: str,
    motor_id: int,
    position_rad: float,
    velocity_rad_s: float,
    torque_nm: float,
    *,
    temperature_c: float = 25.0,
    error_code: int = 0,
    bus_voltage_v: float = 24.0,
    dlc: int = 8,
    table: ParameterTable | str | None = None,
) -> bytes:
    """What a motor sends: the reply bytes for its state (the firmware's ``pack_reply``).

    Args:
        model: ``"AK80-6"`` or ``"AK80-9"``.
        motor_id: The motor's id, 0..255, written to D0.
        position_rad, velocity_rad_s, torque_nm: State [rad, rad/s, N m]; saturated to the table.
        temperature_c: Temperature [deg C], rounded and saturated to 0..255 (8-byte replies).
        error_code: 0..255 (8-byte replies).
        bus_voltage_v: Bus voltage [V], saturated to 0..40 (7-byte replies).
        dlc: 6, 7 or 8 (see :func:`decode_reply`).
        table: As in :func:`encode_command`.

    Raises:
        CodecError: unknown model, table or dlc, an id or error code out of range, or a
            non-finite value.
    """
    tab = _resolve_table(model, table)
    if dlc not in REPLY_LENGTHS:
        raise CodecError(f"reply dlc={dlc} is not one of 6, 7, 8")
    if not 0 <= int(motor_id) <= 0xFF:
        raise CodecError(f"motor_id={motor_id} does not fit in D0 (0..255)")
    axis = tab.axis_direction
    p_code = _encode_field(
        "position_rad",
        axis * _finite("position_rad", position_rad),
        -tab.max_p_rad,
        tab.max_p_rad,
        _P_BITS,
        "rad",
    )
    v_code = _encode_field(
        "velocity_rad_s",
        axis * _finite("velocity_rad_s", velocity_rad_s),
        -tab.max_v_rad_s,
        tab.max_v_rad_s,
        _FIELD_BITS,
        "rad/s",
    )
    t_code = _encode_field(
        "torque_nm",
        axis * _finite("torque_nm", torque_nm),
        -tab.max_t_nm,
        tab.max_t_nm,
        _FIELD_BITS,
        "N m",
    )
    out = bytearray(
        (
            int(motor_id),
            p_code >> 8,
            p_code & 0xFF,
            v_code >> 4,
            ((v_code & 0xF) << 4) | (t_code >> 8),
            t_code & 0xFF,
        )
    )
    if dlc == 8:
        if not 0 <= int(error_code) <= 0xFF:
            raise CodecError(f"error_code={error_code} does not fit in D7 (0..255)")
        temperature = _finite("temperature_c", temperature_c)
        out.append(min(max(round(temperature), 0), 0xFF))
        out.append(int(error_code))
    elif dlc == 7:
        out.append(float_to_uint(bus_voltage_v, 0.0, _MAX_BUS_VOLTAGE_V, 8))
    return bytes(out)
