"""The cost of the client's plan check on genuine plans, and how close they come to its
tolerances (:func:`measure_check_cost`).

The check runs on the client's 10 ms path when a plan arrives; its cost is measured in thread
CPU time (``time.thread_time``), so that the machine's stalls do not hide or inflate it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from throwopt.net.wire import decode_plan, encode_plan
from throwopt.planner.request import PlanRequest
from throwopt.robot.model import RobotModel, load_model
from throwopt.teleop.plancheck import PlanCheckConfig, PlanChecker

__all__ = ["measure_check_cost"]


def measure_check_cost(
    count: int = 100,
    *,
    seed: int = 0,
    model: RobotModel | None = None,
    config: PlanCheckConfig | None = None,
    repeats: int = 3,
) -> dict[str, Any]:
    """Solve ``count`` random feasible requests with the shipped planner, send each through the
    wire codec, and check it ``repeats`` times.

    Returns:
        ``plans``; ``check_ms_p50``/``check_ms_p99``/``check_ms_max``, the thread CPU time of
        one check [ms] (the median of its repeats); ``rejected``, the genuine plans the check
        rejected, with their reasons; and the largest share of each tolerance a genuine plan
        used (``max_<detail>``).
    """
    from throwopt.planner.factory import default_planner  # the planner is heavy to import

    model = model if model is not None else load_model()
    planner = default_planner(model)
    checker = PlanChecker(model, config)
    rng = np.random.default_rng(seed)
    costs: list[float] = []
    rejected: list[str] = []
    worst: dict[str, float] = {}
    while len(costs) < count:
        request = PlanRequest(
            azimuth_deg=float(rng.uniform(-45.0, 45.0)),
            elevation_deg=float(rng.uniform(0.0, 35.0)),
            speed_mps=float(rng.uniform(2.5, 7.5)),
        )
        plan = planner.solve(request)
        if not plan.status.is_usable:
            continue
        received = decode_plan(encode_plan(plan))
        runs = []
        for _ in range(repeats):
            started = time.thread_time()
            check = checker.check(received, request)
            runs.append(time.thread_time() - started)
        costs.append(1e3 * float(np.median(runs)))
        if not check.is_ok:
            rejected.append(check.reason)
        for name, value in check.details.items():
            worst[f"max_{name}"] = max(worst.get(f"max_{name}", 0.0), value)
    ms = np.asarray(costs)
    return {
        "plans": count,
        "check_ms_p50": float(np.percentile(ms, 50)),
        "check_ms_p99": float(np.percentile(ms, 99)),
        "check_ms_max": float(ms.max()),
        "rejected": rejected,
        **worst,
    }
