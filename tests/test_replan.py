"""The client's re-plan once the hand's peak is measured (``ClientConfig.replan``): lock-step,
the real planner on its work clock, the real driver and codec on a virtual bus, simulated
AK80s. What happens when the re-plan is taken, and when it is late, fails or is rejected; the
peak's re-plan alone (``replan_max_per_throw=1``: no re-plans to refined forecasts)."""

from __future__ import annotations

import numpy as np
import pytest
from test_client import recording_for, run_client

from throwopt.operator.handpeak import hand_motion
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus
from throwopt.sim.lockstep import planner_for_latency
from throwopt.teleop.inflight import PlanOutcome
from throwopt.teleop.plannerport import PlanReply

#: Operators no one tuned on, whose first forecast is off by more than replan_min_change.
SEED = 7101


class ReplanPort:
    """The real planner behind the client's port; re-plans (``release_frames`` set) answered
    as ``behaviour`` says: ``"real"``, ``"late"`` (after the deadline), ``"failed"``, or
    ``"other_frame"`` (a real plan, but continuing from the next frame: not the one asked)."""

    def __init__(self, model, behaviour: str = "real") -> None:
        self.solve = planner_for_latency(model, 0.005)
        self.behaviour = behaviour
        self.requests: list[PlanRequest] = []
        self.plans: list[Plan] = []

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float):
        self.requests.append(request)
        latency = 0.005
        is_replan = request.release_frames is not None
        if is_replan and self.behaviour == "failed":
            plan = Plan(PlanStatus.FAILED, "failed on purpose", 1.0, request, (), "", "")
        elif is_replan and self.behaviour == "other_frame":
            running = self.plans[0]
            assert running.frames is not None and request.release_frames is not None
            frame = running.frames.release_index - request.release_frames
            shifted = running.continuation(
                frame + 1, speed_mps=request.speed_mps, timeout_ms=request.timeout_ms
            )
            plan = self.solve(shifted, deadline_s)
            assert plan.status.is_usable, plan.message
        else:
            plan = self.solve(request, deadline_s)
            if is_replan and self.behaviour == "late":
                latency = deadline_s + 0.02
        self.plans.append(plan)
        return PlanReply.ready(plan, arrived_s=now_s + latency)


def _run(model, behaviour: str):
    port = ReplanPort(model, behaviour)
    recording = recording_for(SEED)
    client, reports, _, _ = run_client(
        model, recording, port=port, replan=True, replan_max_per_throw=1
    )
    return recording, client, reports


def _auto_ticks(reports):
    return [r for r in reports if r.output is not None and r.output.plan_index >= 0]


def test_the_replan_asks_for_the_measured_peak_and_the_arm_switches_to_it(model) -> None:
    recording, client, reports = _run(model, "real")
    assert client.counters.plans_accepted == 1 and client.counters.replans_accepted == 1
    (replan,) = client.replans
    first, second = client.accepted_plans
    assert first.request is not None and second.request == replan.request
    # the peak measured is the judged one, and the robot speed asked for is its mapping
    truth = hand_motion(recording)
    assert replan.hand_speed_mps == pytest.approx(truth.peak_speed_mps, rel=1e-12)
    expected = client.speed_map.robot_speed_mps(
        truth.peak_speed_mps, first.request.azimuth_deg, first.request.elevation_deg
    )
    assert replan.speed_mps == pytest.approx(expected, rel=1e-12)
    assert abs(replan.speed_mps / first.request.speed_mps - 1) >= client.config.replan_min_change
    # the arm ran the first plan's frames up to the switch, then the re-plan's from its frame 0
    taken = next(k for k, r in enumerate(reports) if r.replan_outcome is PlanOutcome.ACCEPTED)
    auto = [r for r in reports[:taken] if r.output is not None and r.output.plan_index >= 0]
    assert first.frames is not None and second.frames is not None
    for r in auto:
        np.testing.assert_array_equal(r.output.q_auto_rad, first.frames.q_rad[r.output.plan_index])
    assert auto[-1].output.plan_index == replan.frame - 1
    assert reports[taken].output.plan_index == 0
    for r in reports[taken:]:
        if r.output is not None and r.output.phase.value == "auto":
            np.testing.assert_array_equal(
                r.output.q_auto_rad, second.frames.q_rad[r.output.plan_index]
            )
    # the same release instant, and no jump at the switch: every command step within the limit
    assert replan.frame * 0.01 + second.release.t_s == pytest.approx(first.release.t_s)
    q = np.array([r.output.q_cmd_rad for r in reports if r.output is not None])
    assert np.all(np.isfinite(q))
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9, ratio.max()


