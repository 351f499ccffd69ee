"""The fast path's warm start from the shipped tables (or a re-plan's own, or the last plan):
the lookup for one request and discretisation, bent onto the request's start."""

from __future__ import annotations

import logging

import numpy as np

from throwopt.planner.config import PlannerConfig
from throwopt.planner.discretisation import Discretisation
from throwopt.planner.request import PlanRequest
from throwopt.planner.warmstart import adapt_to_start

logger = logging.getLogger(__name__)

__all__ = ["table_warm_start"]


def table_warm_start(
    config: PlannerConfig,
    nq: int,
    method: str,
    disc: Discretisation,
    request: PlanRequest,
    x0: np.ndarray,
) -> np.ndarray | None:
    """The accelerations ``(N, nq)`` the fast path starts from for ``method`` (``"sqp"``: the
    request's own warm start, else the tables; else the discretisation's last plan), bent onto
    the start ``x0``; ``None`` when there is nothing to start from."""
    h = disc.settings.period_s
    frames = min(config.adapt_frames, disc.settings.n_throw - 2)
    if method == "sqp" and request.warm_start_ddq_rad_s2 is not None:
        given = np.array(request.warm_start_ddq_rad_s2, dtype=float)
        if given.shape == (disc.sqp.N, nq):
            return given  # made from the request's own start state: nothing to bend
        logger.info(
            "warm start of %d frames does not fit the %d of n_throw=%d; using the tables",
            given.shape[0],
            disc.sqp.N,
            disc.settings.n_throw,
        )
    if method == "sqp":
        moving = config.warmstart_moving
        if (
            moving is not None
            and moving.n_throw == disc.settings.n_throw
            and moving.n_brake == disc.settings.n_brake
            and float(np.max(np.abs(x0[nq:]), initial=0.0)) > config.moving_start_rad_s
        ):
            a = moving.lookup(request.azimuth_deg, request.elevation_deg, request.speed_mps)
            if a is not None and a.shape == (disc.sqp.N, nq):
                return adapt_to_start(a, moving.start_state, x0, h, frames)
        table = config.warmstart
        if table is None or table.n_brake != disc.settings.n_brake:
            return None
        skip = table.n_throw - disc.settings.n_throw
        a = table.lookup(request.azimuth_deg, request.elevation_deg, request.speed_mps)
        if a is None:
            return None
        table_start = table.start_state
        if skip > 0:
            # a shorter horizon starts from the table throw's tail: the state `skip`
            # frames in
            table_start = disc.sqp.rollout(a[:skip], table_start)[-1]
            a = a[skip:]
        elif skip < 0 and not np.any(table_start[nq:]):
            # a longer one (agility below the table's) waits at the table's resting start
            # first: the same throw, released -skip frames later
            a = np.vstack([np.zeros((-skip, nq)), a])
        if a.shape != (disc.sqp.N, nq):
            return None
        return adapt_to_start(a, table_start, x0, h, frames)
    if disc.last is None:
        return None
    X, A = disc.last
    return adapt_to_start(A, X[0], x0, h, frames)
