"""Planner latency: N random intents across the envelope, from rest and from moving starts.

Writes ``n``, ``ok``, ``statuses``, ``solvers``, ``solve_time_ms`` {p50, p90, p99, max},
``solve_time_untouched_ms`` (the plans no machine stall touched, seen by the probe process of
:mod:`throwopt.benchmarks.stalls`, with ``n_untouched`` and ``stalls``; ``None`` with
``--no-stall-probe``) and ``solve_thread_ms`` (the solving thread's CPU time, which the machine's
stalls do not inflate), each also ``by_start`` (``rest`` and ``moving``, the mid-throw share)
(direct), or, with ``--via zenoh --connect ENDPOINT``, ``roundtrip_ms`` through the planner
service. Intents are drawn with a seeded RNG inside the envelope (azimuth +-45 deg, elevation
-5..30 deg, 50-90 % of the reachable speed), half from the ready pose at rest and half from a
moving start near it (+-0.1 rad, +-1 rad/s), none of them seen before by the process (the
warm-start table's grid points are not drawn: the draws are continuous).

Also written: ``startup_s`` (building the planner and its warm-up plan; compiling the generated C
happens once per machine, ``compiled`` says whether it runs), ``iterations`` per solver, the
release accuracy of every plan, and ``toppra``: for the first plans from rest, TOPP-RA's
time-optimal retiming of the plan's own throw path (start to release) under the same torque and
velocity limits, from rest to the fastest reachable end, beside the plan (release speed,
duration, compute time).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from throwopt.benchmarks.plan_requests import random_requests, start_kind
from throwopt.benchmarks.stalls import StallProbe, stall_summary, touched
from throwopt.errors import ConfigError
from throwopt.jsonio import write_json
from throwopt.options import non_negative_float, non_negative_int, positive_int
from throwopt.planner.request import timeout_ms_option

#: Where ``--via zenoh`` looks for the planner service without ``--connect``.
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from throwopt.net.planclient import TARGETS

    parser.add_argument("--n", type=positive_int, default=50, help="number of plans")
    parser.add_argument("--seed", type=non_negative_int, default=12345)
    parser.add_argument("--json", default=None, metavar="OUT")
    parser.add_argument("--via", choices=("direct", "zenoh"), default="direct")
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"--via zenoh: the planner service's endpoint (repeat for several; default "
        f"{DEFAULT_CONNECT})",
    )
    parser.add_argument(
        "--timeout-ms",
        type=timeout_ms_option,
        default=5000.0,
        help="--via zenoh: each query's deadline [ms] (default 5000)",
    )
    parser.add_argument(
        "--target",
        choices=tuple(TARGETS),
        default="best",
        help="--via zenoh: one planner (best) or every planner on the key, first usable (all)",
    )
    parser.add_argument(
        "--no-stall-probe",
        dest="stall_probe",
        action="store_false",
        help="no probe process measuring the machine's stalls beside the plans (or queries)",
    )
    parser.add_argument(
        "--idle-s",
        type=non_negative_float,
        default=0.0,
        help="--via zenoh: then 5 queries, each after this long without one [s] (default 0: none)",
    )
    parser.add_argument(
        "--realtime",
        choices=("auto", "on", "off"),
        default="auto",
        help="--via zenoh: the querier at the teleop program's SCHED_FIFO priority, as "
        "`throwopt teleop --realtime` (default auto: if the OS allows)",
    )
    parser.add_argument(
        "--toppra", type=int, default=3, help="plans from rest compared with TOPP-RA (0: none)"
    )
    parser.add_argument(
        "--starts",
        choices=("benchmark", "families"),
        default="benchmark",
        help="the requests: the benchmark's seeded intents (half from rest, half near it), or "
        "the starts detection made for the generator's operator families "
        "(throwopt/data/family_starts.json; direct only; at most --n of them)",
    )
    parser.add_argument(
        "--write-family-starts",
        default=None,
        metavar="PATH",
        help="collect a new set of family starts (the operators of --seed, several minutes; the "
        "shipped set: --seed 8000) into PATH",
    )


def _rounded(figures: dict[str, float | None]) -> dict[str, float | None]:
    return {k: None if v is None else round(v, 2) for k, v in figures.items()}


def _print_share_and_stalls(
    result: dict[str, Any], figure: str, noun: str, *, thread_key: str | None = None
) -> None:
    """The mid-throw share's line and the machine stalls' line of a run: ``figure`` names its
    times (``<figure>_ms``, ``<figure>_untouched_ms``), ``noun`` what was timed, and
    ``thread_key`` the solving thread's CPU time, where measured."""
    moving = result["by_start"]["moving"]
    thread = "" if thread_key is None else f", thread CPU {_rounded(moving[thread_key])}"
    untouched = (
        ""
        if moving["n_untouched"] is None
        else f", untouched by stalls ({moving['n_untouched']}): "
        f"{_rounded(moving[f'{figure}_untouched_ms'])}"
    )
    print(
        f"  mid-throw share ({moving['n']}): {figure}_ms {_rounded(moving[f'{figure}_ms'])}"
        + thread
        + untouched
    )
    if result["stalls"] is not None:
        stalls = result["stalls"]
        print(
            f"machine stalls: {stalls['count']} (max {stalls['max_ms']:.1f} ms, "
            f"{100 * stalls['share']:.1f} % of the run) touched {stalls['touched']} {noun}; "
            f"the other {result['n_untouched']}: {figure}_ms "
            f"{_rounded(result[f'{figure}_untouched_ms'])}"
        )


