"""The plan lifecycle of a throw: request, due, retry, re-plan, switch.

Fed, once per tick, with the tick's time, the throw detector's events, the command just sent
and the arm's measured state (:class:`PlanLifecycle`):

* on ``ThrowStarted`` (assist mode, blender idle), the intent's speed is mapped to robot scale
  (:class:`~throwopt.teleop.speedmap.SpeedMap`), the robot's state at the plan's start (one
  deadline ahead, rounded up to whole ticks) is predicted from the motors' replies with the
  command just sent held (:class:`~throwopt.teleop.predictor.StartStatePredictor`), and the
  plan is requested through the planner port (:class:`Intent`);
* the plan is due at its start: it is taken if it arrived by then, is usable and passes the
  client's own check (:class:`~throwopt.teleop.plancheck.PlanChecker`), and the blender engages
  it; else it is dropped (late, failed or rejected: logged and counted) and the arm stays
  manual;
* when that plan fails, comes late or is rejected while the throw lasts, it is requested once
  more (``ClientConfig.plan_attempts``) from the arm's state then, with the detector's latest
  (refined) forecast;
* the running plan's re-plans, as the forecast moves and at the measured peak, and the switch
  to them, are the :class:`~throwopt.teleop.replan.Replanner`'s.

While the mocap stream is lost no plan or re-plan is asked for, and a plan that falls due is
dropped.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from throwopt.errors import ConfigError, ThrowoptError
from throwopt.motors.command import MotorCommand
from throwopt.operator.events import ForecastUpdated, ThrowEnded, ThrowStarted
from throwopt.operator.forecast import Forecast
from throwopt.operator.handpeak import PeakMeasured
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel
from throwopt.teleop.blend import Blender
from throwopt.teleop.clock import Clock
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.inflight import PlanInFlight, PlanOutcome, count_outcome, start_horizon_s
from throwopt.teleop.plancheck import PlanCheck, PlanChecker
from throwopt.teleop.plannerport import PlannerPort
from throwopt.teleop.predictor import StartStatePredictor
from throwopt.teleop.replan import Replan, Replanner
from throwopt.teleop.speedmap import SpeedMap

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["DueOutcome", "Intent", "PlanLifecycle"]

#: What a plan request not taken ends as, when its throw may ask again.
_RETRIED = (PlanOutcome.LATE, PlanOutcome.FAILED, PlanOutcome.REJECTED)


@dataclass(frozen=True, slots=True)
class Intent:
    """What a detected throw asked for, at robot scale.

    Attributes:
        t_s: Detection time (client clock) [s].
        azimuth_deg, elevation_deg: Forecast direction [deg] (base frame = mocap frame axes).
        hand_speed_mps: Forecast peak hand speed (human) [m/s].
        speed_mps: The mapped robot ball speed [m/s].
        request: The plan request (``None`` in manual mode or when none could be made).
    """

    t_s: float
    azimuth_deg: float
    elevation_deg: float
    hand_speed_mps: float
    speed_mps: float
    request: PlanRequest | None = None


@dataclass(frozen=True, slots=True)
class DueOutcome:
    """What became of the plan or re-plan due at a tick (the fields of
    :class:`~throwopt.teleop.client.TickReport` of the same names)."""

    plan_outcome: PlanOutcome | None = None
    plan_check: PlanCheck | None = None
    plan_message: str = ""
    replan_outcome: PlanOutcome | None = None
    replan_message: str = ""


_NOTHING_DUE = DueOutcome()


class PlanLifecycle:
    """A throw's plan from its request to its end (see the module docstring).

    Args:
        model: The client's robot model (limits for the predicted start state).
        config: The client's settings.
        counters: Where plans are counted.
        clock: The client's clock (how late the tick runs).
        planner: The planner port (``None`` in manual mode).
        speed_map: Hand speed -> robot speed.
        checker: The client's plan check.
        predictor: The start-state prediction.
        blender: The blender that runs the plans.
    """

    def __init__(
        self,
        model: RobotModel,
        config: ClientConfig,
        counters: ClientCounters,
        *,
        clock: Clock,
        planner: PlannerPort | None,
        speed_map: SpeedMap,
        checker: PlanChecker,
        predictor: StartStatePredictor,
        blender: Blender,
    ) -> None:
        self.model = model
        self.config = config
        self.counters = counters
        self.clock = clock
        self.planner = planner
        self.speed_map = speed_map
        self.checker = checker
        self.predictor = predictor
        self.blender = blender
        self.intents: list[Intent] = []
        #: every plan the blender ran, in order: a throw's plan, then its re-plan if it switched
        self.accepted_plans: list[Plan] = []
        self.replanner = Replanner(
            model,
            config,
            counters,
            clock=clock,
            planner=planner,
            speed_map=speed_map,
            checker=checker,
            blender=blender,
            accepted_plans=self.accepted_plans,
        )
        #: the throw under way: its latest forecast, and the plan requests it may still make
        self._throw_forecast: Forecast | None = None
        self._attempts_left = 0
        self._in_flight: PlanInFlight | None = None

    @property
    def replans(self) -> list[Replan]:
        """Every re-plan asked for, in order."""
        return self.replanner.replans

    def follow(self, events: Sequence[object]) -> None:
        """The detector's events of the tick, before its plan is due: the throw's forecast
        follows its updates, and goes when the throw ends."""
        for event in events:
            if isinstance(event, ThrowEnded):
                self._throw_forecast = None
            elif isinstance(event, ForecastUpdated) and self._throw_forecast is not None:
                self._throw_forecast = event.forecast
                self.replanner.note_forecast(event.forecast)

    def forget_throw(self) -> None:
        """Drop the throw under way: its forecast and its remaining plan attempts."""
        self._throw_forecast = None
        self._attempts_left = 0
        self.replanner.drop_peak()

    def cancel(self) -> None:
        """No longer want the plan or re-plan in flight, if any."""
        if self._in_flight is not None:
            self._in_flight.pending.cancel()
            self._in_flight = None

    def take_due(self, now_s: float, *, is_mocap_lost: bool) -> DueOutcome:
        """The plan or re-plan due at the tick at ``now_s`` [s], if any: what became of it.
        While the mocap stream is lost (``is_mocap_lost``) a plan due is dropped."""
        in_flight = self._in_flight
        if in_flight is None or not in_flight.is_due(now_s):
            return _NOTHING_DUE
        if not is_mocap_lost and in_flight.is_waiting(now_s):
            return _NOTHING_DUE  # not back yet: a later tick may still take it, joining late
        self._in_flight = None
        if in_flight.continues is not None:
            outcome, message = self.replanner.take_due(now_s, in_flight)
            return DueOutcome(replan_outcome=outcome, replan_message=message)
        if is_mocap_lost:
            in_flight.pending.cancel()
            self.counters.plans_rejected += 1
            message = "mocap lost: no new plan starts without the operator"
            logger.warning("plan dropped (%s); staying manual", message)
            return DueOutcome(PlanOutcome.REJECTED, None, message)
        plan, outcome, message = in_flight.arrived_plan(now_s)
        if plan is None:
            count_outcome(self.counters, "plans", outcome)
            logger.warning("plan %s; staying manual", message)
            return DueOutcome(outcome, None, message)
        check = self.checker.check(plan, in_flight.request)
        if not check.is_ok:
            self.counters.plans_rejected += 1
            message = f"rejected by the client's check: {check.reason}"
            logger.warning("plan %s; staying manual", message)
            return DueOutcome(PlanOutcome.REJECTED, check, message)
        if not self.blender.is_idle:
            self.counters.plans_rejected += 1
            message = f"arrived while the blender is {self.blender.phase.value}; dropped"
            logger.warning("plan %s", message)
            return DueOutcome(PlanOutcome.REJECTED, check, message)
        # a plan taken after its due tick joins at its frame for this tick: its frames keep
        # their clock, so the release keeps its instant
        late_frames = max(0, round((now_s - in_flight.due_s) / self.config.period_s))
        frames = plan.frames
        if late_frames and (frames is None or late_frames >= frames.release_index):
            self.counters.plans_rejected += 1
            message = f"arrived {late_frames} tick(s) after its start, at or past its release"
            logger.warning("plan %s; staying manual", message)
            return DueOutcome(PlanOutcome.REJECTED, check, message)
        self.blender.engage(plan, start_s=in_flight.due_s if late_frames else now_s)
        self.accepted_plans.append(plan)
        self.counters.plans_accepted += 1
        if late_frames:
            logger.info("plan joins %d frame(s) late, at its frame %d", late_frames, late_frames)
            return DueOutcome(
                PlanOutcome.ACCEPTED, check, f"joined {late_frames} frame(s) late; {plan.message}"
            )
        return DueOutcome(PlanOutcome.ACCEPTED, check, plan.message)

    def react(
        self,
        now_s: float,
        events: Sequence[object],
        commands: Sequence[MotorCommand],
        *,
        measured: tuple[np.ndarray, np.ndarray] | None,
        is_mocap_lost: bool,
        outcome: PlanOutcome | None,
    ) -> tuple[Intent | None, Replan | None]:
        """After the tick's ``commands`` were sent: a throw started (its intent and plan
        request), the re-plan of the running plan at the measured peak, or a plan not taken
        (``outcome``) asked for again. ``measured``: the arm's state the replies measured
        [rad, rad/s], if any. Returns the tick's intent and re-plan, if any."""
        intent = None
        for event in events:
            if isinstance(event, ThrowStarted):
                intent = self._on_throw_started(now_s, event, commands, measured, is_mocap_lost)
            elif isinstance(event, PeakMeasured):
                self.replanner.note_peak(event)
        replan = None
        if self.replanner.has_news and not is_mocap_lost:
            # at once, or once the throw's plan runs (the peak may come before it is due);
            # while mocap is lost the peak is kept until frames come back
            replan, in_flight = self.replanner.maybe_replan(
                now_s, is_request_in_flight=self._in_flight is not None
            )
            if in_flight is not None:
                self._in_flight = in_flight
        if (
            intent is None
            and outcome in _RETRIED
            and self._throw_forecast is not None
            and self._may_request_plan(is_mocap_lost)
        ):
            # ask again: the arm has moved on, and the forecast has been refined since
            self.counters.plans_retried += 1
            logger.info("throw at %.3f s: asking for the plan again", now_s)
            intent = self._intent_and_request(
                now_s, self._throw_forecast, commands, measured, is_mocap_lost
            )
        return intent, replan

    def _on_throw_started(
        self,
        now_s: float,
        event: ThrowStarted,
        commands: Sequence[MotorCommand],
        measured: tuple[np.ndarray, np.ndarray] | None,
        is_mocap_lost: bool,
    ) -> Intent:
        self.counters.throws_detected += 1
        self._throw_forecast = event.forecast
        self._attempts_left = self.config.plan_attempts
        self.replanner.start_throw()
        return self._intent_and_request(now_s, event.forecast, commands, measured, is_mocap_lost)

    def _may_request_plan(self, is_mocap_lost: bool) -> bool:
        """Whether a plan may be requested now: assist mode, the blender idle, no request
        in flight, one of the throw's ``plan_attempts`` left, and the mocap stream not lost."""
        return (
            self.config.mode == "assist"
            and self.blender.is_idle
            and self._in_flight is None
            and self._attempts_left > 0
            and not is_mocap_lost
        )

    def _request_plan(
        self,
        now_s: float,
        forecast: Forecast,
        speed: float,
        commands: Sequence[MotorCommand],
        measured: tuple[np.ndarray, np.ndarray] | None,
    ) -> PlanRequest | None:
        """Ask for the plan of ``forecast`` at ``speed`` (one of the throw's ``plan_attempts``):
        the request sent, or ``None`` when the tick ran too late to ask."""
        self._attempts_left -= 1
        cfg = self.config
        horizon_s = start_horizon_s(now_s, self.clock.now_s(), cfg)
        if horizon_s is None:
            self._attempts_left = 0
            return None
        if measured is not None:
            q_now, dq_now = measured
        else:
            q_now = np.array([c.p_rad for c in commands])
            dq_now = np.array([c.v_rad_s for c in commands])
        q_start, dq_start = self.predictor.predict(
            q_now, dq_now, commands, horizon_s, period_s=cfg.period_s
        )
        q_start = np.clip(q_start, self.model.min_q_rad, self.model.max_q_rad)
        dq_start = np.clip(dq_start, -self.model.max_dq_rad_s, self.model.max_dq_rad_s)
        # due at now_s + horizon_s, at least deadline_s from now, and it may still be taken
        # late_join_ticks after that: the planner gets deadline_s and that window to solve,
        # and its reply is awaited until then (back by the due tick, it starts at frame 0)
        join_s = cfg.late_join_ticks * cfg.period_s
        wait_s = now_s + horizon_s - self.clock.now_s() + join_s
        budget_s = min(cfg.deadline_s + join_s, wait_s)
        request = PlanRequest(
            azimuth_deg=float(forecast.azimuth_deg),
            elevation_deg=float(forecast.elevation_deg),
            speed_mps=float(speed),
            start_q_rad=tuple(float(x) for x in q_start),
            start_dq_rad_s=tuple(float(x) for x in dq_start),
            agility=cfg.agility,
            timeout_ms=budget_s * 1e3,
        )
        if self.planner is None:
            raise ConfigError("assist mode needs a planner port")
        self.counters.plans_requested += 1
        try:
            pending = self.planner.submit(request, now_s=now_s, deadline_s=wait_s)
        except ThrowoptError as exc:
            self.counters.plans_failed += 1
            logger.warning("plan request failed: %s; staying manual", exc)
        else:
            due_s = now_s + horizon_s
            join_until_s = (
                due_s + cfg.late_join_ticks * cfg.period_s if cfg.late_join_ticks else None
            )
            self._in_flight = PlanInFlight(pending, request, due_s, join_until_s=join_until_s)
        return request

    def _intent_and_request(
        self,
        now_s: float,
        forecast: Forecast,
        commands: Sequence[MotorCommand],
        measured: tuple[np.ndarray, np.ndarray] | None,
        is_mocap_lost: bool,
    ) -> Intent:
        """The intent of ``forecast`` and, in assist mode with the blender idle, its plan
        request (one of the throw's ``plan_attempts``)."""
        try:
            speed = self.speed_map.robot_speed_mps(
                forecast.peak_speed_mps, forecast.azimuth_deg, forecast.elevation_deg
            )
        except ThrowoptError as exc:
            logger.warning("throw at %.3f s: no intent (%s)", now_s, exc)
            return Intent(
                now_s,
                forecast.azimuth_deg,
                forecast.elevation_deg,
                forecast.peak_speed_mps,
                math.nan,
            )
        request = (
            self._request_plan(now_s, forecast, speed, commands, measured)
            if self._may_request_plan(is_mocap_lost)
            else None
        )
        intent = Intent(
            t_s=float(now_s),
            azimuth_deg=float(forecast.azimuth_deg),
            elevation_deg=float(forecast.elevation_deg),
            hand_speed_mps=float(forecast.peak_speed_mps),
            speed_mps=float(speed),
            request=request,
        )
        self.intents.append(intent)
        logger.info(
            "throw at %.3f s: azimuth %.1f deg, elevation %.1f deg, hand %.1f -> robot %.2f m/s",
            now_s,
            intent.azimuth_deg,
            intent.elevation_deg,
            intent.hand_speed_mps,
            intent.speed_mps,
        )
        return intent
