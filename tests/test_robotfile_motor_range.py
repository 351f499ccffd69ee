"""A robot file whose joint range, through the joint's direction and zero offset, leaves its
motor's codec position range is refused before anything starts: one line, exit status 2, in
every program that reads the file for the arm (``check_motor_ranges``), so that no manual, hold
or parking command can be clamped by the codec. ``robot zero`` reads such a file still: it
replaces the offsets with the ones it measures."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from throwopt.cli import main
from throwopt.motors.ak80 import parameter_table
from throwopt.motors.bringup import check_motor_ranges
from throwopt.motors.mounting import MountedSimulator, Mounting
from throwopt.robot.robotfile import (
    RobotFile,
    RobotFileError,
    default_robot_file,
    read_robot_file,
    robot_file_text,
)
from throwopt.sim.physics import ArmSimulator
from throwopt.teleop.park import rest_pose

ELBOW = 3
#: One step of the codec's 16-bit position code over +-12.5 rad [rad].
P_LSB_RAD = 25.0 / 65535


@pytest.fixture(scope="module")
def default() -> RobotFile:
    return default_robot_file()


def _file(tmp_path: Path, default: RobotFile, name: str = "arm.toml", **elbow: Any) -> Path:
    """The default file with the elbow's joint entry changed as ``elbow`` says."""
    joint = dataclasses.replace(default.joints[ELBOW], **elbow)
    robot = dataclasses.replace(default, joints=(*default.joints[:ELBOW], joint))
    path = tmp_path / name
    path.write_text(robot_file_text(robot, folder=tmp_path))
    return path


def _cases(default: RobotFile) -> list[tuple[str, int, float, bool]]:
    """(firmware, direction, zero offset [rad], inside?) at both edges of the elbow's range,
    worked out here from the limits and the codec's range: ``p = d q + offset``, ``|p| <= P``."""
    lo, hi = default.joints[ELBOW].min_q_rad, default.joints[ELBOW].max_q_rad
    p = parameter_table("AK80-6", "V1.0.8").max_p_rad
    return [
        ("V1.0.8", 1, p - hi, True),  # q = hi lands on +P
        ("V1.0.8", 1, p - hi + 1e-6, False),
        ("V1.0.8", 1, -p - lo + 0.5, True),  # q = lo lands 0.5 rad inside -P
        ("V1.0.8", -1, hi - p, True),  # reversed: q = hi lands on -P
        ("V1.0.8", -1, hi - p - 1e-6, False),
        ("V1", 1, 50.0, parameter_table("AK80-6", "V1").max_p_rad >= 50.0 + hi),
    ]


def test_a_joint_range_off_its_motors_codec_range_is_refused(
    tmp_path: Path, default: RobotFile
) -> None:
    for k, (firmware, direction, offset, is_inside) in enumerate(_cases(default)):
        path = _file(
            tmp_path,
            default,
            f"case{k}.toml",
            firmware=firmware,
            direction=direction,
            zero_offset_rad=offset,
        )
        robot = read_robot_file(path)  # the reader alone takes it: the rule needs the codec
        if is_inside:
            assert check_motor_ranges(robot) is robot, (firmware, direction, offset)
            continue
        with pytest.raises(RobotFileError) as caught:
            check_motor_ranges(robot)
        message = str(caught.value)
        assert "\n" not in message
        assert message.startswith(f"{path}: joints[3] (elbow): motor range: limits"), message
        assert f"direction {direction:+d}" in message and "codec's +-12.5 rad" in message


@pytest.mark.parametrize(
    "argv",
    [
        ["robot", "check"],
        ["teleop", "--source", "synthetic", "--duration", "0.1"],
        ["serve", "planner", "--listen", "tcp/127.0.0.1:7941", "--realtime", "off"],
        ["plan", "--azimuth-deg", "0", "--elevation-deg", "10", "--speed-mps", "4"],
        ["simulate", "--synthetic", "0"],
        ["demo", "--out", "DIR", "--live-s", "1"],
    ],
    ids=lambda argv: " ".join(argv[:2]),
)
def test_every_program_refuses_it_in_one_line(
    argv: list[str], tmp_path: Path, default: RobotFile, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _file(tmp_path, default, zero_offset_rad=11.5)
    argv = [a.replace("DIR", str(tmp_path / "out")) for a in argv]
    assert main([*argv, "--robot", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{path}: joints[3] (elbow): motor range" in err[0], err
    assert not (tmp_path / "out").exists()  # the demo started nothing


def test_robot_zero_reads_such_a_file_and_writes_one_that_is_taken(
    simulated_motor_bus, tmp_path: Path, default: RobotFile, capsys: pytest.CaptureFixture[str]
) -> None:
    """The file says the elbow's motor is 11.5 rad off; the simulated arm, hanging at rest, has
    it 0.3 rad off. ``robot zero`` reads the file (its directions, models and limits are right),
    measures 0.3 rad and writes a file every program takes."""
    model = default.model
    mountings = (Mounting(), Mounting(), Mounting(), Mounting(1, 0.3))
    hanging = MountedSimulator(ArmSimulator(model, rest_pose(model), with_ball=False), mountings)
    rig = simulated_motor_bus(
        hanging, name="zero-repair", can_ids=model.arm.can_ids, models=list(model.actuators)
    )
    rig.motors.start()
    bad = _file(tmp_path, default, zero_offset_rad=11.5)
    out = tmp_path / "zeroed.toml"
    code = main(
        ["robot", "zero", "--robot", str(bad), "--can-interface", "virtual", "--can-channel",
         rig.channel, "--out", str(out), "--settle-s", "0.05", "--yes"]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    zeroed = check_motor_ranges(read_robot_file(out))
    offsets = [j.zero_offset_rad for j in zeroed.joints]
    assert offsets == pytest.approx([0.0, 0.0, 0.0, 0.3], abs=P_LSB_RAD), offsets
