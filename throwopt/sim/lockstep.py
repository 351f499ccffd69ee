"""The lock-step simulator: one recording through the whole teleop client and the simulated robot.

The teleop client (:class:`throwopt.teleop.client.TeleopClient`) runs on a fake clock at 100 Hz;
its MIT frames go through the real AK80 driver and codec on a python-can ``virtual`` bus to
:class:`throwopt.sim.motors.SimulatedMotors` (:class:`LockstepMotors`: answered at once, in the
same thread), which drive :class:`throwopt.sim.physics.ArmSimulator` (stepped 10 ms per tick). The planner runs in-process. The ball leaves the head by physics; its
flight is filmed at 140 Hz and measured as the study did (:func:`throwopt.sim.ball.measure_throw`).

:func:`simulate` returns a JSON-ready payload::

    {"mode", "source",
     "intent": {"t_s", "azimuth_deg", "elevation_deg", "speed_mps", "hand_speed_mps"} | null,
     "commands": {"t_s": [K], "alpha": [K], "phase": [K],
                  "q_manual_rad": [K][n], "q_auto_rad": [K][n], "q_cmd_rad": [K][n],
                  "dq_cmd_rad_s": [K][n], "measured_q_rad": [K][n]},
     "velocity_limit_rad_s": [n], "period_s",
     "ball": {"release_t_s", "release_speed_mps", "samples": {"t_s": [M], "position_m": [M][3]},
              "landing_position_m", "loaded_t_s" (null: never went in),
              "pocket_up_max" (the most the pocket faced up while the ball waited)},
     "measured": {"azimuth_deg", "speed_mps", "launch_speed_mps", "launch_elevation_deg",
                  "landing_position_m"} | null,
     "plan": {"outcome", "status", "solve_time_ms", "check", "release_t_s",
              "ball_velocity_mps", "start_t_s", "attempts", "message"} | null,
     "seamless": {"max_jerk_rad_s3", "entry_max_jerk_rad_s3", "handback_max_jerk_rad_s3",
                  "manual_max_jerk_rad_s3", ...},
     "counters": {...}}

``intent`` is what was (in manual mode: would have been) planned for: the forecast direction and
the robot-scale speed. Times are seconds on the recording's clock.
"""

from __future__ import annotations

import dataclasses
import math
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from throwopt.errors import RecordingError
from throwopt.motors.ak80 import MotorReply, SpecialFrame
from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import AK80Driver
from throwopt.operator.config import DetectorConfig
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import Recording
from throwopt.operator.retarget import Calibration, Retargeter
from throwopt.planner.reach import ReachableSpeed
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel, load_model
from throwopt.sim.ball import MeasurementError, camera_samples, measure_throw
from throwopt.sim.motors import SimulatedMotors
from throwopt.sim.physics import ArmSimulator
from throwopt.teleop.client import TeleopClient, TickReport
from throwopt.teleop.clock import FakeClock
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.inflight import PlanOutcome
from throwopt.teleop.lifecycle import Intent
from throwopt.teleop.plannerport import InProcessPlannerPort, PlannerFunction
from throwopt.teleop.source import RecordingSource
from throwopt.teleop.speedmap import SpeedMap, SpeedMapping

__all__ = [
    "LOAD_POCKET_UP",
    "SIMULATE_DT_S",
    "BallLoading",
    "LockstepMotors",
    "constant_envelope",
    "planner_for_latency",
    "pocket_up",
    "real_planner",
    "simulate",
]


class LockstepMotors:
    """The driver and the simulated motors in one thread: frames are answered at once."""

    def __init__(self, driver: AK80Driver, motors: SimulatedMotors) -> None:
        self.driver = driver
        self.motors = motors

    def send_commands(self, commands: Sequence[MotorCommand]) -> None:
        self.driver.send_commands(commands)
        self.motors.poll(timeout_s=0.0)

    def collect_replies(self, *, timeout_s: float | None = None) -> tuple[MotorReply, ...]:
        return self.driver.collect_replies(timeout_s=timeout_s)

    def safe_stop(self) -> tuple[int, ...]:
        sent = self.driver.safe_stop()
        self.motors.poll(timeout_s=0.0)
        return sent

    def enter_motor_mode(self) -> tuple[MotorReply, ...]:
        self.driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
        self.motors.poll(timeout_s=0.0)
        return self.driver.collect_replies(timeout_s=0.05)


