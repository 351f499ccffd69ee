"""The client core in lock-step: synthetic operators no one tuned on, real driver/codec on a
python-can virtual bus, simulated AK80s and arm, a test-double planner port."""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time

import numpy as np
import pytest
from fixtures_bus import SimulatedMotorBus
from plan_double import NOT_AIMED_CHECK, DoublePlannerPort, make_double_plan

from throwopt.errors import ConfigError, StateError
from throwopt.motors.driver import AK80Driver
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import ArmFrame
from throwopt.operator.retarget import Calibration, Retargeter
from throwopt.operator.synthetic import random_operator, random_throw, synthesize_throw
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import PlanStatus
from throwopt.sim.lockstep import LockstepMotors
from throwopt.sim.physics import ArmSimulator
from throwopt.teleop.blend import BlendConfig
from throwopt.teleop.client import TeleopClient
from throwopt.teleop.clock import FakeClock, MonotonicClock
from throwopt.teleop.config import ClientConfig, FaultPolicy
from throwopt.teleop.inflight import PlanOutcome
from throwopt.teleop.plannerport import ThreadedPlannerPort
from throwopt.teleop.predictor import StartStatePredictor
from throwopt.teleop.source import QueueSource, ReceivedFrame, RecordingSource
from throwopt.teleop.speedmap import SpeedMap

#: Seeds of operators no one tuned on (the detector was tuned on others).
UNTUNED_SEEDS = (7101, 7202)


def recording_for(seed: int):
    rng = np.random.default_rng(seed)
    return synthesize_throw(random_throw(rng), random_operator(rng), rng).recording


def run_client(
    model,
    recording,
    *,
    mode="assist",
    port=None,
    silent_at_s=None,
    policy=FaultPolicy.HOLD,
    silent_ticks=None,
    late_s=0.0,
    source=None,
    duration_s=None,
    skip_ticks=(),
    arm_offset_rad=None,
    clear_fault_at_s=None,
    setup=None,
    tick_times_s=None,
    **config,
):
    """The client on ``recording`` in lock-step; returns it, its reports, the arm's states and
    the commands the motors held at the end. ``arm_offset_rad``: the arm starts that far from
    the operator's first pose (and the client is told where it is); ``clear_fault_at_s``:
    ``clear_fault()`` before that tick (under EXIT: motor mode entered again first, and the
    positions of its replies given); ``setup(client)``: called once the client is made;
    ``tick_times_s``: the ticks' times from the recording's start [s] (default: every 10 ms),
    the arm simulated from one to the next."""
    # the double's plans are not optimal throws and it cannot continue one: re-plans (tested
    # with the real planner in test_replan.py) only where a test asks for them
    config.setdefault("replan", False)
    config.setdefault("plan_check", NOT_AIMED_CHECK)  # nor do they aim at the request's target
    t0 = float(recording.t_s[0])
    calibration = Calibration.from_still(recording)
    q0 = Retargeter(model, calibration).retarget(recording.frame(0))
    if arm_offset_rad is not None:
        q0 = np.clip(q0 + arm_offset_rad, model.min_q_rad, model.max_q_rad)
    clock = FakeClock(t0)
    simulator = ArmSimulator(model, q0, t0_s=t0)
    rig = SimulatedMotorBus(
        simulator, name="client", can_ids=model.arm.can_ids, models=model.actuators
    )
    try:
        motors = rig.motors
        sink = LockstepMotors(AK80Driver.for_robot(rig.host_bus, model), motors)
        sink.enter_motor_mode()
        client = TeleopClient(
            model,
            source=RecordingSource(recording, start_s=t0) if source is None else source(t0),
            motors=sink,
            clock=clock,
            retargeter=Retargeter(model, calibration),
            detector=ThrowDetector(),
            speed_map=SpeedMap(lambda az, el: 7.0),
            planner=port,
            config=ClientConfig(mode=mode, fault_policy=policy, **config),
            initial_q_rad=q0,
        )
        if setup is not None:
            setup(client)
        reports, states = [], []
        count = round(((duration_s or recording.duration_s) + 0.6) / 0.01)
        offsets = [k * 0.01 for k in range(count)] if tick_times_s is None else list(tick_times_s)
        for k, offset in enumerate(offsets):
            now = t0 + offset
            clock.set(max(now + late_s, clock.now_s()))  # late_s: the tick starts late
            if silent_at_s is not None and now >= silent_at_s:
                silent = silent_ticks is None or now < silent_at_s + (silent_ticks - 0.5) * 0.01
                motors.set_silent(model.arm.can_ids[2], silent)
            if clear_fault_at_s is not None and abs(now - clear_fault_at_s) < 0.005:
                if policy is FaultPolicy.EXIT:  # limp: back into motor mode, from where it is
                    replies = sink.enter_motor_mode()
                    client.clear_fault(np.array([r.position_rad for r in replies]))
                else:
                    client.clear_fault()
            if k not in skip_ticks:  # a skipped tick: the loop ran late by a whole period
                reports.append(client.tick(now))
                states.append((now, simulator.q_rad.copy(), simulator.dq_rad_s.copy()))
            is_grid = tick_times_s is None or k + 1 == len(offsets)
            simulator.advance(0.01 if is_grid else offsets[k + 1] - offset)
        held = [motors.held_command(i) for i in model.arm.can_ids]
    finally:
        rig.close()
    return client, reports, states, held


