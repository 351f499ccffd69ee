"""``throwopt serve planner``: run the planner service (a Zenoh queryable on throwopt/v1/plan)."""

from __future__ import annotations

import argparse

from throwopt.cli.robot import add_robot_argument
from throwopt.net.transport import add_zenoh_arguments
from throwopt.options import positive_float
from throwopt.services.realtime import add_realtime_arguments

#: Where the planner service listens unless told otherwise.
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
#: Environment-free, clearly named test hook: ``--test-delay-ms`` sleeps before each solve.
TEST_DELAY_OPTION = "--test-delay-ms"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("serve", help="run a service (the planner on Zenoh)")
    services = parser.add_subparsers(dest="service", metavar="SERVICE", required=True)
    planner = services.add_parser(
        "planner",
        help="the planner service: a Zenoh queryable on throwopt/v1/plan",
        description="Serve plan queries on throwopt/v1/plan until SIGTERM/SIGINT. Prints one "
        'JSON line {"event": "ready", ...} once serving.',
    )
    add_arguments(planner)
    planner.set_defaults(func=run)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``throwopt serve planner``."""
    add_zenoh_arguments(parser, default_listen=(DEFAULT_LISTEN,))
    parser.add_argument("--workers", type=int, default=2, help="worker threads (default 2)")
    parser.add_argument(
        "--queue", type=int, default=64, help="waiting requests before 'busy' (default 64)"
    )
    parser.add_argument(
        "--long-request-ms",
        type=positive_float,
        default=1000.0,
        metavar="MS",
        help="a request with a longer deadline (or none) is long: at most workers-1 workers "
        "solve long requests at once, so they cannot hold every worker (default 1000)",
    )
    parser.add_argument("--name", default=None, help="server name in replies")
    parser.add_argument(
        "--samples-dtype",
        choices=("f4", "f8"),
        default="f4",
        help="precision of the 1 ms samples on the wire (frames are always f8)",
    )
    parser.add_argument(
        "--planner-factory",
        metavar="MODULE:CALLABLE",
        default=None,
        help="build planners with this callable instead of throwopt.planner.Planner",
    )
    add_robot_argument(parser)
    parser.add_argument(
        "--budget-clock",
        choices=("wall", "thread", "work"),
        default="wall",
        help="what a request's deadline counts (default wall: beside a robot a plan is late by "
        "the wall clock); work or thread for an offline, lock-step experiment that models a "
        "planner with its budget to itself (throwopt demo's experiment)",
    )
    add_realtime_arguments(parser, "planner")
    parser.add_argument(
        TEST_DELAY_OPTION,
        type=float,
        default=0.0,
        metavar="MS",
        help="TESTING ONLY: sleep this long before every solve (a slow planner)",
    )


def run(args: argparse.Namespace) -> int:
    from throwopt.services.planner import run as run_planner

    return run_planner(args)