def real_planner(model: RobotModel, *, budget_clock: str = "wall") -> PlannerFunction:
    """``throwopt.planner.Planner(model)`` as a planner function.

    Args:
        model: The robot.
        budget_clock: What the solve deadline counts (``PlannerConfig.budget_clock``):
            ``"wall"``, ``"thread"`` (the solver's CPU time) or ``"work"`` (the solver's work,
            priced: :func:`planner_for_latency`).

    Raises:
        ThrowoptError: the planner is not available in this checkout.
    """
    from throwopt.planner.factory import default_planner

    planner = default_planner(model, budget_clock=budget_clock)
    planner.warm_up()

    def solve(request: PlanRequest, deadline_s: float) -> Plan:
        budget_ms = deadline_s * 1e3
        if request.timeout_ms is not None:
            budget_ms = min(budget_ms, request.timeout_ms)
        return planner.solve(dataclasses.replace(request, timeout_ms=budget_ms))

    return solve


def planner_for_latency(model: RobotModel, planner_latency_s: float | None) -> PlannerFunction:
    """The in-process planner of a simulated run. With a fixed ``planner_latency_s`` the run
    models a planner that has its budget to itself, and the deadline counts the work the fast
    path does (``PlannerConfig.budget_clock="work"``): the same plans on every machine and run
    (with the wall clock a shared machine's stalls and its speed of the day decide which throws
    get one: 59-64 of the same 64 from run to run). With the measured latency (``None``) a plan
    is late by the wall clock, and so is the deadline."""
    return real_planner(model, budget_clock="wall" if planner_latency_s is None else "work")


#: The physics step of :func:`simulate` [s]: 0.1 ms, not the simulator's 0.5 ms. The net holds
#: the ball with a preload only ``F_hold / k`` ~ 12 um deep, and in a fast throw semi-implicit
#: Euler moves the ball and the head apart by O(a dt^2) ~ 25 um per 0.5 ms step (10 g): a ball
#: held at half the net's retention then crosses the net's surface and is lost or shaken loose
#: (the "loose ball" outliers of docs/handover.md: one throw of seed 19 goes 77 deg wide at
#: 0.5 ms and 2.5e-4 s, 0.4 deg at 1e-4 s). It costs about three times the run time.
SIMULATE_DT_S = 1e-4

#: The pocket normal's upward component at which the ball is put into the head.
LOAD_POCKET_UP = 0.7


def pocket_up(model: RobotModel, simulator: ArmSimulator) -> float:
    """The upward component of the lacrosse head's pocket normal (1: facing straight up)."""
    _, _, normal = model.ball_state(simulator.q_rad, simulator.dq_rad_s)
    return float(normal[2])


@dataclass(slots=True)
class BallLoading:
    """When the ball went into the head, or how close the pocket came to facing up.

    Attributes:
        loaded_t_s: The tick the ball went in [s] (``None``: not yet, or never).
        pocket_up_max: The most the pocket faced up while the ball waited (the normal's upward
            component; -inf before the first offer).
    """

    loaded_t_s: float | None = None
    pocket_up_max: float = -math.inf

    def offer(self, t_s: float, up: float, simulator: ArmSimulator) -> None:
        """A tick at which the ball may go in: it does if the pocket faces up by
        :data:`LOAD_POCKET_UP` (``up`` is the normal's upward component)."""
        self.pocket_up_max = max(self.pocket_up_max, up)
        if up >= LOAD_POCKET_UP:
            simulator.load_ball()
            self.loaded_t_s = t_s


def constant_envelope(speed_mps: float) -> ReachableSpeed:
    """The same reachable speed [m/s] in every direction."""

    def envelope(azimuth_deg: float, elevation_deg: float) -> float:
        return speed_mps

    return envelope


def _jsonable_report_rows(reports: list[TickReport], n: int) -> dict[str, Any]:
    nan = [math.nan] * n
    out: dict[str, list[Any]] = {
        "t_s": [],
        "alpha": [],
        "phase": [],
        "q_manual_rad": [],
        "q_auto_rad": [],
        "q_cmd_rad": [],
        "dq_cmd_rad_s": [],
        "measured_q_rad": [],
    }
    for report in reports:
        out["t_s"].append(report.t_s)
        o = report.output
        out["alpha"].append(o.alpha if o is not None else math.nan)
        out["phase"].append(o.phase.value if o is not None else "safe")
        out["q_manual_rad"].append(o.q_manual_rad.tolist() if o is not None else nan)
        out["q_auto_rad"].append(o.q_auto_rad.tolist() if o is not None else nan)
        out["q_cmd_rad"].append(o.q_cmd_rad.tolist() if o is not None else nan)
        out["dq_cmd_rad_s"].append(o.dq_cmd_rad_s.tolist() if o is not None else nan)
        measured = report.measured_q_rad
        out["measured_q_rad"].append(measured.tolist() if measured is not None else nan)
    return out


