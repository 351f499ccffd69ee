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
     "realtime": {...}, "plan_version": 1 | 2, "client_cpu_ms": {"p50", "p90", "p99", "max"},
     "stages": STAGES, "stages_untouched": STAGES | null,
     "after_idle": {"idle_s", "n", "roundtrip_ms", "solve_time_ms", "stages"} | null,
     "by_start": {"rest" | "moving": {"n", "roundtrip_ms", "solve_time_ms",
                                      "roundtrip_untouched_ms", "n_untouched", "stages"}}}

with ``STAGES`` = ``{"n", "with_service", "wall_ms": {step: {"p50", "p99", "max"}},
"cpu_ms": {step: ...}}`` (:mod:`throwopt.benchmarks.replystages`: each step of the round trip
from both sides' stamps, and the thread CPU time of the steps that compute).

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

The querier runs at the teleop program's ``SCHED_FIFO`` priority when the OS allows it
(``realtime``, ``--realtime auto|on|off``; what it got is ``realtime``), as ``throwopt teleop``
does: under the normal scheduler on a loaded 2-core machine, its Zenoh and querying threads
wake milliseconds late, and that, not the wire, was most of the time outside the solve.
``client_cpu_ms`` is the querying thread's CPU time per query. ``after_idle`` (``idle_s``,
``--idle-s``) is the first query after the planner idled that long, as between throws.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.benchmarks.plan_requests import random_requests, start_kind
from throwopt.benchmarks.replystages import stage_summary
from throwopt.benchmarks.stalls import StallProbe, stall_summary, touched
from throwopt.errors import ConfigError
from throwopt.net.planclient import ReplyStages, ZenohPlanner
from throwopt.net.transport import PLAN_KEY, SessionSettings, open_session
from throwopt.net.wire.plan import BINARY_PLAN_VERSION
from throwopt.planner.envelope import reachable_speed
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus
from throwopt.services.realtime import PRIORITIES, realtime_scope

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
    session = open_session(
        SessionSettings(connect=_endpoints(connect), config_path=config_path, no_listen=True)
    )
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


def _by_start(picked: list[int], runs: _Queries, hit: list[bool] | None) -> dict[str, Any]:
    """The figures of the queries ``picked`` (one kind of start)."""
    roundtrips = runs.roundtrips
    clean = None if hit is None else [roundtrips[i] for i in picked if not hit[i]]
    stages = [runs.stages[i] for i in picked]
    return {
        "n": len(picked),
        "roundtrip_ms": _percentiles([roundtrips[i] for i in picked]),
        "solve_time_ms": _percentiles([runs.solve_of[i] for i in picked]),
        "roundtrip_untouched_ms": None if clean is None else _percentiles(clean),
        "n_untouched": None if clean is None else len(clean),
        "stages": stage_summary([s for s in stages if s is not None]),
    }


def _after_idle(
    planner: ZenohPlanner,
    requests: Sequence[PlanRequest],
    idle_s: float,
    n_idle: int,
    timeout_s: float,
) -> dict[str, Any] | None:
    """``n_idle`` queries (the moving starts among ``requests`` first), each after ``idle_s``
    [s] of silence: their round trips, solves and stages (``None`` when ``idle_s`` is 0)."""
    if idle_s <= 0.0 or n_idle < 1:
        return None
    picked = sorted(requests, key=lambda r: start_kind(r) != "moving")[:n_idle]
    roundtrips: list[float] = []
    solves: list[float] = []
    stages: list[ReplyStages] = []
    for request in picked:
        time.sleep(idle_s)
        plan, info = planner.plan_with_info(request, timeout_s=timeout_s)
        roundtrips.append(info.roundtrip_ms)
        if info.stages is not None:
            solves.append(plan.solve_time_ms)
            stages.append(info.stages)
    return {
        "idle_s": idle_s,
        "n": len(picked),
        "roundtrip_ms": _percentiles(roundtrips),
        "solve_time_ms": _percentiles(solves),
        "stages": stage_summary(stages),
    }


@dataclass(slots=True)
class _Queries:
    """Each query's figures, in order (NaN where a query had no plan reply)."""

    statuses: Counter[str] = field(default_factory=Counter)
    servers: Counter[str] = field(default_factory=Counter)
    roundtrips: list[float] = field(default_factory=list)
    intervals: list[tuple[float, float]] = field(default_factory=list)
    solves: list[float] = field(default_factory=list)
    solve_of: list[float] = field(default_factory=list)
    outside: list[float] = field(default_factory=list)
    stages: list[ReplyStages | None] = field(default_factory=list)
    client_cpu: list[float] = field(default_factory=list)
    ok: int = 0