@pytest.mark.parametrize("seed", UNTUNED_SEEDS)
@pytest.mark.slow
def test_assist_engages_returns_and_respects_the_velocity_limit(model, seed) -> None:
    port = DoublePlannerPort(model)
    client, reports, states, _ = run_client(model, recording_for(seed), port=port)
    assert client.counters.plans_accepted == 1, client.counters
    out = [r.output for r in reports]
    alpha = np.array([o.alpha for o in out])
    assert np.all((alpha >= 0) & (alpha <= 1))
    assert alpha.max() > 0.99 and alpha[-1] == 0.0
    q = np.array([o.q_cmd_rad for o in out])
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9, f"a tick steps {ratio.max():.3f} of the velocity limit"
    back = max(k for k, o in enumerate(out) if o.alpha > 0) + 1
    assert back < len(out) - 3
    for o in out[back:]:
        np.testing.assert_array_equal(o.q_cmd_rad, o.q_manual_rad)
    # the prediction of the start state: the arm's actual state when the plan started
    start = next(k for k, r in enumerate(reports) if r.plan_outcome is PlanOutcome.ACCEPTED)
    request = port.requests[0]
    _, q_actual, dq_actual = states[start]
    _, q_before, _ = states[start - 1]
    error = np.abs(np.array(request.start_q_rad) - q_actual)
    naive = np.abs(q_before - q_actual)  # not predicting: the state one tick earlier
    assert error.max() < 3e-3, f"start position predicted within {error.max():.4f} rad"
    assert error.max() < 0.2 * naive.max(), "the prediction must beat holding the last state"
    dq_error = np.abs(np.array(request.start_dq_rad_s) - dq_actual)
    assert dq_error.max() < 0.2 * max(np.abs(dq_actual).max(), 1.0)


def test_manual_mode_keeps_alpha_zero_and_asks_for_nothing(model) -> None:
    port = DoublePlannerPort(model)
    client, reports, _, _ = run_client(
        model, recording_for(UNTUNED_SEEDS[0]), mode="manual", port=port
    )
    assert all(r.output.alpha == 0.0 for r in reports)
    assert port.requests == [] and client.counters.throws_detected == 1
    assert len(client.intents) == 1 and client.intents[0].request is None


@pytest.mark.parametrize(
    ("port_options", "counter"),
    [
        (
            {"corrupt": lambda p: dataclasses.replace(p, q_rad=np.full_like(p.q_rad, np.nan))},
            "plans_rejected",
        ),
        (  # a reply that answers another request (a crossed or buggy reply): its own echo
            # is self-consistent, so only the request the client sent can tell
            {
                "corrupt": lambda p: dataclasses.replace(
                    p, request=dataclasses.replace(p.request, azimuth_deg=p.request.azimuth_deg + 5)
                )
            },
            "plans_rejected",
        ),
        # back after the one tick past its due one it may still join at (late_join_ticks)
        ({"latency_s": 0.025}, "plans_late"),
        ({"status": PlanStatus.INFEASIBLE}, "plans_failed"),
    ],
)
@pytest.mark.slow
def test_a_bad_or_late_plan_leaves_the_arm_manual(model, port_options, counter) -> None:
    # asked twice (ClientConfig.plan_attempts), bad or late both times: manual throughout
    port = DoublePlannerPort(model, **port_options)
    client, reports, _, _ = run_client(model, recording_for(UNTUNED_SEEDS[1]), port=port)
    assert len(port.requests) == 2 and client.counters.plans_retried == 1
    assert getattr(client.counters, counter) == 2, client.counters
    assert client.counters.plans_accepted == 0
    assert all(r.output.alpha == 0.0 for r in reports)
    # each says why, in its tick's report
    why = {
        "plans_rejected": "rejected by the client's check: ",
        "plans_late": "late: due at ",
        "plans_failed": "infeasible: test double answers infeasible",
    }[counter]
    taken = [r for r in reports if r.plan_outcome is not None]
    assert len(taken) == 2 and all(r.plan_message.startswith(why) for r in taken), taken
    # with one attempt, one request
    port = DoublePlannerPort(model, **port_options)
    client, reports, _, _ = run_client(
        model, recording_for(UNTUNED_SEEDS[1]), port=port, plan_attempts=1
    )
    assert len(port.requests) == 1 and getattr(client.counters, counter) == 1
    assert all(r.output.alpha == 0.0 for r in reports)