def _manual_jerk(reports: list[TickReport], period_s: float) -> np.ndarray:
    q = np.array([r.output.q_manual_rad for r in reports if r.output is not None])
    if q.shape[0] < 4:
        return np.zeros(q.shape[1] if q.ndim == 2 else 0)
    return np.max(np.abs(np.diff(q, n=3, axis=0)), axis=0) / period_s**3


def simulate(
    recording: Recording,
    *,
    mode: str = "assist",
    model: RobotModel | None = None,
    solve: PlannerFunction | None = None,
    envelope: ReachableSpeed | None = None,
    mapping: SpeedMapping | None = None,
    config: ClientConfig | None = None,
    detector_config: DetectorConfig | None = None,
    planner_latency_s: float | None = None,
    tail_s: float = 0.6,
    camera_rate_hz: float = 140.0,
    ball_load_s: float = 0.5,
    physics_dt_s: float | None = None,
    executed: list[Plan] | None = None,
    calibration: Calibration | None = None,
) -> dict[str, Any]:
    """Run ``recording`` through the client and the simulated robot; the JSON payload.

    Args:
        recording: The operator.
        mode: ``"manual"`` or ``"assist"``.
        model: The robot (default: the agile arm).
        solve: The planner function (default in assist mode: :func:`planner_for_latency`).
        envelope: Reachable speed per direction (default: a constant 7 m/s).
        mapping: Speed mapping.
        config: Client settings (``mode`` is overridden by ``mode``).
        detector_config: Detector settings.
        planner_latency_s: Report this planning latency instead of the measured one [s]. At
            most the deadline, no plan is late, and the client waits for no late join
            (``ClientConfig.late_join_ticks`` 0): the planner's priced budget is the deadline.
        tail_s: Simulated time after the recording's end [s].
        camera_rate_hz: Frame rate of the ball's camera samples [Hz].
        ball_load_s: The earliest the ball is put into the head, after the start [s]: once the
            motors hold the arm. It goes in at the first tick after that at which the pocket
            faces up (normal at least ``LOAD_POCKET_UP`` upwards), as a person would place it: a
            pocket facing sideways or down (the hanging arm's faces backwards) loses it at once.
        physics_dt_s: The arm and ball's integration step [s] (default
            :data:`SIMULATE_DT_S`, finer than the simulator's own default: see there).
        executed: A list that gets the plans the arm ran, in order (a throw's plan, then its
            re-plan if the client switched to it: ``TeleopClient.accepted_plans``).
        calibration: The operator's segment calibration (default: from the recording's
            still start, else the ideal one): a part of a longer recording
            (:mod:`throwopt.sim.segments`) uses the whole recording's.
    """
    if len(recording) < 2:
        raise RecordingError("the recording needs at least 2 frames", path=recording.source)
    model = model if model is not None else load_model()
    base = config if config is not None else ClientConfig()
    config = dataclasses.replace(base, mode=mode)
    if planner_latency_s is not None and planner_latency_s <= config.deadline_s:
        # every plan arrives in time at a fixed latency: no late join to wait for, and the
        # planner's priced budget stays the deadline (a join window would double it)
        config = dataclasses.replace(config, late_join_ticks=0)
    if mode == "assist" and solve is None:
        solve = planner_for_latency(model, planner_latency_s)
    if calibration is None:
        try:
            calibration = Calibration.from_still(recording)
        except RecordingError:
            calibration = Calibration.ideal()
    retargeter = Retargeter(model, calibration)
    t0 = float(recording.t_s[0])
    q0 = np.clip(np.zeros(model.nv), model.min_q_rad, model.max_q_rad)
    for frame in recording.frames():
        if frame.has_orientations:
            q0 = Retargeter(model, calibration).retarget(frame)
            break
    clock = FakeClock(t0)
    dt_s = SIMULATE_DT_S if physics_dt_s is None else physics_dt_s
    simulator = ArmSimulator(model, q0, t0_s=t0, with_ball=False, dt_s=dt_s)
    channel = f"throwopt-simulate-{uuid.uuid4().hex}"
    motor_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    client_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    reports: list[TickReport] = []
    try:
        motors = SimulatedMotors(
            motor_bus,
            simulator,
            can_ids=model.arm.can_ids,
            models=[a or "AK80-9" for a in model.actuators],
        )
        driver = AK80Driver.for_robot(client_bus, model)
        sink = LockstepMotors(driver, motors)
        sink.enter_motor_mode()
        port = InProcessPlannerPort(solve, latency_s=planner_latency_s) if solve else None
        client = TeleopClient(
            model,
            source=RecordingSource(recording, start_s=t0),
            motors=sink,
            clock=clock,
            retargeter=retargeter,
            detector=ThrowDetector(detector_config),
            speed_map=SpeedMap(envelope or constant_envelope(7.0), mapping),
            planner=port,
            config=config,
            initial_q_rad=q0,
        )
        period = config.period_s
        ticks = math.ceil((recording.duration_s + tail_s) / period) + 1
        loading = BallLoading()
        for k in range(ticks):
            now = t0 + k * period
            clock.set(max(now, clock.now_s()))
            if loading.loaded_t_s is None and now - t0 >= ball_load_s:
                loading.offer(now, pocket_up(model, simulator), simulator)
            reports.append(client.tick(now))
            simulator.advance(period)
    finally:
        client_bus.shutdown()
        motor_bus.shutdown()
    payload = _payload(recording, mode, model, client, simulator, reports, camera_rate_hz)
    if executed is not None:
        executed.extend(client.accepted_plans)
    payload["ball"]["loaded_t_s"] = loading.loaded_t_s
    up = loading.pocket_up_max
    payload["ball"]["pocket_up_max"] = up if math.isfinite(up) else None
    return payload


