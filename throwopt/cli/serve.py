"""``throwopt serve planner``: run the planner service (a Zenoh queryable on throwopt/v1/plan)."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("serve", help="run a service (the planner on Zenoh)")
    services = parser.add_subparsers(dest="service", metavar="SERVICE", required=True)
    planner = services.add_parser(
        "planner",
        help="the planner service: a Zenoh queryable on throwopt/v1/plan",
        description="Serve plan queries on throwopt/v1/plan until SIGTERM/SIGINT. Prints one "
        'JSON line {"event": "ready", ...} once serving.',
    )
    from throwopt.services.planner import add_arguments

    add_arguments(planner)
    planner.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from throwopt.services.planner import run as run_planner

    return run_planner(args)