class _FailsFirst(DoublePlannerPort):
    """Answers ``failed`` to the first request, then plans."""

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float):
        self.status = PlanStatus.FAILED if not self.requests else PlanStatus.OK
        return super().submit(request, now_s=now_s, deadline_s=deadline_s)


def test_a_failed_plan_is_asked_again_from_the_arms_state_then(model) -> None:
    port = _FailsFirst(model)
    client, reports, states, _ = run_client(model, recording_for(UNTUNED_SEEDS[0]), port=port)
    c = client.counters
    assert (c.plans_requested, c.plans_failed, c.plans_retried, c.plans_accepted) == (2, 1, 1, 1)
    (first_s, _), (second_s, _) = port.submissions
    # the second request is made at the tick the first plan was due (and failed)
    failed = next(r for r in reports if r.plan_outcome is PlanOutcome.FAILED)
    assert second_s == pytest.approx(failed.t_s) and second_s > first_s
    # from the state the arm will have when the second plan starts, not the first's
    accepted = next(r for r in reports if r.plan_outcome is PlanOutcome.ACCEPTED)
    state = next(s for s in states if abs(s[0] - accepted.t_s) < 1e-9)
    second = port.requests[1]
    np.testing.assert_allclose(second.start_q_rad, state[1], atol=2e-3)
    assert not np.allclose(second.start_q_rad, port.requests[0].start_q_rad, atol=1e-2)
    assert max(r.output.alpha for r in reports) > 0.99
    assert len(client.intents) == 2 and client.intents[1].request == second


@pytest.mark.parametrize("lead", [0.15, None])
@pytest.mark.slow
def test_the_manual_target_never_leads_the_arm_by_more_than_the_limit(model, lead) -> None:
    client, reports, _, _ = run_client(
        model, recording_for(UNTUNED_SEEDS[1]), mode="manual", manual_lead_max_rad=lead
    )
    step = client.config.manual_velocity_share * model.max_dq_rad_s * client.config.period_s
    leads = [
        np.abs(now.output.q_manual_rad - before.measured_q_rad)
        for before, now in zip(reports, reports[1:], strict=False)
        if before.measured_q_rad is not None and now.output is not None
    ]
    worst = np.max(leads, axis=0)
    if lead is None:
        assert np.any(worst > 0.3), "an operator's throw leads an unlimited target far"
    else:
        assert np.all(worst <= lead + step + 1e-9), worst


@pytest.mark.slow
def test_a_few_missed_replies_are_ridden_out_and_counted(model) -> None:
    recording = recording_for(UNTUNED_SEEDS[0])
    fault_s = float(recording.t_s[0]) + 0.5
    allowed = ClientConfig().max_missed_replies
    client, reports, _, _ = run_client(
        model, recording, mode="manual", silent_at_s=fault_s, silent_ticks=allowed - 1
    )
    assert client.counters.missed_replies == allowed - 1
    assert client.counters.motor_faults == 0 and not client.is_safe_state
    assert all(r.output is not None for r in reports)
    # one more silent tick and it is a fault
    client, reports, _, _ = run_client(
        model, recording, mode="manual", silent_at_s=fault_s, silent_ticks=allowed
    )
    assert client.counters.motor_faults == 1 and client.is_safe_state
    assert client.counters.missed_replies == allowed


@pytest.mark.slow
def test_a_silent_motor_puts_the_client_in_the_hold_state(model) -> None:
    recording = recording_for(UNTUNED_SEEDS[0])
    fault_s = float(recording.t_s[0]) + 0.5
    client, reports, _, held = run_client(model, recording, mode="manual", silent_at_s=fault_s)
    faults = [r for r in reports if r.fault is not None]
    assert len(faults) == 1 and "MotorTimeoutError" in faults[0].fault
    assert client.counters.motor_faults == 1 and client.is_safe_state
    after = [r for r in reports if r.t_s > faults[0].t_s]
    assert after and all(r.is_safe_state and r.output is None for r in after)
    # the motors that still listen hold with the damping gains
    cfg = ClientConfig()
    for index, command in enumerate(held):
        if index != 2:
            assert command.kp == pytest.approx(cfg.hold_kp_nm_rad, abs=0.2)
            assert command.kd == pytest.approx(cfg.hold_kd_nm_s_rad, abs=0.01)
            assert command.v_rad_s == pytest.approx(0.0, abs=0.05)


