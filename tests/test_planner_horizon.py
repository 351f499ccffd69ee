"""The horizon of a mid-throw start: ``n_throw_moving`` frames from the mid-throw table, or
first ``n_throw_moving_far`` from the rest table for a start further into the swing than that
table reaches (``PlannerConfig``, ``docs/planner.md``, "Starts further into the swing")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from throwopt.planner import PlanRequest, PlanStatus
from throwopt.planner.samples import check_samples
from throwopt.planner.solver import Planner, attempts_of
from throwopt.planner.warmstart import MOVING_START

#: A live request the 20-frame fast path has no throw for (seed 15 of the synthetic operator,
#: its plan predicted 20 ms ahead): the elbow extends at 6 rad/s and the shoulder roll turns at
#: -2.2 (the mid-throw table's start: 4.3 and -0.23). The table's throw bent onto it breaks a row
#: by 3.6 (scaled); without a deadline the 20-frame SQP stops at a pocket-hold violation of
#: 0.5 g after 10 iterations, at 24 frames from the rest table it converges in 5.
FAST_START = PlanRequest(
    14.2934,
    -34.6752,
    6.9326,
    (2.6746, 0.0804, 0.2594, 1.5907),
    (-3.2903, -2.1796, -4.0743, -6.0091),
    timeout_ms=2000.0,
)
#: Cocked back, turning slowly: no throw in 16 frames (``tests/test_planner.py``).
EARLY_START = PlanRequest(
    -1.9,
    -35.656,
    5.782,
    (3.0215, 0.3092, -0.0136, 1.8477),
    (-1.2325, -0.5215, 0.11, -4.311),
    timeout_ms=2000.0,
)


def _release_error(plan, request: PlanRequest) -> tuple[float, float]:
    """(relative speed error, direction error [deg]) of the plan's release against the
    request, from the release's ball velocity."""
    velocity = np.asarray(plan.release.ball_velocity_mps)
    target = request.target_velocity_mps()
    speed = float(np.linalg.norm(velocity))
    cosine = float(velocity @ target) / (speed * float(np.linalg.norm(target)))
    return abs(speed / request.speed_mps - 1.0), float(np.degrees(np.arccos(min(cosine, 1.0))))


def _sqp_only(planner: Planner, **changes: object) -> Planner:
    config = dataclasses.replace(planner.config, use_fatrop=False, use_fallback=False, **changes)
    return Planner(planner.model, config)


def _x0(request: PlanRequest) -> np.ndarray:
    return np.concatenate([request.start_q_rad, request.start_dq_rad_s])


def test_a_start_further_into_the_swing_tries_the_far_horizon_first(planner) -> None:
    config = planner.config
    far, moving = config.n_throw_moving_far, config.n_throw_moving
    assert far is not None and far != moving
    v_target = FAST_START.target_velocity_mps()
    assert planner._far_horizon(FAST_START, _x0(FAST_START), v_target, moving) == far
    (later,) = config.n_throw_moving_later
    attempts = attempts_of(config, moving, is_moving=True, far=far)
    assert attempts[:4] == [("sqp", far), ("sqp", later), ("sqp", moving), ("sqp-last", moving)]
    # from the nearest known throw first, then the later release, then the far horizon's table
    attempts = attempts_of(config, moving, is_moving=True, far=far, near=True)
    assert attempts[:4] == [("sqp-near", far), ("sqp", later), ("sqp", far), ("sqp", moving)]
    # the mid-throw table's own start: its horizon first, the far one, the later release
    q, dq = MOVING_START
    near = PlanRequest(0.0, -20.0, 6.0, q, dq)
    assert planner._far_horizon(near, _x0(near), near.target_velocity_mps(), moving) is None
    attempts = attempts_of(config, moving, is_moving=True)
    assert attempts[:4] == [("sqp", moving), ("sqp", far), ("sqp", later), ("sqp-last", moving)]
    # at rest, or for a re-plan that keeps its release, only the one horizon
    rest = planner._horizon(0.5, np.zeros(4))
    assert [n for m, n in attempts_of(config, rest) if m == "sqp"] == [rest]
    kept = attempts_of(config, moving, keep_release=True, is_moving=True)
    assert [n for m, n in kept][:2] == [moving, moving]


