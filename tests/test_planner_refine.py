"""Warm-start tables refined by the fast path (:mod:`throwopt.planner.refine`): each entry is a
converged solution of the condensed problem itself, and a request on a grid point then needs
a single SQP iteration."""

from __future__ import annotations

import numpy as np

from throwopt.planner import PlanRequest
from throwopt.planner.refine import REFINE_OPTIONS, refine_table


def test_refined_entries_solve_the_problem_and_need_one_iteration(planner) -> None:
    table = planner.config.warmstart
    assert table is not None
    # a grid between the shipped one's points
    azimuths, elevations, fractions = (-12.5, 17.5), (6.25,), (0.5, 0.8)
    refined, stats = refine_table(
        planner, table, azimuth_deg=azimuths, elevation_deg=elevations, speed_fraction=fractions
    )
    assert (stats.solved, stats.kept, stats.missing) == (4, 0, 0), stats
    assert refined.accelerations.shape[:3] == (2, 1, 2)
    assert (refined.n_throw, refined.urdf_sha256, refined.settings) == (
        table.n_throw,
        table.urdf_sha256,
        table.settings,
    )
    disc = planner._discretisation(table.n_throw)
    x0 = table.start_state
    for i, az in enumerate(azimuths):
        reach = table.reach(az, elevations[0])
        assert refined.reach_mps[i, 0] == reach
        for k, frac in enumerate(fractions):
            entry = refined.accelerations[i, 0, k]
            request = PlanRequest(az, elevations[0], frac * reach)
            # the entry meets every row of the problem by itself (evaluated, not the SQP's word)
            ev = disc.sqp.evaluate(entry, x0, request.target_velocity_mps(), jacobians=False)
            assert disc.sqp.violation(ev) <= 10 * REFINE_OPTIONS.feasibility_tol
            np.testing.assert_allclose(refined.lookup(az, elevations[0], frac * reach), entry)
    # planned from the refined table, a request on one of its grid points converges at once
    from throwopt.planner.factory import default_planner

    fine = default_planner(warmstart=refined)
    plan = fine.solve(
        PlanRequest(azimuths[1], elevations[0], fractions[0] * table.reach(17.5, 6.25))
    )
    assert plan.status.value == "ok" and plan.solver == "sqp", plan.message
    assert plan.iterations == 1, plan.message