def _stats(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    a = np.asarray(values)
    return {k: float(np.percentile(a, q)) for k, q in (("p50", 50), ("p90", 90), ("p99", 99))} | {
        "max": float(a.max())
    }


def _untouched(picked: Sequence[int], times: list[float], hit: list[bool] | None) -> dict:
    """``n_untouched`` and ``solve_time_untouched_ms`` of the plans in ``picked`` that no
    machine stall touched (both ``None`` without the stall probe)."""
    if hit is None:
        return {"n_untouched": None, "solve_time_untouched_ms": None}
    kept = [times[i] for i in picked if not hit[i]]
    return {"n_untouched": len(kept), "solve_time_untouched_ms": _stats(kept)}


def run(args: argparse.Namespace) -> int:
    if args.write_family_starts is not None:
        from throwopt.benchmarks.family_starts import collect_requests, write_requests

        collected = collect_requests(args.seed)
        write_requests(args.write_family_starts, collected, seed=args.seed)
        print(f"{len(collected)} family starts (seed {args.seed}): {args.write_family_starts}")
        return 0
    if args.starts == "families" and args.via != "direct":
        raise ConfigError("--starts families: with --via direct only")
    if args.via == "zenoh":
        from throwopt.benchmarks.plan_zenoh import run_zenoh_bench

        config = getattr(args, "config", None)  # throwopt.cli.bench's --config
        result = run_zenoh_bench(
            args.connect or ([] if config else [DEFAULT_CONNECT]),
            args.n,
            args.seed,
            args.json,
            timeout_s=args.timeout_ms / 1e3,
            config_path=config,
            target=args.target,
            stall_probe=args.stall_probe,
            idle_s=args.idle_s,
            realtime=args.realtime,
        )
        print(
            f"zenoh: {result['ok']}/{result['n']} ok, roundtrip_ms {_rounded(result['roundtrip_ms'])}"
        )
        _print_share_and_stalls(result, "roundtrip", "queries")
        return 0
    import time

    from throwopt.planner.factory import default_planner

    started = time.perf_counter()
    planner = default_planner()
    planner.warm_up()
    startup_s = time.perf_counter() - started
    if args.starts == "families":
        from throwopt.benchmarks.family_starts import family_requests

        requests = family_requests()[: args.n]
    else:
        requests = random_requests(args.n, args.seed, planner.max_speed_mps)
    times, thread_ms, statuses, solvers, iterations = [], [], [], [], []
    speed_err: list[float] = []
    angle_err: list[float] = []
    plans = []
    intervals: list[tuple[float, float]] = []
    probe = StallProbe() if args.stall_probe else None
    if probe is not None:
        probe.start()
    try:
        for request in requests:
            solve_started = time.monotonic()
            thread_started = time.thread_time()
            plans.append(planner.solve(request))
            thread_ms.append((time.thread_time() - thread_started) * 1e3)
            intervals.append((solve_started, time.monotonic()))
    finally:
        if probe is not None:
            probe.stop()
    # the plans no machine stall touched (None without the probe)
    hit = None if probe is None else touched(intervals, probe.stalls)
    for request, plan in zip(requests, plans, strict=True):
        times.append(plan.solve_time_ms)
        statuses.append(plan.status.value)
        solvers.append(plan.solver)
        iterations.append(plan.iterations)
        if plan.release is not None:
            target = request.target_velocity_mps()
            v = plan.release.ball_velocity_mps
            speed_err.append(float(abs(np.linalg.norm(v) / np.linalg.norm(target) - 1.0) * 100))
            cos = float(v @ target / (np.linalg.norm(v) * np.linalg.norm(target)))
            angle_err.append(float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))
    counts = {s: statuses.count(s) for s in sorted(set(statuses))}
    result = {
        "via": "direct",
        "starts": args.starts,
        "n": len(requests),
        "ok": sum(s in ("ok", "ok_fallback") for s in statuses),
        "statuses": counts,
        "solvers": {s: solvers.count(s) for s in sorted(set(solvers))},
        "solve_time_ms": _stats(times),
        "solve_thread_ms": _stats(thread_ms),
        **_untouched(range(len(requests)), times, hit),
        "stalls": None
        if probe is None or hit is None
        else stall_summary(probe.stalls, probe.stopped_s - probe.started_s)
        | {"threshold_ms": 1e3 * probe.threshold_s, "touched": sum(hit)},
        "by_start": {
            kind: {
                "n": len(picked),
                "solve_time_ms": _stats([times[i] for i in picked]),
                "solve_thread_ms": _stats([thread_ms[i] for i in picked]),
                **_untouched(picked, times, hit),
            }
            for kind in ("rest", "moving")
            for picked in [[i for i, r in enumerate(requests) if start_kind(r) == kind]]
        },
        "blas_threads": planner.config.blas_threads,
        "solve_time_ok_ms": _stats([t for t, s in zip(times, statuses, strict=True) if s == "ok"]),
        "solve_time_by_solver_ms": {
            name: _stats([t for t, s in zip(times, solvers, strict=True) if s == name])
            for name in sorted(set(solvers))
        },
        "iterations_by_solver": {
            name: _stats([float(i) for i, s in zip(iterations, solvers, strict=True) if s == name])
            for name in sorted(set(solvers))
        },
        "release_speed_error_pct": _stats(speed_err),
        "release_direction_error_deg": _stats(angle_err),
        "startup_s": startup_s,
        "compiled": planner.compiled,
        "compile_s": planner.compile_s,
        "warmstart_table": planner.config.warmstart is not None,
        "toppra": _toppra_comparison(planner, requests, plans, args.toppra),
    }
    print(
        f"plan: {result['ok']}/{result['n']} ok {counts}, solve_time_ms "
        f"{_rounded(result['solve_time_ms'])}, thread CPU {_rounded(result['solve_thread_ms'])}"
    )
    _print_share_and_stalls(result, "solve_time", "plans", thread_key="solve_thread_ms")
    write_json(args.json, result)
    return 0