def test_start_state_predictor_matches_the_simulator(model) -> None:
    from throwopt.motors.command import MotorCommand

    q0 = np.array([1.0, 0.2, 0.5, 1.0])
    dq0 = np.array([2.0, -0.5, 1.0, 0.0])
    commands = [
        MotorCommand(p_rad=q + 0.1, v_rad_s=1.0, kp=40.0, kd=1.5, tau_ff_nm=0.5) for q in q0
    ]
    simulator = ArmSimulator(model, q0, dq0)
    simulator.set_commands(commands)
    simulator.advance(0.01)
    q, dq = StartStatePredictor(model).predict(q0, dq0, commands, 0.01)
    np.testing.assert_allclose(q, simulator.q_rad, atol=1e-3)
    # the ball rides in a compliant pocket in the simulator, rigidly in the predictor
    np.testing.assert_allclose(dq, simulator.dq_rad_s, atol=0.1)


@pytest.mark.parametrize(
    ("options", "name"),
    [
        ({"deadline_s": 0.0}, "deadline_s"),
        ({"plan_attempts": 0}, "plan_attempts"),
        ({"stream_restart_frames": 0}, "stream_restart_frames"),
        ({"mocap_timeout_s": 0.005}, "mocap_timeout_s"),  # not longer than a period
        ({"mocap_timeout_s": float("nan")}, "mocap_timeout_s"),
        ({"fault_log_interval_s": 0.0}, "fault_log_interval_s"),
        (  # manual control faster than the command sent may step
            {"manual_velocity_share": 0.95, "blend": BlendConfig(velocity_margin=0.9)},
            "manual_velocity_share=0.95 must be at most blend.velocity_margin=0.9",
        ),
    ],
)
def test_bad_client_settings_are_refused_by_name(options, name) -> None:
    with pytest.raises(ConfigError, match=name):
        ClientConfig(**options)


@pytest.mark.parametrize("late_s", [0.0, 0.004])
def test_a_late_tick_moves_the_plan_start_instead_of_eating_the_planner_budget(
    model, late_s
) -> None:
    port = DoublePlannerPort(model)
    client, reports, _, _ = run_client(
        model, recording_for(UNTUNED_SEEDS[0]), port=port, late_s=late_s, plan_attempts=1
    )
    assert len(port.requests) == 1 and client.counters.plans_late == 0
    (now_s, wait_s), request = port.submissions[0], port.requests[0]
    # the planner always gets the whole deadline and the ticks the plan may still join at;
    # the reply is awaited until the last of them
    join_s = client.config.late_join_ticks * 0.01
    assert request.timeout_ms == pytest.approx(1e3 * (0.01 + join_s))
    ticks = 1 if late_s == 0.0 else 2
    assert wait_s == pytest.approx(ticks * 0.01 - late_s + join_s)
    # the plan was taken (checked, then engaged or rejected) at the tick it was due
    taken = next(r.t_s for r in reports if r.plan_outcome is not None)
    assert taken == pytest.approx(now_s + ticks * 0.01)


class _RestartingStream:
    """A mocap stream that sends a recording twice, its clock starting again for the second
    time (a mocap bridge restarted), with a duplicated and a stale frame in the first."""

    def __init__(self, recording, start_s: float, *, gap_s: float = 0.5) -> None:
        frames = list(recording.frames())
        t0, duration = frames[0].t_s, frames[-1].t_s - frames[0].t_s
        first = [(start_s + f.t_s - t0, f) for f in frames]
        second = [(start_s + duration + gap_s + f.t_s - t0, f) for f in frames]
        k = 60  # the operator still stands still there
        first.insert(k + 1, (first[k][0], frames[k]))  # the same frame twice
        first.insert(k + 4, (first[k + 3][0], frames[k - 20]))  # one from 20 frames ago
        self.schedule = first + second
        self.restart_index = len(first)
        self._index = 0

    def poll(self, now_s: float):
        out = []
        while self._index < len(self.schedule) and self.schedule[self._index][0] <= now_s:
            arrival_s, frame = self.schedule[self._index]
            out.append(ReceivedFrame(frame, arrival_s))
            self._index += 1
        return out


def test_frames_out_of_time_order_are_dropped_and_a_restarted_stream_is_taken_up(model) -> None:
    recording = recording_for(UNTUNED_SEEDS[1])
    streams: list[_RestartingStream] = []

    def source(t0: float) -> _RestartingStream:
        streams.append(_RestartingStream(recording, t0))
        return streams[0]

    port = DoublePlannerPort(model)
    client, reports, _, _ = run_client(
        model, recording, port=port, source=source, duration_s=2 * recording.duration_s + 0.5
    )
    counters, restart = client.counters, client.config.stream_restart_frames
    # the duplicate and the stale frame, then the restarted stream's first frames until the
    # count says it restarted: dropped, and the rest used
    assert counters.stream_restarts == 1
    assert counters.frames_dropped == 2 + restart - 1
    assert counters.frames == len(streams[0].schedule) - counters.frames_dropped
    # both throws were seen and thrown: the detector started afresh on the new stream
    assert counters.throws_detected == 2 and counters.plans_accepted == 2, counters
    q = np.array([r.output.q_cmd_rad for r in reports])
    assert np.all(np.isfinite(q))
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9, "the restart made the arm jump"