def _query_all(
    planner: ZenohPlanner, requests: Sequence[PlanRequest], timeout_s: float
) -> _Queries:
    """Send ``requests`` one after the other."""
    runs = _Queries()
    for request in requests:
        started_s = time.monotonic()
        started_cpu_s = time.thread_time()
        plan, info = planner.plan_with_info(request, timeout_s=timeout_s)
        runs.intervals.append((started_s, time.monotonic()))
        runs.client_cpu.append(1e3 * (time.thread_time() - started_cpu_s))
        runs.stages.append(info.stages)
        runs.statuses[plan.status.value] += 1
        runs.servers[info.server.split("/")[0] or "(none)"] += 1
        runs.roundtrips.append(info.roundtrip_ms)
        answered = info.got_reply and not info.is_error_reply
        runs.solve_of.append(plan.solve_time_ms if answered else math.nan)
        if answered:
            runs.solves.append(plan.solve_time_ms)
            runs.outside.append(info.roundtrip_ms - plan.solve_time_ms)
        runs.ok += int(plan.status.is_usable)
    return runs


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
    idle_s: float = 0.0,
    n_idle: int = 5,
    realtime: str = "auto",
    plan_version: int = BINARY_PLAN_VERSION,
) -> dict[str, Any]:
    """Benchmark ``n`` plan queries; writes the figures to ``json_path`` (None or ``-``: not).
    With ``idle_s`` > 0, ``n_idle`` more queries follow, each after ``idle_s`` [s] without one
    (``after_idle``: the first solve after the planner idled between throws). The querier
    runs at the teleop program's ``SCHED_FIFO`` priority as ``realtime`` says (``auto``,
    ``on``, ``off``: :mod:`throwopt.services.realtime`); the stall probe does not. The plan
    replies come as ``plan_version`` (:data:`~throwopt.net.wire.plan.PLAN_VERSIONS`).

    Raises:
        ConfigError: no planner answered within ``wait_s`` [s].
    """
    if n < 1:
        raise ValueError(f"n={n} must be >= 1")
    requests = bench_requests(n, seed)
    probe = StallProbe() if stall_probe else None
    session = open_session(
        SessionSettings(connect=_endpoints(connect), config_path=config_path, no_listen=True)
    )
    try:
        planner = ZenohPlanner(
            session, timeout_s=timeout_s, target=target, plan_version=plan_version
        )
        if not _wait_for_planner(planner, requests[0], wait_s):
            raise ConfigError(
                f"no planner answered on {PLAN_KEY} via {', '.join(_endpoints(connect))} "
                f"within {wait_s:g} s: is `throwopt serve planner` running there?"
            )
        if probe is not None:
            probe.start()  # before the scope: the probe's process keeps the normal scheduler
        scope = argparse.Namespace(realtime=realtime, rt_priority=PRIORITIES["teleop"])
        with realtime_scope(scope, "teleop") as grant:  # the session's threads too
            runs = _query_all(planner, requests, timeout_s)
            after_idle = _after_idle(planner, requests, idle_s, n_idle, timeout_s)
    finally:
        try:
            if probe is not None:
                probe.stop()
        finally:
            session.close()
    stall_log: dict[str, Any] | None = None
    untouched: list[float] | None = None
    hit: list[bool] | None = None
    if probe is not None:
        hit = touched(runs.intervals, probe.stalls)
        stall_log = stall_summary(probe.stalls, probe.stopped_s - probe.started_s)
        stall_log |= {"threshold_ms": 1e3 * probe.threshold_s, "touched": sum(hit)}
        untouched = [r for r, h in zip(runs.roundtrips, hit, strict=True) if not h]
    result: dict[str, Any] = {
        "via": "zenoh",
        "connect": list(_endpoints(connect)),
        "n": n,
        "ok": runs.ok,
        "statuses": dict(runs.statuses),
        "roundtrip_ms": _percentiles(runs.roundtrips),
        "solve_time_ms": _percentiles(runs.solves),
        "outside_solve_ms": _percentiles(runs.outside),
        "timeout_s": timeout_s,
        "target": target,
        "servers": dict(runs.servers),
        "realtime": grant.to_json(),
        "plan_version": plan_version,
        "client_cpu_ms": _percentiles(runs.client_cpu),
        "stages": stage_summary([s for s in runs.stages if s is not None]),
        "stages_untouched": None
        if hit is None
        else stage_summary(
            [s for s, h in zip(runs.stages, hit, strict=True) if s is not None and not h]
        ),
        "after_idle": after_idle,
        "stalls": stall_log,
        "roundtrip_untouched_ms": None if untouched is None else _percentiles(untouched),
        "n_untouched": None if untouched is None else len(untouched),
        "by_start": {
            kind: _by_start([i for i, r in enumerate(requests) if start_kind(r) == kind], runs, hit)
            for kind in ("rest", "moving")
        },
    }
    if json_path is not None and str(json_path) != "-":
        path = Path(json_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=1) + "\n")
    return result
