"""``throwopt envelope``: the reachable release speed per direction."""

from __future__ import annotations

import argparse
import json

from throwopt.cli._common import parse_floats, write_json
from throwopt.planner.envelope import DEFAULT_ENVELOPE_PATH, compute_envelope
from throwopt.planner.solver import Planner, PlannerConfig


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("envelope", help="reachable release speed per direction")
    parser.add_argument("--azimuth-deg", default="-60,-30,0,30,60", help="azimuth grid [deg]")
    parser.add_argument("--elevation-deg", default="-10,5,20,35", help="elevation grid [deg]")
    parser.add_argument("--tol-mps", type=float, default=0.15, help="bisection tolerance [m/s]")
    parser.add_argument("--json", default=None, metavar="OUT")
    parser.add_argument(
        "--write-default", action="store_true", help=f"also write {DEFAULT_ENVELOPE_PATH}"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    planner = Planner(config=PlannerConfig(use_fallback=False))
    env = compute_envelope(
        planner,
        parse_floats(args.azimuth_deg, what="--azimuth-deg"),
        parse_floats(args.elevation_deg, what="--elevation-deg"),
        tol_mps=args.tol_mps,
    )
    print(
        "max release speed [m/s], rows azimuth, columns elevation " + str(list(env.elevation_deg))
    )
    for az, row in zip(env.azimuth_deg, env.max_speed_mps, strict=True):
        print(f"  az {az:+6.1f}: " + "  ".join(f"{v:5.2f}" for v in row))
    write_json(args.json, env.to_json())
    if args.write_default:
        DEFAULT_ENVELOPE_PATH.write_text(json.dumps(env.to_json(), indent=1) + "\n")
    return 0
