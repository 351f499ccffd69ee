"""The robot configuration file (``throwopt.robot.robotfile``): the embedded default is today's
arm, every mistake is one line naming the key (exit 2 on the command line), flags override the
file, and what ``robot_file_text`` writes reads back the same."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from throwopt.cli import main
from throwopt.motors.ak80 import FIRMWARE_VERSIONS, MOTOR_MODELS, parameter_table
from throwopt.motors.driver import DEFAULT_CAN_IDS, DEFAULT_MODELS
from throwopt.robot.config import DEFAULT_URDF
from throwopt.robot.model import load_model
from throwopt.robot.robotfile import (
    DEFAULT_ROBOT_FILE,
    MOTOR_FIRMWARE,
    RobotFileError,
    default_robot_file,
    read_robot_file,
    robot_file_text,
    robot_from_options,
)
from throwopt.teleop.config import ClientConfig

DEFAULT_TEXT = DEFAULT_ROBOT_FILE.read_text()


@pytest.fixture(scope="module")
def default():
    return default_robot_file()


def _write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    """``text`` as a robot file beside a copy of the arm's URDF (the default's path rewritten)."""
    urdf = tmp_path / "arm.urdf"
    if not urdf.exists():
        urdf.write_text(DEFAULT_URDF.read_text())
    path = tmp_path / name
    path.write_text(text.replace('"agile_arm.urdf"', '"arm.urdf"'))
    return path


def _joint_block(text: str, index: int) -> tuple[int, int]:
    """Start and end of the ``index``-th ``[[joints]]`` table in ``text``."""
    starts = [m.start() for m in re.finditer(r"^\[\[joints\]\]$", text, flags=re.M)]
    end = starts[index + 1] if index + 1 < len(starts) else text.index("[gains]")
    return starts[index], end


def _set_in_joint(text: str, index: int, key: str, value: str) -> str:
    start, end = _joint_block(text, index)
    block = re.sub(rf"^{key} = .*$", f"{key} = {value}", text[start:end], count=1, flags=re.M)
    return text[:start] + block + text[end:]


# ---------------------------------------------------------------------- the default


def test_the_default_is_the_arm_throwopt_runs_without_a_file(default) -> None:
    today = load_model()
    model = default.model
    assert model.urdf_path == today.urdf_path
    assert model.joint_names == today.joint_names
    assert model.arm.can_ids == today.arm.can_ids == DEFAULT_CAN_IDS
    assert model.actuators == today.actuators == DEFAULT_MODELS
    for name in ("min_q_rad", "max_q_rad", "max_dq_rad_s", "max_tau_nm", "armature_kgm2"):
        assert np.array_equal(getattr(model, name), getattr(today, name)), name
    assert model.has_urdf_limits
    assert model.arm.motor_directions == (1, 1, 1, 1)
    assert model.arm.zero_offsets_rad == (0.0, 0.0, 0.0, 0.0)
    assert model.arm.firmware == ("V1.0.8",) * 4
    client = ClientConfig()
    assert default.gains.manual_kp_nm_rad == client.manual_kp_nm_rad
    assert default.gains.manual_kd_nm_s_rad == client.manual_kd_nm_s_rad
    assert default.gains.hold_kp_nm_rad == client.hold_kp_nm_rad
    assert default.gains.hold_kd_nm_s_rad == client.hold_kd_nm_s_rad
    assert (default.can.interface, default.can.channel) == ("virtual", None)
    assert default.can.bitrate == 1_000_000 and default.torque_scale == 1.0


def test_the_default_is_package_data() -> None:
    text = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    patterns = tomllib.loads(text)["tool"]["setuptools"]["package-data"]["throwopt"]
    relative = DEFAULT_ROBOT_FILE.relative_to(Path(__file__).parents[1] / "throwopt")
    assert any(relative.match(p) for p in patterns), patterns


def test_the_firmware_tables_named_are_the_codecs() -> None:
    assert set(MOTOR_FIRMWARE) == set(MOTOR_MODELS)
    for model in MOTOR_MODELS:
        have = {fw for fw in FIRMWARE_VERSIONS if _has_table(model, fw)}
        assert set(MOTOR_FIRMWARE[model]) == have, model
        for fw, max_p in MOTOR_FIRMWARE[model].items():
            assert parameter_table(model, fw).max_p_rad == max_p, (model, fw)


def _has_table(model: str, firmware: str) -> bool:
    try:
        parameter_table(model, firmware)
    except ValueError:
        return False
    return True


def test_what_is_written_reads_back_the_same(default, tmp_path: Path) -> None:
    offsets = [0.5, -1.25, 1e-3, -2.0 / 3.0]
    zeroed = default.with_zero_offsets(offsets)
    folder = tmp_path / "deeper" / "still"
    folder.mkdir(parents=True)
    path = folder / "zeroed.toml"
    path.write_text(robot_file_text(zeroed, folder=folder))
    back = read_robot_file(path)
    assert back.urdf_path == default.urdf_path  # relative to the new folder, found again
    assert [j.zero_offset_rad for j in back.joints] == offsets  # exactly: repr round-trips
    assert back.joints[1:] != default.joints[1:]
    assert back.model.arm.zero_offsets_rad == tuple(offsets)
    assert (back.can, back.gains, back.torque_scale) == (
        default.can,
        default.gains,
        default.torque_scale,
    )


# ---------------------------------------------------------------------- mistakes, one line each


def _error(tmp_path: Path, text: str) -> str:
    path = _write(tmp_path, text)
    with pytest.raises(RobotFileError) as info:
        read_robot_file(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path)), message
    return message


def test_a_duplicate_motor_id(tmp_path: Path) -> None:
    message = _error(tmp_path, _set_in_joint(DEFAULT_TEXT, 2, "motor_id", "2"))
    assert "joints[2].motor_id = 2 (shoulder_yaw) is also joints[1]'s" in message


@pytest.mark.parametrize("bad", ["0", "256", "-3"])
def test_a_motor_id_out_of_range(tmp_path: Path, bad: str) -> None:
    message = _error(tmp_path, _set_in_joint(DEFAULT_TEXT, 0, "motor_id", bad))
    assert f"joints[0].motor_id = {bad} (shoulder_pitch) is outside 1..255" in message


def test_a_missing_urdf(tmp_path: Path) -> None:
    text = DEFAULT_TEXT.replace('"agile_arm.urdf"', '"nowhere/arm.urdf"')
    message = _error(tmp_path, text)
    assert "urdf = 'nowhere/arm.urdf': no such file" in message
    assert str(tmp_path / "nowhere" / "arm.urdf") in message  # relative to the file's folder


@pytest.mark.parametrize(
    ("key", "value", "bound"),
    [("max_q_rad", "3.3", "[-1, 3.2]"), ("min_q_rad", "-1.01", "[-1, 3.2]")],
)
def test_a_limit_outside_the_urdfs(tmp_path: Path, key: str, value: str, bound: str) -> None:
    message = _error(tmp_path, _set_in_joint(DEFAULT_TEXT, 0, key, value))
    assert f"joints[0].{key} = {value} rad (shoulder_pitch) is outside the URDF's" in message
    assert bound in message


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("hold_kp_nm_rad = -1.0", "gains.hold_kp_nm_rad = -1 N m/rad is negative"),
        (
            "manual_kd_nm_s_rad = [2.0, -0.5, 1.0, 1.0]",
            "gains.manual_kd_nm_s_rad[1] = -0.5 N m s/rad is negative",
        ),
    ],
)
def test_a_negative_gain(tmp_path: Path, line: str, expected: str) -> None:
    key = line.split(" = ")[0]
    text = re.sub(rf"^{re.escape(key)} = .*$", line, DEFAULT_TEXT, flags=re.M)
    assert _error(tmp_path, text).endswith(expected + ": a gain is >= 0")


def test_an_unknown_key(tmp_path: Path) -> None:
    text = _set_in_joint(DEFAULT_TEXT, 3, "direction", "1\ndirecton = -1")
    message = _error(tmp_path, text)
    assert "unknown key 'joints[3].directon'; the keys here are: name, motor_id" in message
    top = _error(
        tmp_path, DEFAULT_TEXT.replace("torque_scale = 1.0", "torque_scale = 1.0\nspeed = 2")
    )
    assert "unknown key 'speed'" in top


@pytest.mark.parametrize("version", ["2", '"1"', "0", "1.0", "true"])
def test_a_wrong_version(tmp_path: Path, version: str) -> None:
    message = _error(tmp_path, DEFAULT_TEXT.replace("version = 1", f"version = {version}"))
    assert "this throwopt reads robot files of version 1" in message


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (
            lambda t: _set_in_joint(t, 1, "direction", "0"),
            "joints[1].direction = 0: expected 1 or -1",
        ),
        (lambda t: _set_in_joint(t, 3, "firmware", '"V3"'), "AK80-6 has the tables V1.0.8, V1"),
        (lambda t: _set_in_joint(t, 0, "model", '"AK70-10"'), "expected one of AK80-6, AK80-9"),
        (lambda t: _set_in_joint(t, 0, "zero_offset_rad", "13.0"), "outside the position range"),
        (lambda t: _set_in_joint(t, 2, "name", '"wrist"'), "the URDF's joint 2 is 'shoulder_yaw'"),
        (lambda t: _set_in_joint(t, 3, "min_q_rad", "2.6"), "must be below max_q_rad = 2.6"),
        (lambda t: t.replace("torque_scale = 1.0", "torque_scale = 0.0"), "in (0, 1]"),
        (lambda t: t.replace("bitrate = 1000000", "bitrate = 2000000"), "can.bitrate = 2000000"),
        (lambda t: t[: _joint_block(t, 3)[0]] + t[_joint_block(t, 3)[1] :], "3 [[joints]] but"),
        (lambda t: t.replace("version = 1", "version = 1\nversion = 1"), "not valid TOML"),
        (lambda t: t.replace("hold_kd_nm_s_rad = 1.0", ""), "gains.hold_kd_nm_s_rad is missing"),
    ],
)
def test_other_mistakes(tmp_path: Path, edit, expected: str) -> None:
    assert expected in _error(tmp_path, edit(DEFAULT_TEXT))


def test_a_narrower_limit_and_another_motor_reach_the_model(tmp_path: Path) -> None:
    text = _set_in_joint(DEFAULT_TEXT, 0, "max_q_rad", "2.5")
    text = _set_in_joint(text, 2, "model", '"AK80-6"')
    robot = read_robot_file(_write(tmp_path, text))
    assert robot.model.max_q_rad[0] == 2.5 and robot.model.min_q_rad[0] == -1.0
    assert robot.model.actuators[2] == "AK80-6"
    assert robot.model.max_tau_nm[2] == 12.0  # the AK80-6's peak, not the URDF's 18
    assert not robot.model.has_urdf_limits


# ---------------------------------------------------------------------- flags over the file


def test_flags_override_the_file(tmp_path: Path) -> None:
    text = DEFAULT_TEXT.replace('interface = "virtual"', 'interface = "socketcan"')
    text = text.replace('channel = ""', 'channel = "can1"').replace(
        "torque_scale = 1.0", "torque_scale = 0.3"
    )
    path = _write(tmp_path, text)
    robot = robot_from_options(path)
    assert (robot.can.interface, robot.can.channel, robot.torque_scale) == (
        "socketcan",
        "can1",
        0.3,
    )
    over = robot_from_options(path, can_interface="virtual", can_channel="x", torque_scale=0.5)
    assert (over.can.interface, over.can.channel, over.torque_scale) == ("virtual", "x", 0.5)
    assert robot_from_options(path, can_channel="can0").can.interface == "socketcan"
    assert math.isclose(robot_from_options(None).torque_scale, 1.0)


def test_the_command_line_says_a_bad_file_in_one_line(tmp_path: Path, capsys) -> None:
    path = _write(tmp_path, _set_in_joint(DEFAULT_TEXT, 1, "motor_id", "1"))
    for argv in (
        ["robot", "check", "--robot", str(path)],
        [
            "plan",
            "--robot",
            str(path),
            "--azimuth-deg",
            "0",
            "--elevation-deg",
            "20",
            "--speed-mps",
            "3",
        ],
        ["simulate", "--synthetic", "1", "--robot", str(path)],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "joints[1].motor_id = 1" in err[0], (argv, err)
    assert main(["robot", "check", "--robot", str(tmp_path / "none.toml")]) == 2
    assert "no such robot configuration file" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("command", "flags"),
    [
        (["teleop"], ("--can-interface", "--can-channel", "--torque-scale")),
        (["serve", "planner"], ()),
        (["plan"], ("--actuators", "--torque-limit-nm")),
        (["simulate"], ()),
        (["demo"], ()),
        (["replay-can"], ()),
        (["robot", "check"], ("--can-interface", "--can-channel")),
        (["robot", "zero"], ("--can-interface", "--can-channel")),
    ],
)
def test_every_command_takes_robot_and_says_what_overrides_it(
    command: list[str], flags: tuple[str, ...], capsys
) -> None:
    with pytest.raises(SystemExit):
        main([*command, "--help"])
    out = capsys.readouterr().out
    start = out.index("\n  --robot ROBOT.toml") + 1
    end = out.find("\n  -", start)
    robot_help = " ".join(out[start : None if end < 0 else end].split())
    assert "docs/real-arm.md" in robot_help, robot_help
    if flags:
        assert "override the file's" in robot_help, robot_help
    for flag in flags:
        assert flag in robot_help, (flag, robot_help)


def test_the_real_arm_page_documents_every_key_and_error_code() -> None:
    from throwopt.motors.ak80 import ERROR_CODE_NAMES
    from throwopt.robot import robotfile

    page = (Path(__file__).parents[1] / "docs" / "real-arm.md").read_text()
    keys = (
        *robotfile._TOP_KEYS,
        *robotfile._CAN_KEYS,
        *robotfile._JOINT_KEYS,
        *robotfile._GAIN_KEYS,
    )
    for key in keys:
        assert re.search(rf"\b{key}\b", page), key
    for code, name in ERROR_CODE_NAMES.items():
        if code:
            assert f"{code} {name}" in page, name
    for status in ("| 0 |", "| 1 |", "| 2 |", "| 3 |", "| 130 |"):
        assert status in page, status
    assert "ip link set can0 up type can bitrate 1000000" in page


def test_init_writes_a_copy_that_reads_as_the_default(default, tmp_path: Path, capsys) -> None:
    out = tmp_path / "mine" / "arm.toml"
    assert main(["robot", "init", "--out", str(out)]) == 0
    text = out.read_text()
    assert "# one [[joints]] per URDF joint" in text  # the comments are kept
    mine = read_robot_file(out)
    assert mine.urdf_path == default.urdf_path  # found from the new folder
    assert (mine.joints, mine.can, mine.gains) == (default.joints, default.can, default.gains)
    capsys.readouterr()
    out.write_text("# mine\n")
    assert main(["robot", "init", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == "# mine\n"
    assert main(["robot", "init", "--out", str(out), "--force"]) == 0
    assert read_robot_file(out).joints == default.joints


def test_an_urdf_flag_must_still_fit_the_joints(default, tmp_path: Path) -> None:
    same = robot_from_options(None, urdf=str(DEFAULT_URDF))
    assert same.urdf_path == DEFAULT_URDF.resolve() and same.joints == default.joints
    other = tmp_path / "other.urdf"
    other.write_text(DEFAULT_URDF.read_text().replace('name="elbow"', 'name="knee"'))
    with pytest.raises(RobotFileError, match=r"joints\[3\]\.name = 'elbow': the URDF's joint 3"):
        robot_from_options(None, urdf=str(other))
    with pytest.raises(RobotFileError, match=r"^--urdf .*nowhere\.urdf: no such file$"):
        robot_from_options(None, urdf=str(tmp_path / "nowhere.urdf"))


def _add_in_joint(text: str, index: int, line: str) -> str:
    start, end = _joint_block(text, index)
    block = text[start:end].rstrip("\n") + f"\n{line}\n\n"
    return text[:start] + block + text[end:]


def test_a_joints_torque_and_velocity_limits_reach_the_model(tmp_path: Path) -> None:
    """``max_tau_nm`` / ``max_dq_rad_s`` on a joint are the limits the planner and the checks
    use (``RobotModel.max_tau_nm``); the other joints keep their actuator's figures, and the file
    written from it reads back the same."""
    nominal = load_model()
    text = _add_in_joint(DEFAULT_TEXT, 2, "max_tau_nm = 9.0")
    text = _add_in_joint(text, 3, "max_dq_rad_s = 20.0")
    robot = read_robot_file(_write(tmp_path, text))
    expected_tau = nominal.max_tau_nm.copy()
    expected_tau[2] = 9.0
    expected_dq = nominal.max_dq_rad_s.copy()
    expected_dq[3] = 20.0
    np.testing.assert_array_equal(robot.model.max_tau_nm, expected_tau)
    np.testing.assert_array_equal(robot.model.max_dq_rad_s, expected_dq)
    again_path = tmp_path / "again.toml"
    again_path.write_text(robot_file_text(robot, folder=tmp_path))
    again = read_robot_file(again_path)
    np.testing.assert_array_equal(again.model.max_tau_nm, expected_tau)
    np.testing.assert_array_equal(again.model.max_dq_rad_s, expected_dq)


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("max_tau_nm = 30.0", "max_tau_nm"),  # above the AK80-9's peak
        ("max_tau_nm = -1.0", "must be above 0"),
        ("max_dq_rad_s = 0.0", "must be above 0"),
    ],
)
def test_a_joint_limit_the_actuator_cannot_give(tmp_path: Path, line: str, expected: str) -> None:
    message = _error(tmp_path, _add_in_joint(DEFAULT_TEXT, 2, line))
    assert expected in message and "shoulder_yaw" in message, message