def test_predictor_extrapolates_the_next_ticks_commands(model) -> None:
    from throwopt.motors.command import MotorCommand

    q0 = np.array([1.0, 0.2, 0.5, 1.0])
    dq0 = np.array([2.0, -0.5, 1.0, 0.0])
    v = np.array([10.0, -4.0, 8.0, 6.0])
    simulator = ArmSimulator(model, q0, dq0, with_ball=False)
    first = None
    for k in range(2):  # a manual target moving on at its velocity, one command per tick
        commands = [
            MotorCommand(p_rad=q + 0.05 + k * 0.01 * vj, v_rad_s=vj, kp=40.0, kd=1.5, tau_ff_nm=0.0)
            for q, vj in zip(q0, v, strict=True)
        ]
        first = first or commands
        simulator.set_commands(commands)
        simulator.advance(0.01)
    predictor = StartStatePredictor(model, with_ball=False)
    q, dq = predictor.predict(q0, dq0, first, 0.02, period_s=0.01)
    held_q, held_dq = predictor.predict(q0, dq0, first, 0.02)
    q_err = np.max(np.abs(q - simulator.q_rad))
    err = np.max(np.abs(dq - simulator.dq_rad_s))
    print(
        f"velocity error after 2 ticks: extrapolated {err:.3f}, held "
        f"{np.max(np.abs(held_dq - simulator.dq_rad_s)):.3f} rad/s"
    )
    assert q_err < 5e-3 and err < 0.2
    assert np.max(np.abs(held_q - simulator.q_rad)) > 1.5 * q_err
    assert np.max(np.abs(held_dq - simulator.dq_rad_s)) > 3 * err


def test_threaded_port_and_queue_source(model) -> None:
    clock = MonotonicClock()
    port = ThreadedPlannerPort(lambda request, deadline_s: make_double_plan(model, request), clock)
    request = PlanRequest(0.0, 10.0, 5.0, start_q_rad=(1.5, 0.3, 1.0, 1.2))
    pending = port.submit(request, now_s=clock.now_s(), deadline_s=0.5)
    deadline = time.monotonic() + 10.0
    reply = None
    while reply is None and time.monotonic() < deadline:
        reply = pending.poll(clock.now_s())
    assert reply is not None and reply.plan.status is PlanStatus.OK
    source = QueueSource(clock)
    frames = [ArmFrame(t_s=0.01 * k) for k in range(3)]
    pusher = threading.Thread(target=lambda: [source.push(f) for f in frames])
    pusher.start()
    pusher.join()
    received = source.poll(clock.now_s())
    assert [r.frame.t_s for r in received] == [0.0, 0.01, 0.02]
    assert all(r.arrival_s <= clock.now_s() for r in received)
    assert source.poll(clock.now_s()) == []


def test_a_late_tick_at_the_longest_deadline_asks_without_raising(model) -> None:
    """A 1 s deadline (the most ClientConfig takes) and a tick 2 ms late made a 1.01 s
    start-state prediction, which the predictor refused from inside the tick."""
    port = DoublePlannerPort(model)
    client, reports, _, _ = run_client(
        model, recording_for(UNTUNED_SEEDS[0]), port=port, deadline_s=1.0, late_s=0.002
    )
    assert client.counters.plans_requested >= 1
    assert all(np.all(np.isfinite(r.output.q_cmd_rad)) for r in reports)


@pytest.mark.slow
def test_a_hold_the_motors_do_not_acknowledge_is_logged_once_then_counted(model, caplog) -> None:
    """A motor that stays silent under the HOLD safe state: every tick's hold command goes
    unacknowledged. That logged two lines a tick (the client's and the driver's), for as long
    as it lasted; now the first, then a count every ``fault_log_interval_s``, and the total at
    the end. The telemetry's hold position is the one the healthy motors were sent."""
    caplog.set_level(logging.WARNING)
    recording = recording_for(UNTUNED_SEEDS[0])
    fault_s = float(recording.t_s[0]) + 0.5
    client, reports, _, held = run_client(
        model, recording, mode="manual", silent_at_s=fault_s, fault_log_interval_s=1.0
    )
    safe = [r for r in reports if r.is_safe_state]
    safe_s = safe[-1].t_s - safe[0].t_s
    assert safe_s > 3.0 and client.counters.holds_unacknowledged == len(safe)
    lines = [r for r in caplog.records if "not acknowledged" in r.getMessage()]
    assert 1 + 2 <= len(lines) <= 1 + math.ceil(safe_s / 1.0), [r.getMessage() for r in lines]
    assert "repeats are counted" in lines[0].getMessage()
    assert not [r for r in caplog.records if r.name == "throwopt.motors.driver"], (
        "the driver logged"
    )
    caplog.clear()
    client.log_summary()
    (total,) = [r.getMessage() for r in caplog.records]
    assert f"{len(safe)} time(s) in all" in total, total
    # the position held, as the motors that listen were sent it, is in every safe report
    for report in safe:
        assert report.output is None and report.hold_q_rad is not None
        np.testing.assert_array_equal(report.hold_q_rad, safe[0].hold_q_rad)
    for index in (0, 1, 3):
        assert held[index].p_rad == pytest.approx(safe[0].hold_q_rad[index], abs=1e-3)


