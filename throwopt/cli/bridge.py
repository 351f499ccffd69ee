"""``throwopt bridge``: publish mocap ArmFrames on throwopt/v1/mocap/<operator>."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bridge",
        help="the mocap bridge: ArmFrames from a recording or NatNet onto Zenoh",
    )
    from throwopt.services.bridge import add_arguments

    add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from throwopt.services.bridge import run as run_bridge

    return run_bridge(args)