def test_a_start_further_into_the_swing_is_planned_at_the_far_horizon(model, planner) -> None:
    twenty = _sqp_only(planner, n_throw_moving_far=None)
    failed = twenty.solve(FAST_START)
    assert not failed.status.is_usable, failed.message
    assert "sqp n_throw=20: failed" in failed.message, failed.message
    plan = planner.solve(FAST_START)
    # from the rest table, or from the nearest known throw (``warmstart_near``)
    assert plan.status is PlanStatus.OK and plan.solver in ("sqp", "sqp-near"), plan.message
    assert plan.frames is not None
    assert plan.frames.release_index == planner.config.n_throw_moving_far
    problems = check_samples(model, plan)
    assert not problems, problems
    np.testing.assert_allclose(plan.q_rad[0], FAST_START.start_q_rad, atol=1e-9)
    np.testing.assert_allclose(plan.dq_rad_s[0], FAST_START.start_dq_rad_s, atol=1e-9)
    speed_error, direction_error_deg = _release_error(plan, FAST_START)
    assert speed_error < 1e-3 and direction_error_deg < 0.05, (speed_error, direction_error_deg)


def test_when_the_first_horizon_fails_the_other_plans_it(model, planner) -> None:
    """16 frames from the mid-throw table first (every start counted near it): the early start
    has no throw in 16, the 20 frames from the rest table follow within the same request and
    their plan is ``ok_fallback`` (no later release before them: ``n_throw_moving_later``
    off)."""
    sixteen_first = _sqp_only(
        planner,
        n_throw_moving=16,
        n_throw_moving_far=20,
        moving_far_violation=float("inf"),
        n_throw_moving_later=(),
    )
    plan = sixteen_first.solve(EARLY_START)
    assert plan.status is PlanStatus.OK_FALLBACK and plan.solver == "sqp", plan.message
    assert plan.frames is not None and plan.frames.release_index == 20
    assert not check_samples(model, plan)
    speed_error, direction_error_deg = _release_error(plan, EARLY_START)
    assert speed_error < 1e-3 and direction_error_deg < 0.05, (speed_error, direction_error_deg)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_throw_moving_far", 0),
        ("n_throw_moving_far", 61),
        ("moving_far_violation", -1.0),
        ("n_throw_moving_later", (32, 0)),
        ("first_attempt_share", 0.0),
        ("first_attempt_min_ms", float("nan")),
    ],
)
def test_a_far_horizon_outside_the_frames_is_refused(planner, field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(planner.config, **{field: value})


def test_a_mid_throw_starts_first_try_leaves_the_other_horizons_their_share(planner) -> None:
    """``first_attempt_share`` / ``first_attempt_min_ms``: a mid-throw start's first try, at its
    own horizon or at the far one, gets 0.4 of the deadline but at least 8 ms, so that a first
    try that cannot converge does not run out the deadline of the horizons after it; a start
    at rest gets the whole deadline for its one horizon."""
    config = dataclasses.replace(planner.config, budget_clock="work")
    work = Planner(planner.model, config)
    given: list[float] = []
    run = work._run

    def spy(method, disc, request, x0, v_target, deadline):  # type: ignore[no-untyped-def]
        instant, clock = deadline
        given.append(1e3 * (instant - clock()))
        return run(method, disc, request, x0, v_target, deadline)

    work._run = spy  # type: ignore[method-assign]
    q, dq = MOVING_START
    timeout = 18.0
    floor = max(config.first_attempt_share * timeout, config.first_attempt_min_ms)
    for request in (PlanRequest(0.0, -20.0, 6.0, q, dq), FAST_START):
        given.clear()
        work.solve(dataclasses.replace(request, timeout_ms=timeout))
        assert given and given[0] <= floor + 1e-9, given
        assert given[0] > 0.5 * floor, given
    given.clear()
    work.solve(PlanRequest(0.0, -20.0, 6.0, timeout_ms=timeout))
    assert given[0] > 0.9 * timeout, given