def _manual_steps(model, client, q_before, reports) -> np.ndarray:
    """Each tick's command step as a share of the manual rate limit, from ``q_before``."""
    step = client.config.manual_velocity_share * model.max_dq_rad_s * client.config.period_s
    q = np.array([q_before] + [r.output.q_cmd_rad for r in reports])
    return np.abs(np.diff(q, axis=0)) / step


def test_the_manual_command_starts_where_the_arm_is(model) -> None:
    """The arm is away from the operator's pose at the start: the first command was the
    operator's pose, a jump of the whole distance in one frame (there is no measured position
    to limit the lead before the first reply); now it moves there at the manual rate limit."""
    recording = recording_for(UNTUNED_SEEDS[1])
    offset = np.array([0.8, 0.4, -0.6, 0.5])
    client, reports, states, _ = run_client(model, recording, mode="manual", arm_offset_rad=offset)
    q_arm = states[0][1]  # where the arm was at the first tick (it starts at rest there)
    ratio = _manual_steps(model, client, q_arm, reports)
    assert ratio.max() <= 1.0 + 1e-9, f"a tick steps {ratio.max():.2f} of the manual limit"
    _, unoffset, _, _ = run_client(model, recording, mode="manual")
    np.testing.assert_allclose(
        reports[-1].output.q_cmd_rad, unoffset[-1].output.q_cmd_rad, atol=1e-3
    )


def test_after_clear_fault_manual_control_resumes_from_the_held_position(model) -> None:
    """A fault before the throw, cleared after it: the command went from the held position to
    the operator's pose of then in one tick; now it resumes from the held position at the
    manual rate limit."""
    recording = recording_for(UNTUNED_SEEDS[0])
    t0 = float(recording.t_s[0])
    allowed = ClientConfig().max_missed_replies
    client, reports, _, _ = run_client(
        model,
        recording,
        mode="manual",
        silent_at_s=t0 + 1.0,
        silent_ticks=allowed,
        clear_fault_at_s=t0 + 2.6,
        manual_lead_max_rad=None,
    )
    assert client.counters.motor_faults == 1 and not client.is_safe_state
    resumed = next(k for k, r in enumerate(reports) if r.t_s > t0 + 2.6 - 0.005)
    hold = reports[resumed - 1].hold_q_rad
    assert hold is not None and reports[resumed].output is not None
    ratio = _manual_steps(model, client, hold, reports[resumed:])
    assert ratio.max() <= 1.0 + 1e-9, f"a tick steps {ratio.max():.2f} of the manual limit"
    assert np.max(np.abs(reports[-1].output.q_cmd_rad - hold)) > 0.2, "it follows again"


def test_a_command_stepping_beyond_the_velocity_limit_is_held_back(model, caplog) -> None:
    """Whatever the blend computes, the command sent never steps further than the velocity
    limit in one tick: a blend output that jumps (injected here) is held back to the limit,
    counted and logged."""
    from throwopt.teleop.blend import Blender

    recording = recording_for(UNTUNED_SEEDS[0])
    jump_at_s = float(recording.t_s[0]) + 1.5

    def setup(client) -> None:
        step = client.blender.step

        def jumping(now_s, manual):
            out = step(now_s, manual)
            if abs(now_s - jump_at_s) < 0.005:
                return dataclasses.replace(out, q_cmd_rad=out.q_cmd_rad + 0.5)
            return out

        client.blender.step = jumping

    assert "__slots__" not in vars(Blender)  # the injection needs an instance attribute
    caplog.set_level(logging.WARNING, logger="throwopt.teleop")
    client, reports, _, _ = run_client(model, recording, mode="manual", setup=setup)
    q = np.array([r.output.q_cmd_rad for r in reports])
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9, f"a tick steps {ratio.max():.2f} of the velocity limit"
    # the jump, and the way back from where it was held to the blend's command
    assert 1 <= client.counters.commands_bounded <= 2
    assert sum("held back" in r.getMessage() for r in caplog.records) == 1


