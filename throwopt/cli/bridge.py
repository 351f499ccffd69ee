"""``throwopt bridge``: publish mocap ArmFrames on throwopt/v1/mocap/<operator>."""

from __future__ import annotations

import argparse

from throwopt.net.transport import add_zenoh_arguments
from throwopt.options import non_negative_int, positive_float
from throwopt.services.mocap import NATNET_UP_AXIS_ROTATIONS
from throwopt.services.natnet import DEFAULT_COMMAND_PORT


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bridge",
        help="the mocap bridge: ArmFrames from a recording or NatNet onto Zenoh",
    )
    add_arguments(parser)
    parser.set_defaults(func=run)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``throwopt bridge``."""
    add_zenoh_arguments(parser, default_connect=("tcp/127.0.0.1:7447",))
    parser.add_argument("--operator", default="operator", help="key segment of the operator")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--recording", metavar="CSV", help="replay this recording in real time")
    source.add_argument(
        "--synthetic", type=non_negative_int, metavar="SEED", help="synthetic throws"
    )
    source.add_argument(
        "--natnet-server", metavar="HOST", help="OptiTrack Motive's address (NatNet, unicast)"
    )
    parser.add_argument("--loop", action="store_true", help="replay the recording forever")
    natnet = parser.add_argument_group("NatNet (with --natnet-server)")
    natnet.add_argument(
        "--natnet-port", type=int, default=DEFAULT_COMMAND_PORT, help="Motive's command port"
    )
    natnet.add_argument(
        "--natnet-local",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="this machine's address on Motive's network (default 127.0.0.1)",
    )
    natnet.add_argument(
        "--natnet-bodies",
        default="1,2,3",
        metavar="UA,FA,HAND",
        help="rigid body ids of the upper arm, forearm and hand (default 1,2,3)",
    )
    natnet.add_argument(
        "--natnet-up-axis",
        choices=sorted(NATNET_UP_AXIS_ROTATIONS),
        default="z",
        help="Motive's up axis (z: its world is the recording frame; y: turned +90 deg about x)",
    )
    natnet.add_argument(
        "--natnet-timeout", type=float, default=5.0, metavar="S", help="connect timeout [s]"
    )
    parser.add_argument(
        "--duration", type=positive_float, default=None, metavar="S", help="stop after [s]"
    )


def run(args: argparse.Namespace) -> int:
    from throwopt.services.bridge import run as run_bridge

    return run_bridge(args)