def _payload(
    recording: Recording,
    mode: str,
    model: RobotModel,
    client: TeleopClient,
    simulator: ArmSimulator,
    reports: list[TickReport],
    camera_rate_hz: float,
) -> dict[str, Any]:
    period = client.config.period_s
    intent = _planned_intent(client)
    intent_json = None
    if intent is not None:
        intent_json = {
            "t_s": intent.t_s,
            "azimuth_deg": intent.azimuth_deg,
            "elevation_deg": intent.elevation_deg,
            "speed_mps": intent.speed_mps,
            "hand_speed_mps": intent.hand_speed_mps,
        }
    plan_json: dict[str, Any] | None = None
    start_t_s = math.nan
    # the accepted plan's outcome, else the first (a throw may ask twice: plan_attempts)
    outcomes = [r for r in reports if r.plan_outcome is not None]
    taken = next(
        (r for r in outcomes if r.plan_outcome is PlanOutcome.ACCEPTED),
        outcomes[0] if outcomes else None,
    )
    outcome = None if taken is None else taken.plan_outcome
    if taken is not None and outcome is not None:
        accepted = outcome is PlanOutcome.ACCEPTED
        start_t_s = taken.t_s if accepted else math.nan
        check = taken.plan_check
        plan_json = {
            "outcome": outcome.value,
            "start_t_s": taken.t_s if accepted else None,
            "check": None
            if check is None
            else {
                "is_ok": check.is_ok,
                "reason": check.reason,
                "max_torque_ratio": check.max_torque_ratio,
                "max_step_ratio": check.max_step_ratio,
            },
            "attempts": len(outcomes),
            "message": taken.plan_message,
        }
    accepted_plan = _accepted_plan(reports, client)
    if plan_json is not None and accepted_plan is not None:
        first = client.accepted_plans[0]
        plan_json["status"] = accepted_plan.status.value
        plan_json["solve_time_ms"] = first.solve_time_ms
        if accepted_plan.release is not None and first.release is not None:
            # a re-plan releases at its plan's instant: the first plan's release time
            plan_json["release_t_s"] = start_t_s + first.release.t_s
            plan_json["ball_velocity_mps"] = accepted_plan.release.ball_velocity_mps.tolist()
            plan_json["ball_speed_mps"] = float(
                np.linalg.norm(accepted_plan.release.ball_velocity_mps)
            )
    if plan_json is not None:
        plan_json["replan"] = _replan_json(reports, client)
    ball = simulator.ball
    release = ball.release if ball is not None else None
    ball_json: dict[str, Any] = {
        "release_t_s": None,
        "samples": {"t_s": [], "position_m": []},
        "landing_position_m": None,
    }
    measured_json = None
    flight = simulator.ball_flight()
    if release is not None and flight is not None:
        samples = camera_samples(flight, rate_hz=camera_rate_hz)
        ball_json = {
            "release_t_s": release.t_s,
            "release_speed_mps": release.speed_mps,
            "release_velocity_mps": release.velocity_mps.tolist(),
            "samples": {"t_s": samples.t_s.tolist(), "position_m": samples.position_m.tolist()},
            "landing_position_m": flight.landing_position_m.tolist(),
            "rate_hz": samples.rate_hz,
        }
        try:
            measurement = measure_throw(
                samples.t_s, samples.position_m, floor_z_m=simulator.floor_z_m
            )
        except MeasurementError:
            measurement = None
        if measurement is not None:
            measured_json = {
                "azimuth_deg": measurement.azimuth_deg,
                "speed_mps": measurement.speed_mps,
                "launch_speed_mps": measurement.launch_speed_mps,
                "launch_elevation_deg": measurement.launch_elevation_deg,
                "landing_position_m": measurement.landing_position_m.tolist(),
            }
    seamless = client.blender.seamless_report()
    counters = client.counters
    return {
        "mode": mode,
        "source": recording.source,
        "period_s": period,
        "intent": intent_json,
        "commands": _jsonable_report_rows(reports, model.nv),
        "velocity_limit_rad_s": model.max_dq_rad_s.tolist(),
        "ball": ball_json,
        "measured": measured_json,
        "plan": plan_json,
        "seamless": {
            "max_jerk_rad_s3": seamless.max_jerk_rad_s3,
            "entry_max_jerk_rad_s3": seamless.entry_max_jerk_rad_s3.tolist(),
            "handback_max_jerk_rad_s3": seamless.handback_max_jerk_rad_s3.tolist(),
            "manual_max_jerk_rad_s3": _manual_jerk(reports, period).tolist(),
            "handovers": seamless.handovers,
            "alpha_limited_ticks": seamless.alpha_limited_ticks,
        },
        "counters": {
            "ticks": counters.ticks,
            "frames": counters.frames,
            "throws_detected": counters.throws_detected,
            "plans_requested": counters.plans_requested,
            "plans_accepted": counters.plans_accepted,
            "plans_late": counters.plans_late,
            "plans_failed": counters.plans_failed,
            "plans_rejected": counters.plans_rejected,
            "replans_requested": counters.replans_requested,
            "replans_accepted": counters.replans_accepted,
            "replans_late": counters.replans_late,
            "replans_failed": counters.replans_failed,
            "replans_rejected": counters.replans_rejected,
            "motor_faults": counters.motor_faults,
            "mocap_losses": counters.mocap_losses,
            "commands_bounded": counters.commands_bounded,
            "hard_stop_contacts": list(simulator.stop_contacts),
        },
    }


