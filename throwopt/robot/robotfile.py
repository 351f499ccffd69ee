"""The robot configuration file: one TOML file that says which arm is on which bus.

``docs/real-arm.md`` documents every key. A file holds its format's ``version``, the ``urdf``
(a path relative to the file's folder), the ``[can]`` bus (interface, channel, bitrate), one
``[[joints]]`` table per URDF joint in URDF order (its motor's id, model and firmware table,
its direction and zero offset, this arm's joint limits), the ``[gains]`` of manual control and
of the hold safe state, and the ``torque_scale`` of a first test.

:func:`read_robot_file` reads and checks it: every mistake raises one :class:`RobotFileError`
(a :class:`~throwopt.errors.ConfigError`: the CLI prints it as one line and exits 2) that names
the file, the key, the value and what it must be. One rule needs the motors' codec, a layer
above: a joint whose limits, through its direction and zero offset, reach outside its motor's
codec position range is refused by :func:`throwopt.motors.bringup.check_motor_ranges`, which
every program applies to the file it reads for the arm (``teleop``, ``serve planner``, ``plan``,
``simulate``, ``evaluate``, ``demo``, ``robot check``...; ``robot zero`` checks the offsets it
measures instead). :func:`robot_file_text` writes one back
(``throwopt robot zero``). :data:`DEFAULT_ROBOT_FILE` is the agile arm as throwopt runs it
without ``--robot``: motor ids 1-4, AK80-9/-9/-9/-6 on the V1.0.8 table, no offsets, the URDF's
limits, the client's default gains, full torque, the simulated arm on the ``virtual`` bus.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from throwopt.arrays import readonly
from throwopt.errors import ConfigError, ThrowoptError
from throwopt.robot.config import DEFAULT_ARM
from throwopt.robot.model import RobotModel, load_model

__all__ = [
    "DEFAULT_ROBOT_FILE",
    "ROBOT_FILE_VERSION",
    "CanSettings",
    "Gains",
    "JointMotor",
    "RobotFile",
    "RobotFileError",
    "default_robot_file",
    "read_robot_file",
    "robot_file_text",
    "robot_from_options",
    "simulated_arm_model",
]

#: The format this module reads and writes.
ROBOT_FILE_VERSION: Final = 1
#: The embedded default: today's arm, simulated (module docstring).
DEFAULT_ROBOT_FILE: Final = Path(__file__).resolve().parents[1] / "data" / "robot" / "default.toml"

#: Motor models, their firmware tables and each table's position range on the wire [rad]
#: (``throwopt.motors.ak80``, a layer above: named here so that the robot layer stays below the
#: motors; ``tests/test_robotfile.py`` holds the two equal).
MOTOR_FIRMWARE: Final[dict[str, dict[str, float]]] = {
    "AK80-6": {"V1.0.8": 12.5, "V1": 95.5, "V1.1": 12.5, "V2": 12.5},
    "AK80-9": {"V1.0.8": 12.5, "V1.1": 12.5, "V2": 12.5},
}
#: The gains' ranges on the wire (every table): kp [N m/rad], kd [N m s/rad].
_MAX_KP: Final = 500.0
_MAX_KD: Final = 5.0
#: Classic CAN runs at 1 Mbit/s at most; AK80s default to 1 Mbit/s.
_MAX_BITRATE: Final = 1_000_000

_TOP_KEYS: Final = ("version", "urdf", "torque_scale", "can", "joints", "gains")
_CAN_KEYS: Final = ("interface", "channel", "bitrate")
_JOINT_KEYS: Final = (
    "name",
    "motor_id",
    "model",
    "firmware",
    "direction",
    "zero_offset_rad",
    "min_q_rad",
    "max_q_rad",
    "max_tau_nm",
    "max_dq_rad_s",
)
#: Joint keys that may be left out (the actuator's own figure).
_OPTIONAL_JOINT_KEYS: Final = ("max_tau_nm", "max_dq_rad_s")
_GAIN_KEYS: Final = ("manual_kp_nm_rad", "manual_kd_nm_s_rad", "hold_kp_nm_rad", "hold_kd_nm_s_rad")


class RobotFileError(ConfigError):
    """A robot configuration file cannot be used; the message names the file and the key."""

    def __init__(self, path: Path | None, message: str) -> None:
        super().__init__(f"{path}: {message}" if path is not None else message)
        self.path = path


@dataclass(frozen=True, slots=True)
class CanSettings:
    """The bus the motors are on.

    Attributes:
        interface: python-can interface (``socketcan``, ``pcan``...; ``virtual``: the simulated
            arm).
        channel: python-can channel (``can0``...), or ``None``.
        bitrate: Bit rate [bit/s] (``socketcan`` takes it from ``ip link``, see docs/real-arm.md).
    """

    interface: str = "virtual"
    channel: str | None = None
    bitrate: int = 1_000_000


@dataclass(frozen=True, slots=True)
class JointMotor:
    """One joint and its motor.

    Attributes:
        name: The URDF joint.
        motor_id: The motor's CAN id (1..255: its replies carry it in one byte).
        model: ``"AK80-9"`` or ``"AK80-6"``.
        firmware: The motor's firmware table (``throwopt.motors.ak80.FIRMWARE_VERSIONS``).
        direction: +1, or -1 for a motor mounted reversed (``throwopt.motors.mounting``).
        zero_offset_rad: The motor's position when the joint is at 0 [rad, motor side].
        min_q_rad, max_q_rad: This arm's joint limits [rad], inside the URDF's.
        max_tau_nm: The joint's torque limit [N m], at most its actuator's peak; ``None``: the
            peak. The planner plans within it and every plan check holds it.
        max_dq_rad_s: The joint's velocity limit [rad/s], at most its actuator's speed;
            ``None``: that speed.
    """

    name: str
    motor_id: int
    model: str
    firmware: str
    direction: int
    zero_offset_rad: float
    min_q_rad: float
    max_q_rad: float
    max_tau_nm: float | None = None
    max_dq_rad_s: float | None = None


@dataclass(frozen=True, slots=True)
class Gains:
    """The gains of the client's own commands (``throwopt.teleop.config.ClientConfig``).

    Attributes:
        manual_kp_nm_rad, manual_kd_nm_s_rad: Manual control (and parking), per joint.
        hold_kp_nm_rad, hold_kd_nm_s_rad: The HOLD safe state, all joints.
    """

    manual_kp_nm_rad: tuple[float, ...]
    manual_kd_nm_s_rad: tuple[float, ...]
    hold_kp_nm_rad: float
    hold_kd_nm_s_rad: float


@dataclass(frozen=True, slots=True)
class RobotFile:
    """A checked robot configuration and the robot model it makes.

    Attributes:
        path: The file it was read from (``None``: built in code).
        urdf_path: The URDF, absolute.
        can: The bus.
        joints: One :class:`JointMotor` per URDF joint, URDF order.
        gains: The client's gains.
        torque_scale: A first test's reduced torque, in (0, 1] (``throwopt.motors.firsttest``).
        model: The robot: the URDF with this file's motor ids, models, firmware, mountings and
            joint limits (``model.arm``, ``model.actuators``, ``model.min_q_rad``...).
    """

    path: Path | None
    urdf_path: Path
    can: CanSettings
    joints: tuple[JointMotor, ...]
    gains: Gains
    torque_scale: float
    model: RobotModel = field(repr=False, compare=False)

    @property
    def can_ids(self) -> tuple[int, ...]:
        """Each joint's motor id, URDF order."""
        return tuple(j.motor_id for j in self.joints)

    def with_zero_offsets(self, zero_offsets_rad: Sequence[float]) -> RobotFile:
        """The same configuration with other zero offsets [rad], one per joint (checked)."""
        offsets = [float(v) for v in zero_offsets_rad]
        if len(offsets) != len(self.joints):
            raise RobotFileError(
                self.path, f"{len(offsets)} zero offsets for {len(self.joints)} joints"
            )
        joints = tuple(
            replace(j, zero_offset_rad=_offset(self.path, i, v, j.model, j.firmware))
            for i, (j, v) in enumerate(zip(self.joints, offsets, strict=True))
        )
        return _build(self.path, self.urdf_path, self.can, joints, self.gains, self.torque_scale)


