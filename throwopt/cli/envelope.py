"""``throwopt envelope``: the reachable release speed per direction."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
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
    load_envelope,
    urdf_digest,
)
from throwopt.planner.envelope_search import SearchSettings, search_envelope, search_planner
from throwopt.planner.reach import envelope_from_table
from throwopt.planner.solver import Planner
from throwopt.planner.warmstart import (
    DEFAULT_MOVING_WARMSTART_PATH,
    DEFAULT_WARMSTART_PATH,
    MOVING_START,
    build_table,
    merge_azimuths,
)
from throwopt.robot.model import RobotModel, load_model


def add_limit_options(parser: argparse.ArgumentParser) -> None:
    """``--torque-limit-nm`` and ``--actuators``: the limits to plan with."""
    parser.add_argument(
        "--torque-limit-nm",
        default=None,
        metavar="T1,T2,T3,T4",
        help="torque limit per joint [N m], each at most its actuator's peak (default: the URDF's)",
    )
    parser.add_argument(
        "--actuators",
        default=None,
        metavar="A1,A2,A3,A4",
        help="actuator per joint, e.g. AK80-9,AK80-9,AK80-9,AK80-6: each brings its peak "
        "torque, speed and rotor inertia (default: the URDF's)",
    )


def model_from_options(args: argparse.Namespace) -> RobotModel:
    """The agile arm (or the ``--robot`` file's, where the command has it) with the limits of
    ``--actuators`` and ``--torque-limit-nm``."""
    if getattr(args, "robot", None):
        from throwopt.cli.robot import robot_from_args

        model = robot_from_args(args).model
    else:
        model = load_model()
    actuators = getattr(args, "actuators", None)
    torque = getattr(args, "torque_limit_nm", None)
    if actuators is None and torque is None:
        return model
    return model.with_limits(
        actuators=None if actuators is None else [a.strip() for a in actuators.split(",")],
        max_tau_nm=None if torque is None else parse_floats(torque, what="--torque-limit-nm"),
    )


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("envelope", help="reachable release speed per direction")
    parser.add_argument("--azimuth-deg", default="-60,-30,0,30,60", help="azimuth grid [deg]")
    parser.add_argument("--elevation-deg", default="-10,5,20,35", help="elevation grid [deg]")
    parser.add_argument("--tol-mps", type=float, default=0.05, help="bisection tolerance [m/s]")
    parser.add_argument("--json", default=None, metavar="OUT")
    parser.add_argument(
        "--show",
        action="store_true",
        help="print the table in use (the shipped one, for these limits) without computing",
    )
    parser.add_argument(
        "--method",
        choices=("search", "bisect"),
        default="search",
        help="search: from each neighbour's speed, the full-space SQP on a short deadline "
        "(see --confirm); bisect: plain bisection from [0, 14] m/s with every solver (slow; "
        "the reference)",
    )
    parser.add_argument(
        "--confirm",
        action="store_true",
        help="search: ask every solver (fatrop too, seconds a probe) at the fast path's first "
        "speed without a plan, and search on above it if they find one",
    )
    add_limit_options(parser)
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
    parser.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="worker processes (default: 2 cores at most for the envelope, 1 for the warm-start table)",
    )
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
    model = model_from_options(args)
    if args.show:
        return _show(model)
    if args.write_default and not model.has_urdf_limits:
        raise ConfigError(
            "--write-default writes the table of the URDF's own limits: drop --torque-limit-nm "
            "and --actuators, or write this one with --json OUT"
        )
    if not (np.isfinite(args.tol_mps) and args.tol_mps > 0):
        raise ConfigError(f"--tol-mps={args.tol_mps} must be > 0 m/s")
    azimuths = parse_floats(args.azimuth_deg, what="--azimuth-deg")
    elevations = parse_floats(args.elevation_deg, what="--elevation-deg")
    started = time.perf_counter()

    def progress(done: int, total: int, az: float, el: float, speed: float) -> None:
        print(
            f"envelope {done:3d}/{total}: az {az:+6.1f} el {el:+5.1f}: {speed:5.2f} m/s "
            f"({time.perf_counter() - started:6.1f} s)",
            file=sys.stderr,
            flush=True,
        )

    if args.method == "bisect":
        env = compute_envelope(
            search_planner(model), azimuths, elevations, tol_mps=args.tol_mps, progress=progress
        )
    else:
        shipped = load_default_envelope(model.urdf_path, model=model)
        jobs = min(2, os.cpu_count() or 1) if args.jobs is None else args.jobs
        env = search_envelope(
            model,
            azimuths,
            elevations,
            settings=SearchSettings(tol_mps=args.tol_mps, confirm=args.confirm),
            jobs=jobs,
            guess=None if shipped is None else envelope_from_table(*shipped.as_table()),
            progress=progress,
        )
    print(env.format())
    print(f"computed in {time.perf_counter() - started:.1f} s", file=sys.stderr)
    write_json(args.json, env.to_json())
    if args.write_default:
        DEFAULT_ENVELOPE_PATH.write_text(json.dumps(env.to_json(), indent=1) + "\n")
    return 0


def _show(model: RobotModel) -> int:
    env = load_default_envelope(model.urdf_path, model=model)
    if env is None:
        shipped = load_envelope(DEFAULT_ENVELOPE_PATH)
        what = "no table" if shipped is None else "the table there is for other limits"
        raise ConfigError(
            f"{DEFAULT_ENVELOPE_PATH.name}: {what}; `throwopt envelope` (with the same "
            "--torque-limit-nm/--actuators) computes this model's"
        )
    print(f"{DEFAULT_ENVELOPE_PATH.name} (in use by `throwopt plan` for these limits)")
    print(env.format())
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
    jobs = max(1, min(int(args.jobs or 1), len(azimuths)))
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
