"""``throwopt robot check``: bring-up, before any torque (:mod:`throwopt.motors.bringup`).

It opens the CAN bus (``--can-interface``, ``--can-channel``), asks every id of ``--scan-ids``
for its state with the exit-motor-mode frame (the motors stay limp), and prints one row per
joint: position, velocity, torque, temperature, error code, and what disagrees with the
robot model (its CAN ids, AK80 models and joint limits). Exit status 0 only when every motor
agrees; 1 when the check fails; 2 for a bus that cannot be opened or a bad option.

``--can-interface virtual`` without ``--can-channel`` checks a simulated arm of its own (the
simulated AK80s of ``teleop``, hanging at rest): what a good bus looks like. With a channel,
it checks whatever answers on that virtual channel.
"""

from __future__ import annotations

import argparse
import contextlib
import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np

from throwopt.jsonio import write_json
from throwopt.motors.bringup import JointSpec, check_motors
from throwopt.options import option_type
from throwopt.robot.model import RobotModel, load_model
from throwopt.services.arm import open_can_bus

__all__ = ["add_parser", "run"]

_timeout_ms = option_type(float, lambda v: 1.0 <= v <= 5000.0, "1-5000 ms", "a time [ms]")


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


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("robot", help="bring-up of the real arm (robot check)")
    commands = parser.add_subparsers(dest="robot_command", metavar="COMMAND", required=True)
    check = commands.add_parser(
        "check",
        help="find each motor and read its state without enabling torque",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    check.add_argument("--can-interface", default="virtual", help="python-can interface")
    check.add_argument("--can-channel", default=None, help="python-can channel (e.g. can0)")
    check.add_argument(
        "--scan-ids", type=_ids, default=list(range(1, 9)), help="ids to ask (default 1-8)"
    )
    check.add_argument(
        "--timeout-ms", type=_timeout_ms, default=50.0, help="wait for the replies (default 50)"
    )
    check.add_argument("--json", default=None, metavar="OUT", help="the report as JSON")
    check.set_defaults(func=run)


@contextlib.contextmanager
def _simulated_arm(model: RobotModel) -> Iterator[str]:
    """The simulated AK80s of ``teleop`` on a virtual channel of their own, hanging at rest."""
    import can

    from throwopt.sim.motors import SimulatedMotors
    from throwopt.sim.physics import ArmSimulator

    channel = f"throwopt-robot-check-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    q0 = np.clip(np.zeros(model.nv), model.min_q_rad, model.max_q_rad)
    motors = SimulatedMotors(
        bus,
        ArmSimulator(model, q0, with_ball=False),
        can_ids=model.arm.can_ids,
        models=[a or "AK80-9" for a in model.actuators],
    )
    motors.start()
    try:
        yield channel
    finally:
        motors.stop()
        bus.shutdown()


def _joints(model: RobotModel) -> list[JointSpec]:
    return [
        JointSpec(
            model.joint_names[j],
            int(model.arm.can_ids[j]),
            model.actuators[j] or "AK80-9",
            float(model.min_q_rad[j]),
            float(model.max_q_rad[j]),
        )
        for j in range(model.nv)
    ]


def run(args: argparse.Namespace) -> int:
    model = load_model()
    with contextlib.ExitStack() as stack:
        channel = args.can_channel
        if args.can_interface == "virtual" and channel is None:
            channel = stack.enter_context(_simulated_arm(model))
            print(f"checking a simulated arm (virtual channel {channel})")
        bus: Any = open_can_bus(args.can_interface, channel)
        stack.callback(bus.shutdown)
        report = check_motors(
            bus, _joints(model), scan_ids=args.scan_ids, timeout_s=args.timeout_ms / 1e3
        )
    print(report.table())
    write_json(args.json, report.to_json())
    return 0 if report.is_ok else 1