def test_after_exit_clear_fault_resumes_from_the_arms_position_given(model) -> None:
    """Under EXIT the arm falls limp; clear_fault resumed from the position measured at the
    fault, with no step bound (nothing had been sent since) and a stale measured state: the
    first command was 2.8 manual steps from the arm. Now the caller gives the arm's position
    from the replies of its re-entry into motor mode, and the command starts there."""
    recording = recording_for(UNTUNED_SEEDS[0])
    t0 = float(recording.t_s[0])
    client, reports, states, _ = run_client(
        model,
        recording,
        mode="manual",
        policy=FaultPolicy.EXIT,
        silent_at_s=t0 + 1.7,
        silent_ticks=60,
        clear_fault_at_s=t0 + 2.3,
    )
    assert client.counters.motor_faults == 1 and not client.is_safe_state
    fault = next(k for k, r in enumerate(reports) if r.fault is not None)
    resumed = next(k for k, r in enumerate(reports) if r.t_s > t0 + 2.3 - 0.005)
    assert reports[resumed - 1].is_safe_state and reports[resumed].output is not None
    # the arm's position at the re-entry: the simulated arm does not move within a tick, so
    # the first tick's replies measure it as the re-entry's did
    q_arm = reports[resumed].measured_q_rad
    np.testing.assert_allclose(q_arm, states[resumed][1], atol=1e-3)
    step = client.config.manual_velocity_share * model.max_dq_rad_s * client.config.period_s
    fell = np.abs(q_arm - states[fault][1]) / step
    assert fell.max() > 3.0, f"the limp arm fell {fell.max():.2f} manual steps"
    ratio = _manual_steps(model, client, q_arm, reports[resumed:])
    assert ratio.max() <= 1.0 + 1e-9, f"a tick steps {ratio.max():.2f} of the manual limit"
    assert client.counters.commands_bounded == 0
    assert np.max(np.abs(reports[-1].output.q_cmd_rad - q_arm)) > 0.2, "it follows again"


def test_after_exit_clear_fault_refuses_to_resume_without_a_good_position(model) -> None:
    recording = recording_for(UNTUNED_SEEDS[0])
    t0 = float(recording.t_s[0])
    client, _, _, _ = run_client(
        model,
        recording,
        mode="manual",
        policy=FaultPolicy.EXIT,
        silent_at_s=t0 + 0.5,
        duration_s=0.5,
    )
    assert client.is_safe_state
    with pytest.raises(ConfigError, match="EXIT fault policy needs measured_q_rad"):
        client.clear_fault()
    with pytest.raises(StateError, match=r"measured_q_rad has 3 entries, expected 4"):
        client.clear_fault([0.1, 0.2, 0.3])
    with pytest.raises(StateError, match=r"measured_q_rad\[2\] .* = nan rad is not finite"):
        client.clear_fault([0.1, 0.2, math.nan, 0.4])
    assert client.is_safe_state, "a refused clear_fault leaves the safe state as it was"


def test_after_hold_clear_fault_resumes_from_the_position_the_hold_measured(model) -> None:
    """A fault in the middle of the throw: the soft HOLD catches the arm and pulls it back
    slowly. clear_fault resumed from the position measured at the fault, several manual steps
    from where the arm was by then; now from the position the last hold's replies measured."""
    recording = recording_for(UNTUNED_SEEDS[0])
    t0 = float(recording.t_s[0])
    allowed = ClientConfig().max_missed_replies
    client, reports, states, _ = run_client(
        model,
        recording,
        mode="manual",
        silent_at_s=t0 + 2.05,
        silent_ticks=allowed,
        clear_fault_at_s=t0 + 2.3,
        manual_lead_max_rad=None,
    )
    assert client.counters.motor_faults == 1 and not client.is_safe_state
    resumed = next(k for k, r in enumerate(reports) if r.t_s > t0 + 2.3 - 0.005)
    last_hold = reports[resumed - 1]
    assert last_hold.is_safe_state and reports[resumed].output is not None
    q_arm = states[resumed - 1][1]  # the arm at the last hold tick (simulated)
    step = client.config.manual_velocity_share * model.max_dq_rad_s * client.config.period_s
    away = np.abs(q_arm - last_hold.hold_q_rad) / step
    assert away.max() > 2.0, f"the arm is {away.max():.2f} manual steps from the hold"
    ratio = _manual_steps(model, client, q_arm, reports[resumed:])
    # within the codec's resolution of the position (0.4 mrad of a 0.23 rad step)
    assert ratio.max() <= 1.0 + 5e-3, f"a tick steps {ratio.max():.2f} of the manual limit"
    # exactly, from the position as the hold's replies measured it (reported in the safe state)
    assert last_hold.measured_q_rad is not None
    np.testing.assert_allclose(last_hold.measured_q_rad, q_arm, atol=1e-3)
    ratio = _manual_steps(model, client, last_hold.measured_q_rad, reports[resumed:])
    assert ratio.max() <= 1.0 + 1e-9, f"a tick steps {ratio.max():.2f} of the manual limit"
    assert client.counters.commands_bounded == 0


