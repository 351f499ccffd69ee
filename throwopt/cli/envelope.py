"""``throwopt envelope``: the reachable release speed per direction."""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from throwopt.errors import ConfigError
from throwopt.jsonio import write_json
from throwopt.options import parse_floats
from throwopt.planner.config import PlannerConfig
from throwopt.planner.envelope import (
    DEFAULT_ENVELOPE_PATH,
    compute_envelope,
    load_default_envelope,
    urdf_digest,
)
from throwopt.planner.reach import envelope_from_table
from throwopt.planner.solver import Planner
from throwopt.planner.warmstart import (
    DEFAULT_MOVING_WARMSTART_PATH,
    DEFAULT_WARMSTART_PATH,
    MOVING_START,
    build_table,
    merge_azimuths,
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("envelope", help="reachable release speed per direction")
    parser.add_argument("--azimuth-deg", default="-60,-30,0,30,60", help="azimuth grid [deg]")
    parser.add_argument("--elevation-deg", default="-10,5,20,35", help="elevation grid [deg]")
    parser.add_argument("--tol-mps", type=float, default=0.15, help="bisection tolerance [m/s]")
    parser.add_argument("--json", default=None, metavar="OUT")
    parser.add_argument(
        "--write-default", action="store_true", help=f"also write {DEFAULT_ENVELOPE_PATH}"
    )
    parser.add_argument(
        "--write-warmstart",
        action="store_true",
        help=f"instead, solve the warm-start table over the default envelope and write {DEFAULT_WARMSTART_PATH}",
    )
    parser.add_argument(
        "--speed-fraction", default="0.3,0.45,0.6,0.72,0.84,0.97", help="warm-start speed fractions"
    )
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (warm-start table)")
    parser.add_argument(
        "--moving",
        action="store_true",
        help=f"the warm-start table from the mid-throw start {MOVING_START} instead, written to "
        f"{DEFAULT_MOVING_WARMSTART_PATH}",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.write_warmstart:
        return _write_warmstart(args)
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


def _table_part(
    azimuths: list[float], elevations: list[float], fractions: list[float], moving: bool = False
) -> Any:
    planner = Planner(config=PlannerConfig(use_sqp=False))
    envelope = load_default_envelope(planner.model.urdf_path)
    if envelope is None:
        raise ConfigError("the warm-start table needs the envelope: run --write-default first")
    reach = envelope_from_table(*envelope.as_table())
    return build_table(
        planner,
        azimuths,
        elevations,
        fractions,
        reach,
        urdf_sha256=urdf_digest(planner.model.urdf_path),
        start_q_rad=MOVING_START[0] if moving else None,
        start_dq_rad_s=MOVING_START[1] if moving else None,
    )


def _write_warmstart(args: argparse.Namespace) -> int:
    """Solve the warm-start table with the full-space solvers (no SQP) and write it."""
    azimuths = parse_floats(args.azimuth_deg, what="--azimuth-deg")
    elevations = parse_floats(args.elevation_deg, what="--elevation-deg")
    fractions = parse_floats(args.speed_fraction, what="--speed-fraction")
    jobs = max(1, min(int(args.jobs), len(azimuths)))
    moving = bool(args.moving)
    if jobs == 1:
        table = _table_part(azimuths, elevations, fractions, moving)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        chunks = [list(c) for c in np.array_split(np.asarray(azimuths), jobs)]
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(jobs, mp_context=context) as pool:
            parts = list(
                pool.map(
                    _table_part, chunks, [elevations] * jobs, [fractions] * jobs, [moving] * jobs
                )
            )
        table = merge_azimuths(parts)
    missing = int(np.isnan(table.accelerations[..., 0, 0]).sum())
    print(f"warm-start table: {table.accelerations.shape[:3]} grid, {missing} entries failed")
    path = DEFAULT_MOVING_WARMSTART_PATH if moving else DEFAULT_WARMSTART_PATH
    table.save(path)
    print(f"wrote {path}")
    return 0
