"""The plan round trip through Zenoh: ``throwopt bench plan --via zenoh --connect ENDPOINT``.

:func:`run_zenoh_bench` sends ``n`` seeded requests (those of the direct benchmark,
:func:`~throwopt.benchmarks.plan.random_requests`: inside the shipped envelope, every second one
from a moving start near the ready pose, the mid-throw share) one after the other to the planner
service and writes::

    {"via": "zenoh", "connect": [str], "n": int, "ok": int, "statuses": {status: count},
     "roundtrip_ms": {"p50", "p90", "p99", "max"}, "solve_time_ms": {"p50", "p90", "p99", "max"},
     "outside_solve_ms": {"p50", "p90", "p99", "max"},
     "timeout_s": float, "target": "best" | "all", "servers": {server: replies},
     "stalls": {"count", "total_ms", "max_ms", "share", "threshold_ms", "touched"},
     "roundtrip_untouched_ms": {"p50", "p90", "p99", "max"}, "n_untouched": int,
     "by_start": {"rest" | "moving": {"n", "roundtrip_ms", "solve_time_ms",
                                      "roundtrip_untouched_ms", "n_untouched"}}}

``ok`` counts usable plans. The round trip is measured at the client, from encoding the request
to a decoded plan; ``solve_time_ms`` is what the service's planner reported; ``outside_solve_ms``
is, per answered query, its round trip less its solve (encoding, Zenoh both ways, the service's
queue, decoding, and whatever the machine stalled in between): where a tail comes from.
``target="all"`` sends every query to every planner on the key and takes the first usable plan
(:class:`~throwopt.net.planclient.ZenohPlanner`'s hedged queries); ``servers`` counts who answered.

``stalls`` is what a sleeping probe process saw while the queries ran
(:mod:`throwopt.benchmarks.stalls`): intervals in which the machine ran no process, ``touched``
the queries one of them overlapped; ``roundtrip_untouched_ms`` are the figures of the other
``n_untouched`` queries. On a shared VM that is the part of the tail the machine adds
(``stall_probe=False``, ``--no-stall-probe``: not measured, both ``null``).
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.benchmarks.plan_requests import random_requests, start_kind
from throwopt.benchmarks.stalls import StallProbe, stall_summary, touched
from throwopt.errors import ConfigError
from throwopt.net.planclient import ZenohPlanner
from throwopt.net.transport import PLAN_KEY, SessionSettings, open_session
from throwopt.planner.envelope import reachable_speed
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus

__all__ = ["plan_via_zenoh", "run_zenoh_bench"]

#: How long the benchmark waits for a first answer before it gives up [s].
NO_PLANNER_WAIT_S = 10.0


def _endpoints(connect: str | Sequence[str]) -> tuple[str, ...]:
    return (connect,) if isinstance(connect, str) else tuple(connect)


def _percentiles(values: Sequence[float]) -> dict[str, float | None]:
    finite = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if finite.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    return {
        "p50": float(np.percentile(finite, 50)),
        "p90": float(np.percentile(finite, 90)),
        "p99": float(np.percentile(finite, 99)),
        "max": float(finite.max()),
    }


def _wait_for_planner(planner: ZenohPlanner, request: PlanRequest, timeout_s: float) -> bool:
    """Whether a planner answered ``request`` (or it cannot be sent) within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        plan, info = planner.plan_with_info(request, timeout_s=min(2.0, timeout_s))
        if info.got_reply or plan.status is PlanStatus.INVALID:
            return True  # a service answered, or the request cannot be sent at all
        time.sleep(0.05)
    return False


def plan_via_zenoh(
    connect: str | Sequence[str],
    request: PlanRequest,
    timeout_s: float = 1.0,
    *,
    config_path: str | None = None,
) -> Plan:
    """One plan from the service at ``connect`` (a session opened and closed here).

    Waits up to ``timeout_s`` [s] for the session to reach the service, then queries with the
    same deadline; the result is a :class:`Plan` in every case (``timeout`` if nothing answered).
    """
    session = open_session(SessionSettings(connect=_endpoints(connect), config_path=config_path))
    try:
        planner = ZenohPlanner(session, timeout_s=timeout_s)
        _wait_for_planner(planner, request, timeout_s)
        return planner.plan(request, timeout_s=timeout_s)
    finally:
        session.close()


