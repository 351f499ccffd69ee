"""``throwopt robot init``, ``check`` and ``zero``: bring-up, before any torque.

``init`` writes the embedded robot configuration to ``--out`` (its comments kept, its URDF path
made relative to the new file's folder) as the start of your own; it never overwrites a file
unless ``--force``.

``check`` (:mod:`throwopt.motors.bringup`) opens the CAN bus of the robot configuration
(``--robot``; ``--can-interface``, ``--can-channel`` override it), asks every id of
``--scan-ids`` for its state with the exit-motor-mode frame (the motors stay limp), and prints
one row per joint: position, velocity, torque, temperature, error code, and what disagrees with
the configuration (its CAN ids, AK80 models, firmware tables, mountings and joint limits). Exit
status 0 only when every motor agrees; 1 when the check fails; 2 for a bus that cannot be opened
or a bad option or file.

``zero`` (:mod:`throwopt.motors.zeroing`), with the arm hanging still at the reference pose
(``--pose hanging``, the default, or ``zero``, the URDF's zero), reads every motor the same way,
shows the zero offsets it would write, asks for confirmation (``--yes``: not) and writes the
configuration with them to ``--out`` (the input only if ``--out`` names it). Exit status 0 when
written; 1 when it refuses (a motor missing, moving or reporting an error) or is not confirmed;
2 for a bad option or file.

``--can-interface virtual`` without a channel talks to a simulated arm of its own (the
simulated AK80s of ``teleop``, hanging at rest, mounted as the configuration says): what a
good bus looks like. With a channel, it talks to whatever answers on that virtual channel.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.errors import ConfigError
from throwopt.jsonio import check_output_path, write_json
from throwopt.motors.bringup import check_motor_ranges, check_motors, joint_specs
from throwopt.motors.zeroing import ZeroingRefusedError, measure_zero_offsets
from throwopt.options import option_type
from throwopt.robot.robotfile import (
    DEFAULT_ROBOT_FILE,
    RobotFile,
    read_robot_file,
    robot_file_text,
    robot_from_options,
)
from throwopt.services.arm import open_can_bus

__all__ = ["add_parser", "add_robot_argument", "robot_from_args", "run", "run_init", "run_zero"]

_timeout_ms = option_type(float, lambda v: 1.0 <= v <= 5000.0, "1-5000 ms", "a time [ms]")

#: What ``--robot`` says in every command's ``--help``.
ROBOT_HELP = (
    "the robot configuration file (TOML, docs/real-arm.md): URDF, CAN bus, each joint's motor "
    "id, model, firmware, direction, zero offset and limits, gains, torque scale "
    "(default: the embedded agile arm, throwopt/data/robot/default.toml)"
)


def add_robot_argument(parser: argparse.ArgumentParser, *, overrides: str = "") -> None:
    """``--robot ROBOT.toml``; ``overrides`` names the flags of this command that override the
    file (said in ``--help``)."""
    extra = f"; {overrides} on the command line override the file's" if overrides else ""
    parser.add_argument("--robot", default=None, metavar="ROBOT.toml", help=ROBOT_HELP + extra)


def robot_from_args(args: argparse.Namespace, *, motor_ranges: bool = True) -> RobotFile:
    """The robot of ``--robot`` with the overriding flags this command has and was given,
    refused when a joint's limits reach outside its motor's codec position range
    (``check_motor_ranges``; ``motor_ranges=False``: not, for ``robot zero``, which replaces
    the offsets and checks the new ones)."""
    robot = robot_from_options(
        getattr(args, "robot", None),
        urdf=getattr(args, "urdf", None),
        can_interface=getattr(args, "can_interface", None),
        can_channel=getattr(args, "can_channel", None),
        torque_scale=getattr(args, "torque_scale", None),
    )
    return check_motor_ranges(robot) if motor_ranges else robot


def _ids(text: str) -> list[int]:
    ids: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi or lo)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected ids like 1-8 or 1,2,3") from None
        if not 1 <= first <= last <= 0x7FF:
            raise argparse.ArgumentTypeError(f"{text!r}: ids must lie in 1..2047")
        ids.extend(range(first, last + 1))
    return ids


def _bus_arguments(parser: argparse.ArgumentParser) -> None:
    add_robot_argument(parser, overrides="--can-interface and --can-channel")
    parser.add_argument(
        "--can-interface",
        default=None,
        help="python-can interface (default: the file's; the embedded one: virtual)",
    )
    parser.add_argument(
        "--can-channel", default=None, help="python-can channel, e.g. can0 (default: the file's)"
    )
    parser.add_argument(
        "--timeout-ms", type=_timeout_ms, default=50.0, help="wait for the replies (default 50)"
    )


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("robot", help="bring-up of the real arm (robot check, zero)")
    commands = parser.add_subparsers(dest="robot_command", metavar="COMMAND", required=True)
    paragraphs = __doc__.split("\n\n") if __doc__ else ["", "", "", ""]
    init = commands.add_parser(
        "init",
        help="write the embedded robot configuration to a file of your own",
        description=paragraphs[1],
    )
    init.add_argument("--out", required=True, metavar="ROBOT.toml", help="the new file")
    init.add_argument("--force", action="store_true", help="overwrite an existing file")
    init.set_defaults(func=run_init)
    check = commands.add_parser(
        "check",
        help="find each motor and read its state without enabling torque",
        description=paragraphs[2],
    )
    _bus_arguments(check)
    check.add_argument(
        "--scan-ids", type=_ids, default=list(range(1, 9)), help="ids to ask (default 1-8)"
    )
    check.add_argument("--json", default=None, metavar="OUT", help="the report as JSON")
    check.set_defaults(func=run)
    zero = commands.add_parser(
        "zero",
        help="measure each motor's zero offset at the hanging pose and write them to a new file",
        description=paragraphs[3],
    )
    _bus_arguments(zero)
    zero.add_argument(
        "--out", required=True, metavar="NEW.toml", help="where the configuration is written"
    )
    zero.add_argument(
        "--pose",
        choices=("hanging", "zero"),
        default="hanging",
        help="where the arm is: hanging still (default; throwopt.teleop.park.rest_pose) or "
        "held at the URDF's zero",
    )
    zero.add_argument("--yes", action="store_true", help="write without asking")
    zero.add_argument(
        "--settle-s",
        type=option_type(float, lambda v: 0.05 <= v <= 10.0, "0.05-10 s", "a time [s]"),
        default=0.2,
        help="time between the two reads that must agree (default 0.2)",
    )
    zero.add_argument("--json", default=None, metavar="OUT", help="the offsets as JSON")
    zero.set_defaults(func=run_zero)


@contextlib.contextmanager
def _simulated_arm(robot: RobotFile) -> Iterator[str]:
    """The simulated AK80s of ``teleop`` on a virtual channel of their own, hanging at rest,
    mounted as ``robot`` says."""
    import can

    from throwopt.motors.mounting import MountedSimulator, mountings
    from throwopt.sim.motors import SimulatedMotors
    from throwopt.sim.physics import ArmSimulator
    from throwopt.teleop.park import rest_pose

    model = robot.model
    channel = f"throwopt-robot-check-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    q0 = rest_pose(model)  # hanging, as a powered-down arm does
    mounted = mountings(model.arm.motor_directions, model.arm.zero_offsets_rad, model.nv)
    motors = SimulatedMotors(
        bus,
        MountedSimulator(ArmSimulator(model, q0, with_ball=False), mounted),
        can_ids=robot.can_ids,
        models=[j.model for j in robot.joints],
        table=[j.firmware for j in robot.joints],
    )
    motors.start()
    try:
        yield channel
    finally:
        motors.stop()
        bus.shutdown()


@contextlib.contextmanager
def _bus(robot: RobotFile) -> Iterator[Any]:
    with contextlib.ExitStack() as stack:
        interface, channel = robot.can.interface, robot.can.channel
        if interface == "virtual" and channel is None:
            channel = stack.enter_context(_simulated_arm(robot))
            print(f"talking to a simulated arm (virtual channel {channel})")
        bus: Any = open_can_bus(interface, channel, bitrate=robot.can.bitrate)
        stack.callback(bus.shutdown)
        yield bus


def run_init(args: argparse.Namespace) -> int:
    """``throwopt robot init`` (module docstring)."""
    out = Path(args.out)
    check_output_path(str(out), what="--out")
    if out.exists() and not args.force:
        raise ConfigError(f"--out {out} exists: give another file, or --force to overwrite it")
    if out.resolve() == DEFAULT_ROBOT_FILE.resolve():
        raise ConfigError(f"--out {out} is the embedded default itself")
    default = read_robot_file(DEFAULT_ROBOT_FILE)
    urdf = Path(os.path.relpath(default.urdf_path, out.resolve().parent)).as_posix()
    text, count = re.subn(
        r"^urdf = .*$", f"urdf = {json.dumps(urdf)}", DEFAULT_ROBOT_FILE.read_text(), flags=re.M
    )
    if count != 1:  # the embedded file is ours: this is a bug, said as one
        raise ConfigError(f"{DEFAULT_ROBOT_FILE}: expected one urdf line, found {count}")
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"--out {out}: {exc.strerror}") from exc
    read_robot_file(out)  # what was written reads back
    print(f"wrote {out}: set [can] and each [[joints]] for your arm (docs/real-arm.md)")
    return 0


def run(args: argparse.Namespace) -> int:
    robot = robot_from_args(args)
    with _bus(robot) as bus:
        report = check_motors(
            bus, joint_specs(robot), scan_ids=args.scan_ids, timeout_s=args.timeout_ms / 1e3
        )
    print(report.table())
    write_json(args.json, report.to_json())
    return 0 if report.is_ok else 1


def run_zero(args: argparse.Namespace) -> int:
    """``throwopt robot zero`` (module docstring)."""
    robot = robot_from_args(args, motor_ranges=False)  # the offsets it measures are checked
    out = Path(args.out)
    check_output_path(str(out), what="--out")
    if out.resolve() == DEFAULT_ROBOT_FILE.resolve():
        raise ConfigError(f"--out {out} is the embedded default: write the offsets to a copy")
    if args.pose == "hanging":
        from throwopt.teleop.park import rest_pose

        reference = rest_pose(robot.model)
    else:
        reference = np.zeros(robot.model.nv)
        for j, lo, hi in zip(
            robot.joints, robot.model.min_q_rad, robot.model.max_q_rad, strict=True
        ):
            if not lo <= 0.0 <= hi:
                raise ConfigError(
                    f"--pose zero: {j.name}'s zero lies outside its limits [{lo:g}, {hi:g}] rad, "
                    "where the arm cannot be held: zero at --pose hanging"
                )
    with _bus(robot) as bus:
        try:
            reading = measure_zero_offsets(
                bus,
                joint_specs(robot),
                reference,
                settle_s=args.settle_s,
                timeout_s=args.timeout_ms / 1e3,
            )
        except ZeroingRefusedError as exc:
            print(f"throwopt robot zero: refused: {exc}", file=sys.stderr)
            return 1
    print(reading.table())
    zeroed = robot.with_zero_offsets(reading.zero_offsets_rad)
    if not args.yes and not _confirm(f"write these offsets to {out}? [y/N] "):
        print("throwopt robot zero: not written", file=sys.stderr)
        return 1
    text = robot_file_text(zeroed, folder=out.resolve().parent)
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"--out {out}: {exc.strerror}") from exc
    read_robot_file(out)  # what was written reads back
    print(f"wrote {out}")
    write_json(
        args.json,
        {
            "out": str(out),
            "pose": args.pose,
            "reference_q_rad": list(reading.reference_q_rad),
            "motor_position_rad": list(reading.motor_position_rad),
            "zero_offsets_rad": list(reading.zero_offsets_rad),
        },
    )
    return 0


def _confirm(question: str) -> bool:
    """Whether the operator answers yes (no terminal to ask: no)."""
    try:
        answer = input(question)
    except EOFError:
        return False
    return answer.strip().lower() in ("y", "yes")
