"""A throw's plan that comes after the tick it was due joins at its frame for a later tick
(``ClientConfig.late_join_ticks``): lock-step, the real planner on its work clock behind a port
that answers at a fixed latency, simulated AK80s on a virtual bus."""

from __future__ import annotations

import numpy as np
import pytest
from test_client import recording_for, run_client

from throwopt.sim.lockstep import planner_for_latency
from throwopt.teleop.inflight import PlanOutcome
from throwopt.teleop.plannerport import InProcessPlannerPort

SEED = 7101


def _run(model, latency_s: float, **config):
    port = InProcessPlannerPort(planner_for_latency(model, 0.005), latency_s=latency_s)
    return run_client(model, recording_for(SEED), port=port, **config)


def test_a_plan_back_after_its_tick_joins_at_its_frame_for_the_next(model) -> None:
    client, reports, _, _ = _run(model, 0.015)  # due 10 ms after the request, back at 15
    asked = next(r for r in reports if r.intent is not None and r.intent.request is not None)
    (taken,) = [r for r in reports if r.plan_outcome is not None]
    assert taken.plan_outcome is PlanOutcome.ACCEPTED, taken.plan_message
    assert taken.plan_message.startswith("joined 1 frame(s) late")
    assert taken.t_s == pytest.approx(asked.t_s + 0.02)
    assert client.counters.plans_accepted == 1 and client.counters.plans_late == 0
    (plan,) = client.accepted_plans
    assert plan.frames is not None
    # the tick it was due at ran the manual law; from the join on, the plan's own frames at
    # the plan's clock (its frame 0 at the due tick): the release keeps its instant
    due = next(r for r in reports if r.t_s == pytest.approx(asked.t_s + 0.01))
    assert due.output is not None and due.output.plan_index == -1 and due.output.alpha == 0.0
    assert client.blender.start_s == pytest.approx(asked.t_s + 0.01)
    auto = [r for r in reports if r.output is not None and r.output.plan_index >= 0]
    assert [r.output.plan_index for r in auto] == list(range(1, plan.frames.count))
    for r in auto:
        np.testing.assert_array_equal(r.output.q_auto_rad, plan.frames.q_rad[r.output.plan_index])
    q = np.array([r.output.q_cmd_rad for r in reports if r.output is not None])
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9, ratio.max()


def test_without_late_joins_the_same_plan_is_late_and_asked_again(model) -> None:
    client, reports, _, _ = _run(model, 0.015, late_join_ticks=0)
    outcomes = [r.plan_outcome for r in reports if r.plan_outcome is not None]
    assert outcomes[0] is PlanOutcome.LATE
    assert client.counters.plans_retried == 1 and client.counters.plans_requested == 2


def test_a_plan_later_than_the_join_window_is_late(model) -> None:
    client, reports, _, _ = _run(model, 0.025)  # back after the one tick it may join at
    first = next(r for r in reports if r.plan_outcome is not None)
    assert first.plan_outcome is PlanOutcome.LATE, first.plan_message
    assert client.counters.plans_late >= 1 and client.counters.plans_retried == 1


def test_an_on_time_plan_starts_at_its_frame_0(model) -> None:
    _, reports, _, _ = _run(model, 0.005)
    (taken,) = [r for r in reports if r.plan_outcome is not None]
    assert taken.plan_outcome is PlanOutcome.ACCEPTED
    assert not taken.plan_message.startswith("joined")
    assert taken.output is not None and taken.output.plan_index == 0
