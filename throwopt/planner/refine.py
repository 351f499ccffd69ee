"""Warm-start tables made by the fast path itself: every entry re-solved by the SQP from the
table's own interpolation, on a grid as fine as asked.

A table from :func:`~throwopt.planner.warmstart.build_table` holds full-space optima (fatrop,
IPOPT). The SQP then converges to the optimum *in its reduced space around the warm start*,
which is not quite that point, and it is only as current as the dynamics the table was solved
on. :func:`refine_table` re-solves every entry of a (possibly finer) grid with the SQP, without
a deadline and to a tighter optimality tolerance, starting from the old table's interpolation:
the entries are then what the fast path itself converges to, on the planner's current model.
Entries the SQP does not converge on, or whose 1 ms samples break a limit, keep the old
table's interpolation (NaN where it has none).

It takes 20-30 ms per entry (780 entries in ~20 s, the shipped rest table's 5225 in ~2.5 min
on 2 cores), against 0.5-1.5 s per entry for the full-space build, so a table can be made
finer than the full-space build affords and refined whenever the dynamics change. The shipped
rest table is the full-space table (13 x 10 x 6 entries) refined onto :data:`REST_GRID`::

    python -c "from throwopt.planner.refine import refine_default_tables; refine_default_tables()"
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throwopt.planner.sqp import CondensedThrow, SqpOptions
from throwopt.planner.warmstart import DEFAULT_WARMSTART_PATH, WarmStartTable

logger = logging.getLogger(__name__)

__all__ = ["REFINE_OPTIONS", "REST_GRID", "RefineStats", "refine_default_tables", "refine_table"]

#: The SQP's settings for a table entry: no deadline, up to 8 iterations that trade cost for
#: feasibility, stopping when a step would improve the cost by less than 0.1 % and every row
#: holds within 1e-5.
REFINE_OPTIONS = SqpOptions(
    max_iterations=40, max_optimising_iterations=8, optimality_tol=1e-3, feasibility_tol=1e-5
)


@dataclass(frozen=True, slots=True)
class RefineStats:
    """What :func:`refine_table` did: entries re-solved, kept from the old table (the SQP did
    not converge there or the samples broke a limit), and without any warm start (NaN)."""

    solved: int
    kept: int
    missing: int


def refine_table(
    planner: object,
    table: WarmStartTable,
    *,
    azimuth_deg: Sequence[float] | None = None,
    elevation_deg: Sequence[float] | None = None,
    speed_fraction: Sequence[float] | None = None,
    options: SqpOptions = REFINE_OPTIONS,
) -> tuple[WarmStartTable, RefineStats]:
    """``table`` re-solved by the fast path of ``planner`` (a
    :class:`~throwopt.planner.solver.Planner`) on the grid ``azimuth_deg`` x ``elevation_deg``
    x ``speed_fraction`` (default: the table's own axes), from the table's start state.

    The reach a fraction refers to is the table's own (bilinear between its grid points), so a
    lookup means the same speed in the old and the new table.
    """
    model = planner.model  # type: ignore[attr-defined]
    disc = planner._discretisation(table.n_throw)  # type: ignore[attr-defined]
    if disc.settings.n_brake != table.n_brake:
        raise ValueError(
            f"the table brakes in {table.n_brake} frames, the planner in {disc.settings.n_brake}"
        )
    problem = CondensedThrow(
        model,
        disc.settings,
        planner._point,  # type: ignore[attr-defined]
        options,
        planner._point_value,  # type: ignore[attr-defined]
    )
    sampler = planner._sampler  # type: ignore[attr-defined]
    az_axis = np.asarray(table.azimuth_deg if azimuth_deg is None else azimuth_deg, dtype=float)
    el_axis = np.asarray(
        table.elevation_deg if elevation_deg is None else elevation_deg, dtype=float
    )
    frac_axis = np.asarray(
        table.speed_fraction if speed_fraction is None else speed_fraction, dtype=float
    )
    for name, axis in (("azimuth", az_axis), ("elevation", el_axis), ("fraction", frac_axis)):
        if axis.size == 0 or np.any(np.diff(axis) <= 0):
            raise ValueError(f"the {name} axis {axis.tolist()} must be non-empty and increasing")
    x0 = table.start_state
    N, nq = disc.sqp.N, model.nq
    acc = np.full((az_axis.size, el_axis.size, frac_axis.size, N, nq), np.nan)
    reach = np.zeros((az_axis.size, el_axis.size))
    solved = kept = missing = 0
    from throwopt.planner.request import PlanRequest

    for i, az in enumerate(az_axis):
        for j, el in enumerate(el_axis):
            reach[i, j] = table.reach(float(az), float(el))
            for k, frac in enumerate(frac_axis):
                speed = float(frac * reach[i, j])
                start = table.lookup(float(az), float(el), speed)
                if start is None or start.shape != (N, nq):
                    missing += 1
                    continue
                request = PlanRequest(float(az), float(el), speed)
                result = problem.solve(start, x0, request.target_velocity_mps())
                if result.success and _samples_hold(sampler, disc.settings, result, request):
                    acc[i, j, k] = result.accelerations
                    solved += 1
                else:
                    acc[i, j, k] = start
                    kept += 1
                    logger.info(
                        "az=%g el=%g frac=%g: kept the old entry (%s)", az, el, frac, result.message
                    )
    refined = dataclasses.replace(
        table,
        azimuth_deg=az_axis,
        elevation_deg=el_axis,
        speed_fraction=frac_axis,
        reach_mps=reach,
        accelerations=acc,
    )
    return refined, RefineStats(solved, kept, missing)


def _samples_hold(sampler: object, settings: object, result: object, request: object) -> bool:
    """Whether the trajectory's 1 ms samples keep every limit (the planner's own check)."""
    from throwopt.planner.result import PlanStatus

    _, problem = sampler.plan(  # type: ignore[attr-defined]
        settings,
        result.states,  # type: ignore[attr-defined]
        result.accelerations,  # type: ignore[attr-defined]
        0.0,
        {"request": request, "joint_names": (), "urdf": "", "ball_frame": ""},
        0,
        "refine",
        PlanStatus.OK,
        None,
    )
    return problem is None


#: The grid of the shipped rest table (``throwopt/data/warmstart.npz``): azimuth -60..60 deg
#: every 5, elevation -10..35 deg every 2.5, 11 speed fractions (5225 entries, 3.9 MB).
REST_GRID = (
    tuple(float(x) for x in np.arange(-60.0, 60.1, 5.0)),
    tuple(float(x) for x in np.arange(-10.0, 35.1, 2.5)),
    (0.3, 0.375, 0.45, 0.525, 0.6, 0.66, 0.72, 0.78, 0.84, 0.905, 0.97),
)


def refine_default_tables(
    path: Path = DEFAULT_WARMSTART_PATH,
    grid: tuple[Sequence[float], Sequence[float], Sequence[float]] = REST_GRID,
) -> RefineStats:
    """Refine the shipped rest table in place with the default planner onto ``grid``
    (azimuths, elevations, speed fractions). About 2.5 minutes on 2 cores for the default grid.
    The mid-throw table (``warmstart_moving.npz``) is left as it is: refined or on a finer grid
    it gave its requests no fewer iterations (``docs/planner.md``)."""
    from throwopt.planner.factory import default_planner

    planner = default_planner()
    table = WarmStartTable.load(Path(path))
    azimuth, elevation, fraction = grid
    refined, stats = refine_table(
        planner, table, azimuth_deg=azimuth, elevation_deg=elevation, speed_fraction=fraction
    )
    refined.save(Path(path))
    logger.info("%s: %s", path, stats)
    return stats