@pytest.mark.parametrize(
    ("behaviour", "outcome", "counter", "why"),
    [
        ("late", PlanOutcome.LATE, "replans_late", "late: due at"),
        ("failed", PlanOutcome.FAILED, "replans_failed", "failed: failed on purpose"),
        ("other_frame", PlanOutcome.REJECTED, "replans_rejected", "rejected by the client"),
    ],
)
def test_a_replan_not_taken_leaves_the_running_plan_in_charge(
    model, behaviour: str, outcome: PlanOutcome, counter: str, why: str
) -> None:
    _, client, reports = _run(model, behaviour)
    assert client.counters.plans_accepted == 1, client.counters
    assert client.counters.replans_requested == 1 and getattr(client.counters, counter) == 1
    assert client.counters.replans_accepted == 0
    (taken,) = [r for r in reports if r.replan_outcome is not None]
    assert taken.replan_outcome is outcome and taken.replan_message.startswith(why), taken
    (plan,) = client.accepted_plans
    assert plan.frames is not None
    # the first plan ran to its last frame, alpha held at 1 through it: no hand-back early
    auto = _auto_ticks(reports)
    indices = [r.output.plan_index for r in auto]
    assert indices == list(range(plan.frames.count)), indices
    alpha = np.array([r.output.alpha for r in auto])
    assert np.all(alpha[3:] == pytest.approx(1.0))
    for r in auto:
        np.testing.assert_array_equal(r.output.q_auto_rad, plan.frames.q_rad[r.output.plan_index])


@pytest.mark.slow
def test_no_replan_without_the_setting_or_in_manual_mode(model) -> None:
    recording = recording_for(SEED)
    port = ReplanPort(model)
    client, *_ = run_client(model, recording, port=port, replan=False)
    assert client.counters.plans_accepted == 1 and client.counters.replans_requested == 0
    assert all(r.release_frames is None for r in port.requests)
    client, reports, *_ = run_client(model, recording, mode="manual")
    assert client.counters.replans_requested == 0
    assert any(type(e).__name__ == "PeakMeasured" for r in reports for e in r.events)


def test_a_peak_measured_before_the_plan_runs_is_used_once_it_runs(model) -> None:
    """With a 60 ms deadline the plan starts after the hand's peak has been measured: the
    re-plan is asked for at the plan's first tick, not lost."""
    port = ReplanPort(model)
    client, reports, _, _ = run_client(
        model, recording_for(SEED), port=port, replan=True, replan_max_per_throw=1, deadline_s=0.06
    )
    measured = next(
        r.t_s for r in reports if any(type(e).__name__ == "PeakMeasured" for e in r.events)
    )
    engaged = next(r.t_s for r in reports if r.plan_outcome is PlanOutcome.ACCEPTED)
    assert measured < engaged
    (replan,) = client.replans
    assert replan.t_s == pytest.approx(engaged)
    assert client.counters.replans_accepted == 1, client.counters


@pytest.mark.slow
def test_a_replan_due_at_a_skipped_tick_joins_at_its_frame_for_the_next(model) -> None:
    """A real-time loop that misses the tick a re-plan was due at: at the next tick the
    re-plan takes over at its frame for that instant (the setpoints go on, the release keeps
    its instant), not at its frame 0 (which would step the arm back by a frame of motion)."""
    recording = recording_for(SEED)
    client, reports, _, _ = run_client(
        model, recording, port=ReplanPort(model), replan=True, replan_max_per_throw=1
    )
    due = next(r.t_s for r in reports if r.replan_outcome is PlanOutcome.ACCEPTED)
    t0 = float(recording.t_s[0])
    skipped = round((due - t0) / 0.01)
    client, reports, _, _ = run_client(
        model,
        recording,
        port=ReplanPort(model),
        replan=True,
        replan_max_per_throw=1,
        skip_ticks={skipped},
    )
    (taken,) = [r for r in reports if r.replan_outcome is not None]
    assert taken.replan_outcome is PlanOutcome.ACCEPTED, taken.replan_message
    assert taken.t_s == pytest.approx(due + 0.01)
    first, second = client.accepted_plans
    assert second.frames is not None and first.frames is not None
    assert taken.output is not None and taken.output.plan_index == 1
    np.testing.assert_array_equal(taken.output.q_auto_rad, second.frames.q_rad[1])
    (replan,) = client.replans
    ratio = np.abs(np.diff([r.output.q_cmd_rad for r in reports if r.output is not None], axis=0))
    assert np.all(ratio <= model.max_dq_rad_s * 0.01 * 2 + 1e-9)  # two periods across the skip
    assert replan.frame + second.frames.release_index == first.frames.release_index