def test_a_tick_soon_after_a_late_one_moves_the_manual_target_by_its_time_only(model) -> None:
    """The tick due at 20 ms wakes at 29.9 ms, the next one on its grid at 30.0 ms: both moved
    a whole manual step, 90x the velocity limit over the last 0.1 ms. Now the step is scaled to
    the time since the last tick (and its velocity stays the rate it moves at)."""
    recording = recording_for(UNTUNED_SEEDS[1])
    times_s = (0.0, 0.010, 0.0299, 0.0300, 0.040)
    client, reports, _, _ = run_client(
        model,
        recording,
        mode="manual",
        arm_offset_rad=np.array([0.8, 0.4, -0.6, 0.5]),
        manual_lead_max_rad=None,
        tick_times_s=times_s,
    )
    assert len(reports) == len(times_s) and client.counters.commands_bounded == 0
    for report in reports:
        np.testing.assert_array_equal(report.output.q_cmd_rad, report.output.q_manual_rad)
    ratio = _manual_steps(model, client, reports[0].output.q_cmd_rad, reports[1:]).max(axis=1)
    assert ratio[0] == pytest.approx(1.0), "the operator is far: whole steps on time"
    assert ratio[1] <= 1.0 + 1e-9, "a late tick moves no further than a period's step"
    share = (times_s[3] - times_s[2]) / 0.01
    assert 0.5 * share < ratio[2] <= share * (1.0 + 1e-9), (
        f"0.1 ms after the last tick it stepped {ratio[2]:.4f} of a manual step"
    )
    assert ratio[3] <= 1.0 + 1e-9
    # the velocity sent is the rate the command moves at, not its step over a whole period
    limit = client.config.manual_velocity_share * model.max_dq_rad_s
    bunched = reports[3].output
    moving = np.abs(bunched.q_cmd_rad - reports[2].output.q_cmd_rad) >= share * limit * 0.01 * 0.999
    assert moving.any()
    np.testing.assert_allclose(np.abs(bunched.dq_cmd_rad_s[moving]), limit[moving], rtol=1e-6)


def test_a_blend_output_that_is_not_finite_is_never_sent(model, caplog) -> None:
    """A blend output with NaN (injected here) went to the motors as it was; now the last
    command sent is held, counted and logged."""
    from throwopt.teleop.blend import Blender

    recording = recording_for(UNTUNED_SEEDS[0])
    bad_at_s = float(recording.t_s[0]) + 1.5

    def setup(client) -> None:
        step = client.blender.step

        def broken(now_s, manual):
            out = step(now_s, manual)
            if -0.005 < now_s - bad_at_s < 0.015:  # two ticks
                q = out.q_cmd_rad.copy()
                q[1] = math.nan
                return dataclasses.replace(out, q_cmd_rad=q, tau_ff_nm=out.tau_ff_nm * math.inf)
            return out

        client.blender.step = broken

    assert "__slots__" not in vars(Blender)  # the injection needs an instance attribute
    caplog.set_level(logging.WARNING, logger="throwopt.teleop")
    client, reports, _, held = run_client(model, recording, mode="manual", setup=setup)
    assert client.counters.commands_not_finite == 2
    q = np.array([r.output.q_cmd_rad for r in reports])
    bad = [k for k, r in enumerate(reports) if -0.005 < r.t_s - bad_at_s < 0.015]
    assert len(bad) == 2
    for k in bad:
        out = reports[k].output
        np.testing.assert_array_equal(out.q_cmd_rad, q[bad[0] - 1])  # the last one sent, held
        np.testing.assert_array_equal(out.dq_cmd_rad_s, np.zeros(model.nv))
        assert np.all(np.isfinite(out.tau_ff_nm))
    for name in ("q_cmd_rad", "dq_cmd_rad_s", "tau_ff_nm", "kp_nm_rad", "kd_nm_s_rad"):
        assert all(np.all(np.isfinite(getattr(r.output, name))) for r in reports), name
    ratio = np.abs(np.diff(q, axis=0)) / (model.max_dq_rad_s * 0.01)
    assert ratio.max() <= 1.0 + 1e-9, f"a tick steps {ratio.max():.2f} of the velocity limit"
    assert all(math.isfinite(c.p_rad) and math.isfinite(c.tau_ff_nm) for c in held)
    lines = [r.getMessage() for r in caplog.records if "not finite" in r.getMessage()]
    assert len(lines) == 1 and "q_cmd_rad, tau_ff_nm not finite" in lines[0], lines