def bench_requests(n: int, seed: int) -> list[PlanRequest]:
    """``n`` seeded requests, the direct benchmark's: inside the shipped envelope of the default
    arm (7 m/s without one), every second one from a moving start."""
    from throwopt.robot.config import DEFAULT_URDF

    return random_requests(n, seed, reachable_speed(DEFAULT_URDF))


def _by_start(
    picked: list[int], roundtrips: list[float], solves: list[float], hit: list[bool] | None
) -> dict[str, Any]:
    """The figures of the queries ``picked`` (one kind of start)."""
    clean = None if hit is None else [roundtrips[i] for i in picked if not hit[i]]
    return {
        "n": len(picked),
        "roundtrip_ms": _percentiles([roundtrips[i] for i in picked]),
        "solve_time_ms": _percentiles([solves[i] for i in picked]),
        "roundtrip_untouched_ms": None if clean is None else _percentiles(clean),
        "n_untouched": None if clean is None else len(clean),
    }


def run_zenoh_bench(
    connect: str | Sequence[str],
    n: int,
    seed: int,
    json_path: str | Path | None,
    *,
    timeout_s: float = 1.0,
    config_path: str | None = None,
    target: str = "best",
    stall_probe: bool = True,
    wait_s: float = NO_PLANNER_WAIT_S,
) -> dict[str, Any]:
    """Benchmark ``n`` plan queries; writes the figures to ``json_path`` (None or ``-``: not).

    Raises:
        ConfigError: no planner answered within ``wait_s`` [s].
    """
    if n < 1:
        raise ValueError(f"n={n} must be >= 1")
    requests = bench_requests(n, seed)
    probe = StallProbe() if stall_probe else None
    session = open_session(SessionSettings(connect=_endpoints(connect), config_path=config_path))
    try:
        planner = ZenohPlanner(session, timeout_s=timeout_s, target=target)
        if not _wait_for_planner(planner, requests[0], wait_s):
            raise ConfigError(
                f"no planner answered on {PLAN_KEY} via {', '.join(_endpoints(connect))} "
                f"within {wait_s:g} s: is `throwopt serve planner` running there?"
            )
        statuses: Counter[str] = Counter()
        servers: Counter[str] = Counter()
        roundtrips: list[float] = []
        intervals: list[tuple[float, float]] = []
        solves: list[float] = []
        solve_of: list[float] = []  # per query (NaN: no plan reply)
        outside: list[float] = []
        ok = 0
        if probe is not None:
            probe.start()
        for request in requests:
            started_s = time.monotonic()
            plan, info = planner.plan_with_info(request, timeout_s=timeout_s)
            intervals.append((started_s, time.monotonic()))
            statuses[plan.status.value] += 1
            servers[info.server.split("/")[0] or "(none)"] += 1
            roundtrips.append(info.roundtrip_ms)
            answered = info.got_reply and not info.is_error_reply
            solve_of.append(plan.solve_time_ms if answered else math.nan)
            if answered:
                solves.append(plan.solve_time_ms)
                outside.append(info.roundtrip_ms - plan.solve_time_ms)
            ok += int(plan.status.is_usable)
    finally:
        try:
            if probe is not None:
                probe.stop()
        finally:
            session.close()
    stalls: dict[str, Any] | None = None
    untouched: list[float] | None = None
    hit: list[bool] | None = None
    if probe is not None:
        hit = touched(intervals, probe.stalls)
        stalls = stall_summary(probe.stalls, probe.stopped_s - probe.started_s)
        stalls |= {"threshold_ms": 1e3 * probe.threshold_s, "touched": sum(hit)}
        untouched = [r for r, h in zip(roundtrips, hit, strict=True) if not h]
    result: dict[str, Any] = {
        "via": "zenoh",
        "connect": list(_endpoints(connect)),
        "n": n,
        "ok": ok,
        "statuses": dict(statuses),
        "roundtrip_ms": _percentiles(roundtrips),
        "solve_time_ms": _percentiles(solves),
        "outside_solve_ms": _percentiles(outside),
        "timeout_s": timeout_s,
        "target": target,
        "servers": dict(servers),
        "stalls": stalls,
        "roundtrip_untouched_ms": None if untouched is None else _percentiles(untouched),
        "n_untouched": None if untouched is None else len(untouched),
        "by_start": {
            kind: _by_start(
                [i for i, r in enumerate(requests) if start_kind(r) == kind],
                roundtrips,
                solve_of,
                hit,
            )
            for kind in ("rest", "moving")
        },
    }
    if json_path is not None and str(json_path) != "-":
        path = Path(json_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=1) + "\n")
    return result
