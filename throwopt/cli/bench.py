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
        sub.set_defaults(func=module.run)