def simulated_arm_model(model: RobotModel) -> RobotModel:
    """``model`` with every motor taken as mounted +1 at zero on the codec's default table: the
    model of a simulated arm whose simulated motors are built so (``throwopt simulate``'s)."""
    n = len(model.arm.can_ids)
    arm = replace(model.arm, motor_directions=(1,) * n, zero_offsets_rad=(0.0,) * n, firmware=None)
    return replace(model, arm=arm)


def default_robot_file() -> RobotFile:
    """The embedded default, :data:`DEFAULT_ROBOT_FILE` (module docstring)."""
    return read_robot_file(DEFAULT_ROBOT_FILE)


def robot_from_options(
    path: str | os.PathLike[str] | None,
    *,
    urdf: str | None = None,
    can_interface: str | None = None,
    can_channel: str | None = None,
    torque_scale: float | None = None,
) -> RobotFile:
    """The robot of ``--robot PATH`` (``None``: the default), with each flag that was given
    overriding the file: ``--urdf`` (the joints must still fit it), ``--can-interface``,
    ``--can-channel``, ``--torque-scale``."""
    robot = default_robot_file() if path is None else read_robot_file(path)
    can = robot.can
    if can_interface is not None:
        can = replace(can, interface=str(can_interface))
    if can_channel is not None:
        can = replace(can, channel=str(can_channel) or None)
    scale = robot.torque_scale if torque_scale is None else _scale(None, torque_scale)
    if urdf is None:  # the model stays
        return replace(robot, can=can, torque_scale=scale)
    urdf_path = Path(urdf).resolve()
    if not urdf_path.is_file():
        raise RobotFileError(None, f"--urdf {urdf}: no such file")
    return _build(robot.path, urdf_path, can, robot.joints, robot.gains, scale)


