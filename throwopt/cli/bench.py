"""``throwopt bench plan|detect|teleop``: the benchmarks; each writes JSON with --json."""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS = {
    "plan": "throwopt.benchmarks.plan",
    "detect": "throwopt.benchmarks.detect",
    "teleop": "throwopt.benchmarks.teleop",
}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="benchmarks (planner, detector, teleop loop)")
    kinds = parser.add_subparsers(dest="bench_kind", metavar="KIND", required=True)
    for name, module_name in BENCHMARKS.items():
        module = importlib.import_module(module_name)
        sub = kinds.add_parser(
            name, help=(module.__doc__ or "").strip().splitlines()[0] if module.__doc__ else name
        )
        module.add_arguments(sub)
        if name == "plan":
            sub.add_argument(
                "--config",
                default=None,
                metavar="ZENOH.json5",
                help="--via zenoh: a Zenoh configuration file, e.g. the teleop role's of "
                "`throwopt security init` (mutual TLS); --connect overrides its endpoints",
            )
        sub.set_defaults(func=module.run)