def _toppra_comparison(planner: Any, requests: list, plans: list, count: int) -> dict[str, Any]:
    """TOPP-RA on the throw paths of the first ``count`` usable plans from rest; without the
    ``tuning`` extra installed, the comparison says it was skipped and why (the plans' figures
    are not lost to it)."""
    import time

    from throwopt.experiment.tuning import require_toppra, retime_throw

    if count == 0:
        return {"skipped": "--toppra 0"}
    try:
        ta = require_toppra()
    except ConfigError as exc:
        logging.getLogger(__name__).warning("no TOPP-RA comparison: %s", exc)
        return {"skipped": str(exc)}

    model = planner.model
    rows: list[dict[str, Any]] = []
    for request, plan in zip(requests, plans, strict=True):
        if len(rows) >= count:
            break
        if request.start_q_rad is not None or not plan.status.is_usable or plan.release is None:
            continue
        release = int(np.searchsorted(plan.t_s, plan.release.t_s - 1e-9))
        t = plan.t_s[: release + 1]
        path = ta.SplineInterpolator(t / t[-1], plan.q_rad[: release + 1])
        started = time.perf_counter()
        try:
            retimed = retime_throw(model, model.max_tau_nm, model.max_dq_rad_s, path=path)
        except ConfigError as exc:
            rows.append({"error": str(exc)})
            continue
        rows.append(
            {
                "plan_release_speed_mps": float(np.linalg.norm(plan.release.ball_velocity_mps)),
                "plan_throw_s": float(plan.release.t_s),
                "plan_solve_ms": plan.solve_time_ms,
                "toppra_release_speed_mps": retimed.release_speed_mps,
                "toppra_throw_s": retimed.duration_s,
                "toppra_compute_ms": (time.perf_counter() - started) * 1e3,
            }
        )
    return {
        "what": "TOPP-RA time-optimal retiming of each plan's own throw path (start to release), "
        "same torque and velocity limits, from rest to the fastest reachable end",
        "plans": rows,
    }
