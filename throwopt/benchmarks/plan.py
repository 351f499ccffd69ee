"""Planner latency: N random intents across the envelope, from rest and from moving starts.

Writes ``n``, ``ok``, ``statuses`` and ``solve_time_ms`` {p50, p90, p99, max} (direct), or, with
``--via zenoh --connect ENDPOINT``, ``roundtrip_ms`` through the planner service. Intents are drawn
with a seeded RNG inside the envelope (80-95 % of the reachable speed), half from the ready pose at
rest and half from a moving start near it, none of them seen before by the process.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from throwopt.cli._common import write_json
from throwopt.planner.result import PlanRequest
from throwopt.planner.solver import READY_POSE_RAD


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=50, help="number of plans")
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--json", default=None, metavar="OUT")
    parser.add_argument("--via", choices=("direct", "zenoh"), default="direct")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--timeout-ms", type=float, default=5000.0)


def random_requests(n: int, seed: int, max_speed: object) -> list[PlanRequest]:
    """Seeded intents inside the envelope; ``max_speed(az, el)`` gives the reachable speed."""
    rng = np.random.default_rng(seed)
    requests = []
    for i in range(n):
        az = float(rng.uniform(-45.0, 45.0))
        el = float(rng.uniform(-5.0, 30.0))
        reach = max_speed(az, el) if callable(max_speed) else None
        top = float(reach) if reach else 7.0
        speed = float(rng.uniform(0.5, 0.9) * top)
        if i % 2:
            q = np.asarray(READY_POSE_RAD) + rng.uniform(-0.1, 0.1, 4)
            q[3] = min(q[3], 2.5)
            dq = rng.uniform(-1.0, 1.0, 4)
            requests.append(PlanRequest(az, el, speed, tuple(q), tuple(dq)))
        else:
            requests.append(PlanRequest(az, el, speed))
    return requests


def _stats(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    a = np.asarray(values)
    return {k: float(np.percentile(a, q)) for k, q in (("p50", 50), ("p90", 90), ("p99", 99))} | {
        "max": float(a.max())
    }


def run(args: argparse.Namespace) -> int:
    if args.via == "zenoh":
        from throwopt.benchmarks.plan_zenoh import run_zenoh_bench

        result = run_zenoh_bench(
            args.connect, args.n, args.seed, args.json, timeout_s=args.timeout_ms / 1e3
        )
        print(f"zenoh: {result['ok']}/{result['n']} ok, roundtrip_ms {result['roundtrip_ms']}")
        return 0
    from throwopt.planner.factory import default_planner

    planner = default_planner()
    planner.warm_up()
    requests = random_requests(args.n, args.seed, planner.max_speed_mps)
    times, statuses, solvers = [], [], []
    for request in requests:
        plan = planner.solve(request)
        times.append(plan.solve_time_ms)
        statuses.append(plan.status.value)
        solvers.append(plan.solver)
    counts = {s: statuses.count(s) for s in sorted(set(statuses))}
    result = {
        "via": "direct",
        "n": len(requests),
        "ok": sum(s in ("ok", "ok_fallback") for s in statuses),
        "statuses": counts,
        "solvers": {s: solvers.count(s) for s in sorted(set(solvers))},
        "solve_time_ms": _stats(times),
        "solve_time_ok_ms": _stats([t for t, s in zip(times, statuses, strict=True) if s == "ok"]),
    }
    print(
        f"plan: {result['ok']}/{result['n']} ok {counts}, solve_time_ms {result['solve_time_ms']}"
    )
    write_json(args.json, result)
    return 0
