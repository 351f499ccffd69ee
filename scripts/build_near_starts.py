"""Remake the planner's near-start set (``throwopt/data/warmstart_near.npz``) from scratch.

The set holds converged throws from the starts live detection sends to the far horizon
(``docs/planner.md``, "The nearest known throw, for those starts"). This script

1. collects the first plan request of every detected throw: from the ``/plan/query`` channel
   of recorded live sessions (``--sessions``: ``throwopt teleop ... --record DIR``), and, in
   lock step through the client's own detection and start prediction with a planner that only
   records what it is asked, from synthetic operators (``--synthetic-seeds``, one session of
   ``--synthetic-throws`` throws each) and the operator families of
   :mod:`throwopt.operator.synthetic_families` (``--family-seeds``);
2. keeps the mid-throw starts the planner routes to its far horizon (the mid-throw table's warm
   start breaks a row by more than ``moving_far_violation``);
3. plans each at that horizon with IPOPT from a cold start (no short deadline, every 1 ms
   sample checked), on ``--jobs`` processes for at most ``--budget-s`` seconds, and keeps the
   converged throws.

The set records the URDF's SHA-256 and the planner settings it was made for; the planner
ignores it when either differs, so remake it after changing the URDF or the limits::

    .venv/bin/python scripts/build_near_starts.py --out throwopt/data/warmstart_near.npz \\
        --sessions REC_DIR ... --synthetic-seeds 100-139 --family-seeds 7000-7002

Live sessions matter most: the starts of lock-step detection are not those of live detection
on the wall clock, and fewer of them go to the far horizon.

Choose seeds the detector and the planner are not judged on: not the live seeds 11-13, not
the family benchmark's (``throwopt/data/family_starts.json``) nor 9000-9999.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.planner.request import PlanRequest


def _seeds(text: str) -> list[int]:
    """``"100-119,130"`` -> ``[100, ..., 119, 130]``."""
    out: list[int] = []
    for part in filter(None, text.split(",")):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def synthetic_requests(seed: int, throws: int) -> list[PlanRequest]:
    """The first request of each detected throw of one synthetic session (lock step)."""
    from throwopt.benchmarks.family_starts import recording_solve
    from throwopt.experiment.evaluate import run_experiment
    from throwopt.experiment.trials import synthetic_trials
    from throwopt.teleop.config import ClientConfig

    asked: list[PlanRequest] = []
    run_experiment(
        synthetic_trials(throws, seed=seed),
        solve=recording_solve(asked),
        planner_latency_s=0.005,
        config=ClientConfig(deadline_s=0.02, plan_attempts=1),
    )
    return [r for r in asked if r.release_frames is None]


def session_requests(directory: Path) -> list[PlanRequest]:
    """The first requests (no ``release_frames``) of a recorded session's ``/plan/query``
    channel (``throwopt teleop ... --record DIR``)."""
    import json

    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with open(directory / "session.mcap", "rb") as stream:
            payloads = [
                json.loads(message.data)
                for _, _, message in make_reader(stream).iter_messages(topics=["/plan/query"])
            ]
    except (McapError, OSError, EOFError) as exc:
        raise ValueError(str(exc)) from exc
    out = []
    for payload in payloads:
        request = payload.get("request") or {}
        if request.get("release_frames") is not None or not request.get("start_q_rad"):
            continue
        out.append(
            PlanRequest(
                azimuth_deg=float(request["azimuth_deg"]),
                elevation_deg=float(request["elevation_deg"]),
                speed_mps=float(request["speed_mps"]),
                start_q_rad=tuple(float(x) for x in request["start_q_rad"]),
                start_dq_rad_s=tuple(float(x) for x in request["start_dq_rad_s"]),
            )
        )
    return out


def _collect(task: tuple[str, int, str, int, int]) -> list[PlanRequest]:
    kind, seed, family, throws, operators = task
    if kind == "synthetic":
        return synthetic_requests(seed, throws)
    return family_requests(seed, operators, throws, family)


def family_requests(seed: int, operators: int, throws: int, family: str) -> list[PlanRequest]:
    """The first request of each detected throw of one operator family at ``seed``."""
    from throwopt.benchmarks.family_starts import collect_requests

    return [
        PlanRequest(
            azimuth_deg=float(r["azimuth_deg"]),
            elevation_deg=float(r["elevation_deg"]),
            speed_mps=float(r["speed_mps"]),
            start_q_rad=tuple(r["start_q_rad"]),
            start_dq_rad_s=tuple(r["start_dq_rad_s"]),
        )
        for r in collect_requests(
            seed, operators_per_family=operators, throws_each=throws, families=(family,)
        )
    ]


def far_routed(planner: Any, requests: list[PlanRequest]) -> list[PlanRequest]:
    """The requests from starts ``planner`` (the default one) sends to its far horizon."""
    n_pref = planner.config.n_throw_moving
    out = []
    for request in requests:
        if request.start_q_rad is None or request.start_dq_rad_s is None:
            continue
        x0 = np.concatenate([request.start_q_rad, request.start_dq_rad_s])
        v = request.target_velocity_mps()
        if planner._far_horizon(request, x0, v, n_pref) is not None:
            out.append(request)
    return out


_FAR: int | None = None
_SOLVER: Any = None


def _init(far: int) -> None:
    global _FAR
    _FAR = far


def _solve_one(request: PlanRequest) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """One entry (start, target, frame accelerations) or ``None`` (in a worker process)."""
    global _SOLVER
    from throwopt.planner.factory import default_planner
    from throwopt.planner.nearstart import build_near_starts

    if _SOLVER is None:
        _SOLVER = default_planner(use_sqp=False, use_fatrop=False)
    assert _FAR is not None
    try:
        near = build_near_starts(_SOLVER, [request], n_throw=_FAR, n_brake=_SOLVER.config.n_brake)
    except ValueError:
        return None
    return near.starts[0], near.targets_mps[0], near.accelerations[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--synthetic-seeds", default="100-139", help="e.g. 100-139,150")
    parser.add_argument("--synthetic-throws", type=int, default=6)
    parser.add_argument("--family-seeds", default="7000-7002")
    parser.add_argument("--family-operators", type=int, default=2)
    parser.add_argument("--family-throws", type=int, default=4)
    parser.add_argument(
        "--sessions",
        type=Path,
        nargs="*",
        default=[],
        help="recorded live sessions whose first requests to add",
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--budget-s", type=float, default=1500.0, help="solving wall time")
    parser.add_argument(
        "--merge",
        type=Path,
        action="append",
        default=[],
        help="also keep the entries of this set (same URDF and settings)",
    )
    parser.add_argument(
        "--min-start-distance",
        type=float,
        default=0.3,
        help="skip a start this close (scaled, as the lookup) to a kept one",
    )
    args = parser.parse_args(argv)
    try:
        synthetic, families = _seeds(args.synthetic_seeds), _seeds(args.family_seeds)
    except ValueError as exc:
        print(f"build_near_starts: bad seed list: {exc}", file=sys.stderr)
        return 2
    from throwopt.planner.envelope import model_digest
    from throwopt.planner.factory import default_planner
    from throwopt.planner.nearstart import NearStartSet, load_near_starts
    from throwopt.planner.warmstart import settings_digest

    planner = default_planner()
    n_far, n_brake = planner.config.n_throw_moving_far, planner.config.n_brake
    if n_far is None:
        print("build_near_starts: the planner has no far horizon", file=sys.stderr)
        return 2
    from throwopt.operator.synthetic_families import FAMILIES

    t0 = time.monotonic()
    tasks = [("synthetic", seed, "", args.synthetic_throws, 0) for seed in synthetic] + [
        ("family", seed, family, args.family_throws, args.family_operators)
        for seed in families
        for family in FAMILIES
    ]
    requests: list[PlanRequest] = []
    for directory in args.sessions:
        try:
            requests += session_requests(directory)
        except (OSError, ValueError, KeyError) as exc:
            print(
                f"build_near_starts: {directory}: not a recorded session ({exc})", file=sys.stderr
            )
            return 2
    with multiprocessing.get_context("fork").Pool(args.jobs) as pool:
        for part in pool.imap(_collect, tasks):
            requests += part
    far = far_routed(planner, requests)
    print(
        f"{len(requests)} first requests, {len(far)} routed far ({time.monotonic() - t0:.0f} s)",
        file=sys.stderr,
        flush=True,
    )
    far = _spread(far, args.min_start_distance)
    print(f"{len(far)} after dropping near-duplicates", file=sys.stderr, flush=True)

    rows = []
    t1 = time.monotonic()
    with multiprocessing.get_context("fork").Pool(args.jobs, _init, (n_far,)) as pool:
        for done, row in enumerate(pool.imap(_solve_one, far), 1):
            if row is not None:
                rows.append(row)
            if time.monotonic() - t1 > args.budget_s:
                print(f"budget reached after {done} of {len(far)}", file=sys.stderr)
                pool.terminate()
                break
    urdf_sha256 = model_digest(planner.model)
    settings = settings_digest(
        dataclasses.replace(planner.config.settings, n_throw=n_far, n_brake=n_brake)
    )
    for path in args.merge:
        other = load_near_starts(urdf_sha256, settings, path)
        if other is None:
            print(f"build_near_starts: {path} is not a set for this arm", file=sys.stderr)
            return 2
        rows += list(zip(other.starts, other.targets_mps, other.accelerations, strict=True))
    if not rows:
        print("build_near_starts: no request had a throw", file=sys.stderr)
        return 1
    near = NearStartSet(
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]),
        n_far,
        n_brake,
        urdf_sha256,
        settings,
    )
    near.save(args.out)
    print(
        f"{len(near)} throws -> {args.out} ({args.out.stat().st_size / 1e3:.0f} kB, "
        f"{time.monotonic() - t0:.0f} s)",
        file=sys.stderr,
    )
    return 0


def _spread(requests: list[PlanRequest], min_distance: float) -> list[PlanRequest]:
    """``requests`` less those within ``min_distance`` of an earlier one (the lookup's scaled
    distance: start and release velocity)."""
    from throwopt.planner.nearstart import squared_distances

    kept: list[PlanRequest] = []
    starts: list[np.ndarray] = []
    targets: list[np.ndarray] = []
    for request in requests:
        x0 = np.concatenate([request.start_q_rad, request.start_dq_rad_s])
        v = request.target_velocity_mps()
        if starts:
            d2 = squared_distances(np.array(starts), np.array(targets), x0, v)
            if float(np.min(d2)) < min_distance**2:
                continue
        kept.append(request)
        starts.append(x0)
        targets.append(v)
    return kept


if __name__ == "__main__":
    raise SystemExit(main())