def read_robot_file(path: str | os.PathLike[str]) -> RobotFile:
    """Read and check a robot configuration file (module docstring).

    Raises:
        RobotFileError: the file is missing or not TOML, or any key is unknown, missing, of the
            wrong type or out of range (one mistake per error, the first found).
    """
    file = Path(path)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RobotFileError(file, "no such robot configuration file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotFileError(file, f"cannot read it: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise RobotFileError(file, f"not valid TOML: {exc}") from exc
    _known(file, "", data, _TOP_KEYS)
    if "version" not in data:
        raise RobotFileError(
            file, f"version is missing: write `version = {ROBOT_FILE_VERSION}` first"
        )
    version = data["version"]
    if type(version) is not int or version != ROBOT_FILE_VERSION:
        raise RobotFileError(
            file,
            f"version = {version!r}: this throwopt reads robot files of version "
            f"{ROBOT_FILE_VERSION} (write `version = {ROBOT_FILE_VERSION}` first)",
        )
    urdf = _string(file, "urdf", data.get("urdf"))
    urdf_path = (file.resolve().parent / urdf).resolve()
    if not urdf_path.is_file():
        raise RobotFileError(
            file, f"urdf = {urdf!r}: no such file {urdf_path} (the path is relative to the file)"
        )
    can = _can(file, _table(file, "can", data.get("can")))
    raw_joints = data.get("joints")
    if not isinstance(raw_joints, list) or not raw_joints:
        raise RobotFileError(file, "no [[joints]]: give one [[joints]] table per URDF joint")
    joints = tuple(
        _joint(file, i, _table(file, f"joints[{i}]", j)) for i, j in enumerate(raw_joints)
    )
    gains = _gains(file, _table(file, "gains", data.get("gains")))
    scale = _scale(file, data.get("torque_scale", 1.0))
    return _build(file, urdf_path, can, joints, gains, scale)


def robot_file_text(robot: RobotFile, *, folder: Path) -> str:
    """The TOML text of ``robot``, its URDF written relative to ``folder`` (where the text is
    to be saved) when it can be, else absolute."""
    try:
        urdf = os.path.relpath(robot.urdf_path, folder.resolve())
    except ValueError:  # another drive
        urdf = str(robot.urdf_path)
    lines = [
        "# throwopt robot configuration (docs/real-arm.md)",
        f"version = {ROBOT_FILE_VERSION}",
        f"urdf = {_quote(Path(urdf).as_posix())}  # relative to this file's folder",
        f"torque_scale = {_number(robot.torque_scale)}",
        "",
        "[can]",
        f"interface = {_quote(robot.can.interface)}",
        f"channel = {_quote(robot.can.channel or '')}  # empty: none",
        f"bitrate = {robot.can.bitrate}",
    ]
    for j in robot.joints:
        lines += [
            "",
            "[[joints]]",
            f"name = {_quote(j.name)}",
            f"motor_id = {j.motor_id}",
            f"model = {_quote(j.model)}",
            f"firmware = {_quote(j.firmware)}",
            f"direction = {j.direction}",
            f"zero_offset_rad = {_number(j.zero_offset_rad)}",
            f"min_q_rad = {_number(j.min_q_rad)}",
            f"max_q_rad = {_number(j.max_q_rad)}",
        ]
        if j.max_tau_nm is not None:
            lines.append(f"max_tau_nm = {_number(j.max_tau_nm)}")
        if j.max_dq_rad_s is not None:
            lines.append(f"max_dq_rad_s = {_number(j.max_dq_rad_s)}")
    g = robot.gains
    lines += [
        "",
        "[gains]",
        f"manual_kp_nm_rad = [{', '.join(map(_number, g.manual_kp_nm_rad))}]",
        f"manual_kd_nm_s_rad = [{', '.join(map(_number, g.manual_kd_nm_s_rad))}]",
        f"hold_kp_nm_rad = {_number(g.hold_kp_nm_rad)}",
        f"hold_kd_nm_s_rad = {_number(g.hold_kd_nm_s_rad)}",
        "",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------- building the model


def _build(
    file: Path | None,
    urdf_path: Path,
    can: CanSettings,
    joints: tuple[JointMotor, ...],
    gains: Gains,
    torque_scale: float,
) -> RobotFile:
    """The model of the checked parts; checks them against the URDF."""
    _distinct_ids(file, joints)
    arm = replace(
        DEFAULT_ARM,
        can_ids=tuple(j.motor_id for j in joints),
        motor_directions=tuple(j.direction for j in joints),
        zero_offsets_rad=tuple(j.zero_offset_rad for j in joints),
        firmware=tuple(j.firmware for j in joints),
    )
    try:
        model = load_model(urdf_path, arm=arm)
    except ThrowoptError as exc:
        raise RobotFileError(file, f"urdf: {exc}") from exc
    if len(joints) != model.nv:
        raise RobotFileError(
            file,
            f"{len(joints)} [[joints]] but the URDF has {model.nv} joints "
            f"({', '.join(model.joint_names)}), one [[joints]] each in that order",
        )
    lo = np.array(model.min_q_rad, dtype=float)
    hi = np.array(model.max_q_rad, dtype=float)
    for i, j in enumerate(joints):
        if j.name != model.joint_names[i]:
            raise RobotFileError(
                file,
                f"joints[{i}].name = {j.name!r}: the URDF's joint {i} is "
                f"{model.joint_names[i]!r} (the joints come in URDF order)",
            )
        for key, value in (("min_q_rad", j.min_q_rad), ("max_q_rad", j.max_q_rad)):
            if not lo[i] - 1e-12 <= value <= hi[i] + 1e-12:
                raise RobotFileError(
                    file,
                    f"joints[{i}].{key} = {value:g} rad ({j.name}) is outside the URDF's "
                    f"limits [{lo[i]:g}, {hi[i]:g}] rad",
                )
    actuators = tuple(j.model for j in joints)
    if actuators != model.actuators:
        try:
            model = model.with_limits(actuators=actuators)
        except ThrowoptError as exc:
            raise RobotFileError(file, f"joints' models: {exc}") from exc
    if any(j.max_tau_nm is not None or j.max_dq_rad_s is not None for j in joints):
        tau = [
            model.max_tau_nm[i] if j.max_tau_nm is None else j.max_tau_nm
            for i, j in enumerate(joints)
        ]
        dq = [
            model.max_dq_rad_s[i] if j.max_dq_rad_s is None else j.max_dq_rad_s
            for i, j in enumerate(joints)
        ]
        try:
            model = model.with_limits(max_tau_nm=tau, max_dq_rad_s=dq)
        except ThrowoptError as exc:
            raise RobotFileError(file, f"joints' max_tau_nm / max_dq_rad_s: {exc}") from exc
    for key in ("manual_kp_nm_rad", "manual_kd_nm_s_rad"):
        values = getattr(gains, key)
        if len(values) != model.nv:
            raise RobotFileError(
                file, f"gains.{key} has {len(values)} values: expected {model.nv}, one per joint"
            )
    lo_arm = np.array([j.min_q_rad for j in joints])
    hi_arm = np.array([j.max_q_rad for j in joints])
    if not (np.array_equal(lo_arm, lo) and np.array_equal(hi_arm, hi)):
        model = replace(model, min_q_rad=readonly(lo_arm), max_q_rad=readonly(hi_arm))
    return RobotFile(file, urdf_path, can, joints, gains, torque_scale, model)


# ---------------------------------------------------------------------- checks


def _known(file: Path, where: str, table: Mapping[str, Any], keys: Sequence[str]) -> None:
    for key in table:
        if key not in keys:
            name = f"{where}.{key}" if where else key
            raise RobotFileError(
                file, f"unknown key {name!r}; the keys here are: {', '.join(keys)}"
            )


def _table(file: Path, where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise RobotFileError(file, f"[{where}] is missing or not a table")
    return value


def _string(file: Path | None, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise RobotFileError(file, f"{key} = {value!r}: expected a non-empty string")
    return value


def _float(file: Path | None, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RobotFileError(file, f"{key} = {value!r}: expected a finite number")
    return float(value)


def _int(file: Path, key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise RobotFileError(file, f"{key} = {value!r}: expected an integer")
    return value


def _gain(file: Path, key: str, value: Any, ceiling: float, unit: str) -> float:
    gain = _float(file, key, value)
    if gain < 0.0:
        raise RobotFileError(file, f"{key} = {gain:g} {unit} is negative: a gain is >= 0")
    if gain > ceiling:
        raise RobotFileError(
            file, f"{key} = {gain:g} {unit} exceeds {ceiling:g}, the most the AK80 frame carries"
        )
    return gain


def _scale(file: Path | None, value: Any) -> float:
    scale = _float(file, "torque_scale", value)
    if not 0.0 < scale <= 1.0:
        raise RobotFileError(file, f"torque_scale = {scale:g}: expected a number in (0, 1]")
    return scale


def _offset(file: Path | None, index: int, value: Any, model: str, firmware: str) -> float:
    offset = _float(file, f"joints[{index}].zero_offset_rad", value)
    max_p = MOTOR_FIRMWARE[model][firmware]
    if abs(offset) >= max_p:
        raise RobotFileError(
            file,
            f"joints[{index}].zero_offset_rad = {offset:g} rad is outside the position range "
            f"(-{max_p:g}, {max_p:g}) rad of {model} firmware {firmware}",
        )
    return offset


def _can(file: Path, table: dict[str, Any]) -> CanSettings:
    _known(file, "can", table, _CAN_KEYS)
    interface = _string(file, "can.interface", table.get("interface"))
    channel = table.get("channel", "")
    if not isinstance(channel, str):
        raise RobotFileError(file, f"can.channel = {channel!r}: expected a string ('' for none)")
    bitrate = _int(file, "can.bitrate", table.get("bitrate", _MAX_BITRATE))
    if not 10_000 <= bitrate <= _MAX_BITRATE:
        raise RobotFileError(
            file,
            f"can.bitrate = {bitrate} bit/s: expected 10000..{_MAX_BITRATE} (AK80s: 1000000)",
        )
    return CanSettings(interface, channel.strip() or None, bitrate)


def _joint(file: Path, index: int, table: dict[str, Any]) -> JointMotor:
    where = f"joints[{index}]"
    _known(file, where, table, _JOINT_KEYS)
    for key in _JOINT_KEYS:
        if key not in table and key not in _OPTIONAL_JOINT_KEYS:
            raise RobotFileError(file, f"{where}.{key} is missing")
    name = _string(file, f"{where}.name", table["name"])
    motor_id = _int(file, f"{where}.motor_id", table["motor_id"])
    if not 1 <= motor_id <= 0xFF:
        raise RobotFileError(
            file,
            f"{where}.motor_id = {motor_id} ({name}) is outside 1..255 (a reply carries its "
            "motor's id in one byte)",
        )
    model = _string(file, f"{where}.model", table["model"])
    if model not in MOTOR_FIRMWARE:
        raise RobotFileError(
            file, f"{where}.model = {model!r}: expected one of {', '.join(MOTOR_FIRMWARE)}"
        )
    firmware = _string(file, f"{where}.firmware", table["firmware"])
    if firmware not in MOTOR_FIRMWARE[model]:
        raise RobotFileError(
            file,
            f"{where}.firmware = {firmware!r}: {model} has the tables "
            f"{', '.join(MOTOR_FIRMWARE[model])}",
        )
    direction = _int(file, f"{where}.direction", table["direction"])
    if direction not in (1, -1):
        raise RobotFileError(file, f"{where}.direction = {direction}: expected 1 or -1")
    offset = _offset(file, index, table["zero_offset_rad"], model, firmware)
    lo = _float(file, f"{where}.min_q_rad", table["min_q_rad"])
    hi = _float(file, f"{where}.max_q_rad", table["max_q_rad"])
    if not lo < hi:
        raise RobotFileError(
            file, f"{where}: min_q_rad = {lo:g} must be below max_q_rad = {hi:g} rad"
        )
    limits: list[float | None] = []
    for key in _OPTIONAL_JOINT_KEYS:
        value = table.get(key)
        if value is None:
            limits.append(None)
            continue
        number = _float(file, f"{where}.{key}", value)
        if not number > 0.0:
            raise RobotFileError(file, f"{where}.{key} = {number:g} ({name}) must be above 0")
        limits.append(number)
    return JointMotor(name, motor_id, model, firmware, direction, offset, lo, hi, *limits)


def _distinct_ids(file: Path | None, joints: Sequence[JointMotor]) -> None:
    seen: dict[int, int] = {}
    for i, j in enumerate(joints):
        if j.motor_id in seen:
            raise RobotFileError(
                file,
                f"joints[{i}].motor_id = {j.motor_id} ({j.name}) is also joints[{seen[j.motor_id]}]"
                "'s: every motor needs its own id",
            )
        seen[j.motor_id] = i


def _gains(file: Path, table: dict[str, Any]) -> Gains:
    _known(file, "gains", table, _GAIN_KEYS)
    for key in _GAIN_KEYS:
        if key not in table:
            raise RobotFileError(file, f"gains.{key} is missing")

    def vector(key: str, ceiling: float, unit: str) -> tuple[float, ...]:
        values = table[key]
        if not isinstance(values, list):
            raise RobotFileError(file, f"gains.{key} = {values!r}: expected a list, one per joint")
        return tuple(
            _gain(file, f"gains.{key}[{i}]", v, ceiling, unit) for i, v in enumerate(values)
        )

    return Gains(
        manual_kp_nm_rad=vector("manual_kp_nm_rad", _MAX_KP, "N m/rad"),
        manual_kd_nm_s_rad=vector("manual_kd_nm_s_rad", _MAX_KD, "N m s/rad"),
        hold_kp_nm_rad=_gain(
            file, "gains.hold_kp_nm_rad", table["hold_kp_nm_rad"], _MAX_KP, "N m/rad"
        ),
        hold_kd_nm_s_rad=_gain(
            file, "gains.hold_kd_nm_s_rad", table["hold_kd_nm_s_rad"], _MAX_KD, "N m s/rad"
        ),
    )


def _quote(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{escaped}"'


def _number(value: float) -> str:
    """A float as TOML that reads back to the same float (``repr`` round-trips)."""
    text = repr(float(value))
    return text if any(c in text for c in ".eEn") else f"{text}.0"
