"""``throwopt teleop``: the headless teleop client (mocap -> core -> CAN, plans over Zenoh).

Exit status: 0, or 3 (``throwopt.services.teleop.EXIT_SAFE_STATE``) when a motor fault brought
the client to its safe state; 2 for bad options (as every ``throwopt`` command)."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "teleop",
        help="the headless teleop client (plans over Zenoh, CAN via python-can)",
        description="Run the teleop client in real time: a mocap source, the client core with "
        "the Zenoh planner port, CAN output (default: the virtual bus with the simulated arm) "
        "and telemetry on throwopt/v1/telemetry/<name>.",
        epilog="Exit status: 0 after a run to its end; 3 when a motor fault brought the client "
        "to its safe state (HOLD or EXIT); 2 for bad options or input. The status on "
        "throwopt/v1/status/<name> is published at every change and every second.",
    )
    from throwopt.services.teleop import add_arguments

    add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from throwopt.services.teleop import run as run_teleop

    return run_teleop(args)
