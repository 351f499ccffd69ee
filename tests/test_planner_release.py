"""The planner's release check (``PlannerConfig.release_rim_depth_m``): a plan whose pocket
catches the ball again after the release is a failed attempt, by the same rule as the
client's plan check (:func:`~throwopt.teleop.recompute.check_ball_leaves`, its reference)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus
from throwopt.planner.solver import Planner
from throwopt.teleop.recompute import _Reject, _release_sample, check_ball_leaves

#: A recorded live first request (seed 11-13 sessions): planned without the release check, its
#: 20- and 24-frame plans keep every limit, but the pocket catches the ball again 104 and 44 ms
#: after their releases.
CAUGHT_START = PlanRequest(
    azimuth_deg=-9.476681304704176,
    elevation_deg=-39.65123660763585,
    speed_mps=7.14528860402417,
    start_q_rad=(2.755163875523162, 0.4025675489328975, -0.273376798492338, 1.5578709344987536),
    start_dq_rad_s=(
        -3.4877340425803176,
        -1.1358776931721708,
        4.219720343455933,
        -5.732515638843008,
    ),
)

RIM_M = 0.030


@pytest.fixture(scope="module")
def unchecked(planner: Planner) -> Planner:
    """The shipped planner without the release check (the fast path only: no fallback)."""
    config = dataclasses.replace(
        planner.config, release_rim_depth_m=None, use_fatrop=False, use_fallback=False
    )
    return Planner(planner.model, config)


def _client_says(planner: Planner, plan: Plan) -> str | None:
    try:
        check_ball_leaves(planner.model, plan, RIM_M, {})
    except _Reject as exc:
        return exc.reason
    return None


def _planner_says(planner: Planner, plan: Plan) -> str | None:
    assert plan.release is not None
    return planner._sampler.release_problem(
        plan.t_s,
        plan.q_rad,
        _release_sample(plan),
        plan.release.ball_position_m,
        plan.release.ball_velocity_mps,
    )


def _carried_on(plan: Plan) -> Plan:
    """``plan`` with its head carried on at the release's joint velocity (the samples after the
    release replaced, consistently): the ball stays in the pocket."""
    i = _release_sample(plan)
    tau = (plan.t_s[i:] - plan.t_s[i])[:, None]
    return dataclasses.replace(
        plan,
        q_rad=np.vstack([plan.q_rad[:i], plan.q_rad[i] + tau * plan.dq_rad_s[i]]),
        dq_rad_s=np.vstack([plan.dq_rad_s[:i], np.repeat(plan.dq_rad_s[i : i + 1], tau.size, 0)]),
    )


def _cut(plan: Plan, after: int) -> Plan:
    """``plan`` ending ``after`` samples after its release: the ball has not cleared the rim."""
    end = _release_sample(plan) + after + 1
    names = ("t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm")
    return dataclasses.replace(plan, **{name: getattr(plan, name)[:end] for name in names})


def test_the_planners_release_check_is_the_clients(planner: Planner, unchecked: Planner) -> None:
    """On plans that clear the rim, plans whose pocket catches the ball again and plans whose
    ball never clears it, the planner's vectorised check (``planner``, compiled and in chunks)
    and the client's loop of Pinocchio's forward kinematics give the same verdict, at the
    same sample."""
    at_rest = PlanRequest(azimuth_deg=10.0, elevation_deg=5.0, speed_mps=6.0)
    plans = [unchecked.solve(at_rest)]
    for frames in (20, 24):
        plans.append(unchecked.solve(dataclasses.replace(CAUGHT_START, release_frames=frames)))
    assert all(p.status.is_usable for p in plans), [p.message for p in plans]
    plans += [_carried_on(plans[0]), _cut(plans[0], 4)]
    verdicts = []
    for plan in plans:
        client, own = _client_says(planner, plan), _planner_says(planner, plan)
        assert (client is None) == (own is None), (client, own)
        if client is not None:
            # the same instant: the client's message starts with the planner's
            assert client.startswith(own), (client, own)
        verdicts.append("clear" if own is None else own.split(" ")[1])
    # every outcome is covered: cleared, caught again (the recorded start), never cleared
    assert verdicts[0] == "clear"
    assert verdicts[1:] == ["pocket", "pocket", "pocket", "ball"], verdicts


def test_a_plan_whose_pocket_catches_the_ball_is_a_failed_attempt(
    planner: Planner, unchecked: Planner
) -> None:
    """At a fixed release the fast path converges on a plan the client would refuse; with the
    check the planner answers ``failed`` and says why, and from the same start without a fixed
    release it never answers a plan the client would refuse."""
    request = dataclasses.replace(CAUGHT_START, release_frames=20)
    plan = unchecked.solve(request)
    assert plan.status is PlanStatus.OK, plan.message
    assert _client_says(unchecked, plan) is not None
    checked = Planner(
        planner.model, dataclasses.replace(unchecked.config, release_rim_depth_m=RIM_M)
    )
    plan = checked.solve(request)
    assert plan.status is PlanStatus.FAILED, plan.message
    assert "rejected by the sample check: the pocket catches the ball again" in plan.message
    plan = checked.solve(CAUGHT_START)
    if plan.status.is_usable:
        assert _client_says(checked, plan) is None
    else:
        assert "the pocket catches the ball again" in plan.message


def test_the_rim_depth_is_validated(planner: Planner) -> None:
    for bad in (0.0, -0.01, 1.5, float("nan")):
        with pytest.raises(ValueError, match="release_rim_depth_m"):
            dataclasses.replace(planner.config, release_rim_depth_m=bad)