def _planned_intent(client: TeleopClient) -> Intent | None:
    """The intent the accepted plan was requested for (a throw may ask twice, see
    ``ClientConfig.plan_attempts``); without an accepted plan, the throw's first intent."""
    if client.accepted_plans:
        planned = client.accepted_plans[0].request
        for intent in client.intents:
            request = intent.request
            if (
                request is not None
                and planned is not None
                and request.start_q_rad == planned.start_q_rad
                and request.start_dq_rad_s == planned.start_dq_rad_s
                and request.speed_mps == planned.speed_mps
            ):
                return intent
    return client.intents[0] if client.intents else None


def _accepted_plan(reports: list[TickReport], client: TeleopClient) -> Plan | None:
    """The plan the arm threw with: the throw's plan, or its re-plan if the client switched."""
    return client.accepted_plans[-1] if client.accepted_plans else None


def _replan_json(reports: list[TickReport], client: TeleopClient) -> dict[str, Any] | None:
    """The throw's last re-plan (``ClientConfig.replan``), if one was asked for, with what
    became of it and how many were asked for (``count``)."""
    if not client.replans:
        return None
    replan = client.replans[-1]
    taken = next((r for r in reversed(reports) if r.replan_outcome is not None), None)
    return {
        "count": len(client.replans),
        "reason": replan.reason,
        "t_s": replan.t_s,
        "t_peak_s": replan.t_peak_s,
        "hand_speed_mps": replan.hand_speed_mps,
        "from_speed_mps": replan.from_speed_mps,
        "speed_mps": replan.speed_mps,
        "frame": replan.frame,
        "outcome": None
        if taken is None or taken.replan_outcome is None
        else taken.replan_outcome.value,
        "message": "" if taken is None else taken.replan_message,
    }
