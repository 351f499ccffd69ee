"""The planner benchmark's requests (``throwopt bench plan``, direct and through Zenoh): seeded
intents inside the envelope, half from the ready pose at rest and half from a moving start near
it (the mid-throw share)."""

from __future__ import annotations

import numpy as np

from throwopt.planner.config import READY_POSE_RAD
from throwopt.planner.request import PlanRequest

__all__ = ["random_requests", "start_kind"]


def start_kind(request: PlanRequest) -> str:
    """``"rest"`` (the ready pose at rest) or ``"moving"`` (the benchmark's mid-throw share)."""
    return "rest" if request.start_q_rad is None else "moving"


def random_requests(n: int, seed: int, max_speed: object) -> list[PlanRequest]:
    """Seeded intents inside the envelope; ``max_speed(az, el)`` gives the reachable speed
    (``None``: 7 m/s). Every second one starts moving near the ready pose."""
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
