"""The headless teleop client core: one 100 Hz tick from mocap frames to MIT frames.

Per tick (:meth:`TeleopClient.tick`):

1. the mocap frames that arrived since the last tick go through the detector (every frame) and
   the retargeter (the latest gives the manual target);
2. the manual target is limited to the joint limits and to ``manual_velocity_share`` of the
   velocity limit per tick, with gravity compensation as feed-forward
   (:class:`~throwopt.teleop.manual.ManualCommand`);
3. a plan requested earlier is due: it is taken if it arrived by its deadline, is usable and
   passes the client's own check (:class:`~throwopt.teleop.plancheck.PlanChecker`), else it is
   dropped (late, failed or rejected: logged and counted) and the arm stays manual. One not
   back yet may still be taken at the next ``ClientConfig.late_join_ticks`` ticks, joining at
   its frame for that tick;
4. the blender (:class:`~throwopt.teleop.blend.Blender`) gives the command; it is sent to the
   motors;
5. on ``ThrowStarted`` (assist mode, blender idle): the intent's speed is mapped to robot scale
   (:class:`~throwopt.teleop.speedmap.SpeedMap`), the robot's state at the plan's start (one
   deadline ahead, rounded up to whole ticks) is predicted from the motors' replies with the
   command just sent held (:class:`~throwopt.teleop.predictor.StartStatePredictor`), and the plan
   is requested through the planner port (:class:`~throwopt.teleop.lifecycle.PlanLifecycle`);
6. when that plan fails, comes late or is rejected while the throw lasts, it is requested once
   more (``ClientConfig.plan_attempts``) from the arm's state then, with the detector's latest
   (refined) forecast;
7. when a refined forecast moves the throw's speed or direction by more than
   ``ClientConfig.replan_forecast_min_change`` / ``replan_forecast_min_deg``, or once the hand's
   peak speed has been *measured* (:class:`~throwopt.operator.handpeak.PeakMeter`, about 30 ms
   after the peak) and it asks for a robot speed that differs from the plan's by
   ``ClientConfig.replan_min_change`` or more, while the plan runs, it is re-planned to that:
   from its own state a deadline ahead, releasing at the same instant, warm-started from its own
   tail (:meth:`~throwopt.planner.result.Plan.continuation`). The re-plan goes through
   the same check, and the blender switches to it at its first frame
   (:meth:`~throwopt.teleop.blend.Blender.switch`); a re-plan that is late, fails or is rejected
   leaves the running plan in charge (:class:`~throwopt.teleop.replan.Replanner`).

A motor fault (no reply in time, an error code, a refused frame) puts the client in a defined
safe state (:class:`~throwopt.teleop.safestate.SafeState`,
:class:`~throwopt.teleop.config.FaultPolicy`): hold the last measured position with damping, or
exit motor mode. It stays there until :meth:`TeleopClient.clear_fault` (given the arm's
position measured then: required after EXIT, where the arm fell limp). A HOLD command the
motors do not acknowledge is counted (``ClientCounters.holds_unacknowledged``); the first is
logged, then a count at most every ``ClientConfig.fault_log_interval_s`` and once more at the
end of :func:`run` (:meth:`TeleopClient.log_summary`), not a line per tick.

**Mocap loss.** When no frame has been used for longer than ``ClientConfig.mocap_timeout_s``
(default 100 ms; counted from the first tick until the first frame), the mocap stream counts as
lost (:class:`~throwopt.teleop.intake.MocapIntake`): the tick reports
:class:`~throwopt.teleop.intake.MocapLost` (once; logged once as a warning, counted in
``ClientCounters.mocap_losses``) and, once frames are used again,
:class:`~throwopt.teleop.intake.MocapRestored`. While it is lost:

* the manual command holds the position it was last commanded to (its target is frozen there;
  the joint limits and the lead limit still apply). When frames come back, the new target is
  reached through the same filter and per-tick rate limit as always: no jump;
* a plan already running goes on to its end and hands back to the held manual command (it does
  not need mocap), and a re-plan of it already asked for may still be taken;
* no new plan starts: none is asked for (nor a re-plan of the running one), and a plan that
  falls due is dropped (counted in ``ClientCounters.plans_rejected``, "mocap lost");
* the throw under way (the detector, the peak meter, the throw's forecast, its measured peak
  and its plan attempts left) is kept as it was: whether its frames are gone or were only held
  up cannot be known until frames come back.

When frames come back, the first frame used is compared with the last one used before the loss,
by *frame time* (the mocap's own clock ``t_s``), before the detector sees it:

* no more than ``mocap_timeout_s`` apart: nothing is missing, the frames were only late (a
  stalled machine or network delivering them in a burst). The throw under way goes on: the
  burst feeds the same detector and peak meter, so the throw is not detected a second time and
  its measured peak still re-plans the running plan (from the frame the delay allows);
* further apart (or no frame before, or a restarted stream): the frames of the gap are gone,
  the throw under way is forgotten (the detector and the peak meter start afresh, its forecast,
  peak and remaining plan attempts are dropped: it is not asked for again).

:class:`~throwopt.teleop.intake.MocapRestored` says which (``frame_gap_s``, ``is_throw_kept``),
and so does its log line.

The command never steps further in one tick than the velocity limit allows: the manual target
moves by at most ``manual_velocity_share`` of it per period, scaled down for a tick that comes
sooner than a period after the one before (two ticks close together after a stall of the loop
each move only by the time between them: the manual command then lags a little more, which is
safe; a tick that runs late does not move further than a period's step), the blend by at most
``BlendConfig.velocity_margin`` of it per tick, and the command sent is bounded once more
against the one sent before (:class:`~throwopt.teleop.stepbound.StepBound`); a blend output
that is not finite is never sent (the last command sent is held instead). The manual command
starts at ``initial_q_rad`` (the arm's measured position, in the teleop service), after
:meth:`TeleopClient.clear_fault` at the arm's position measured then, and moves from there to
the operator's pose at that rate. The one exception is the HOLD safe state: it commands the
arm's last measured position, with soft gains.

Everything is injected: the mocap source, the planner port, the motors and the clock, so the
same core runs lock-step in ``throwopt simulate`` and in real time in the teleop service
(:func:`run`).

:class:`TeleopClient` holds the parts, each a small state machine fed with values and a time:
the mocap intake (:mod:`throwopt.teleop.intake`), the manual command
(:mod:`throwopt.teleop.manual`), the plan lifecycle (:mod:`throwopt.teleop.lifecycle`,
:mod:`throwopt.teleop.replan`), the blender (:mod:`throwopt.teleop.blend`), the final step bound
(:mod:`throwopt.teleop.stepbound`) and the safe state (:mod:`throwopt.teleop.safestate`);
:meth:`TeleopClient.tick` runs them in the order above.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from throwopt.errors import ConfigError, MotorError
from throwopt.operator.events import ThrowEnded, ThrowEvent, ThrowStarted
from throwopt.operator.handpeak import PeakMeasured, PeakMeter
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import ArmFrame
from throwopt.operator.retarget import Retargeter
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel
from throwopt.teleop.blend import Blender, BlendOutput
from throwopt.teleop.clock import Clock, RateLimiter
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.inflight import PlanOutcome
from throwopt.teleop.intake import MocapIntake, MocapLost, MocapRestored
from throwopt.teleop.lifecycle import Intent, PlanLifecycle
from throwopt.teleop.manual import ManualCommand
from throwopt.teleop.plancheck import PlanCheck, PlanChecker
from throwopt.teleop.plannerport import PlannerPort
from throwopt.teleop.predictor import StartStatePredictor
from throwopt.teleop.replan import Replan
from throwopt.teleop.safestate import MotorSink, SafeState
from throwopt.teleop.source import MocapSource
from throwopt.teleop.speedmap import SpeedMap
from throwopt.teleop.stepbound import StepBound

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["ClientEvent", "TeleopClient", "TickReport", "run"]

#: What a tick reports as happened: the detector's events, the peak meter's, and the mocap
#: stream's loss and return.
ClientEvent = ThrowEvent | PeakMeasured | MocapLost | MocapRestored


@dataclass(frozen=True, slots=True)
class TickReport:
    """One tick of the client.

    Attributes:
        t_s: The tick's time [s].
        output: The blended command (``None`` in the safe state).
        events: Detector events of this tick.
        intent: A throw detected in this tick, if any.
        plan_outcome: What became of a plan this tick (accepted / late / failed / rejected).
        plan_check: The check of the plan taken this tick, if one was checked.
        plan_message: Why, for the plan taken this tick (the planner's message, the check's
            reason, or when it arrived); ``""`` without one.
        replan: A re-plan asked for this tick, if any.
        replan_outcome: What became of a re-plan due this tick (accepted: the blender switched
            to it; late / failed / rejected: the running plan goes on).
        replan_message: Why, for that re-plan.
        measured_q_rad, measured_dq_rad_s: The motors' replies (``None`` if none) [rad, rad/s].
            In the HOLD safe state, the replies to this tick's hold command (``None`` when the
            motors did not acknowledge it).
        latest_frame_arrival_s: Arrival time of the newest mocap frame used [s].
        commands_sent_s: When this tick's CAN frames were sent [s].
        fault: A motor fault message, if one happened this tick.
        is_safe_state: Whether the client is in its safe state.
        hold_q_rad: In the HOLD safe state, the position commanded (sent whether or not the
            motors acknowledged it) [rad]; ``None`` otherwise.
        is_mocap_lost: Whether the mocap stream counts as lost after this tick
            (``ClientConfig.mocap_timeout_s``).
    """

    t_s: float
    output: BlendOutput | None
    events: tuple[ClientEvent, ...] = ()
    intent: Intent | None = None
    plan_outcome: PlanOutcome | None = None
    plan_check: PlanCheck | None = None
    plan_message: str = ""
    replan: Replan | None = None
    replan_outcome: PlanOutcome | None = None
    replan_message: str = ""
    measured_q_rad: np.ndarray | None = None
    measured_dq_rad_s: np.ndarray | None = None
    latest_frame_arrival_s: float | None = None
    commands_sent_s: float | None = None
    fault: str | None = None
    is_safe_state: bool = False
    hold_q_rad: np.ndarray | None = None
    is_mocap_lost: bool = False


class TeleopClient:
    """The teleop client core (see the module docstring).

    Args:
        model: The client's own robot model (limits, dynamics for prediction and checking).
        source: Mocap frames.
        motors: The motors (an :class:`~throwopt.motors.driver.AK80Driver` or a lock-step adapter).
        clock: Time of the commands' send stamps.
        retargeter: Frames -> joint angles.
        detector: The throw detector.
        speed_map: Intent speed -> robot speed (with the envelope).
        planner: The planner port (may be ``None`` in manual mode).
        config: Settings.
        initial_q_rad: The manual target before the first frame, and where the manual
            command starts: it moves from there to the operator's pose at the manual rate
            limit (give the arm's measured position). Default: the first target is commanded
            as it is (the first reply's position, else the zero pose, or the first frame's).
        checker: The client's plan check (default: :class:`PlanChecker` of ``model`` with
            ``config.plan_check``).
    """

    def __init__(
        self,
        model: RobotModel,
        *,
        source: MocapSource,
        motors: MotorSink,
        clock: Clock,
        retargeter: Retargeter,
        detector: ThrowDetector,
        speed_map: SpeedMap,
        planner: PlannerPort | None = None,
        config: ClientConfig | None = None,
        initial_q_rad: np.ndarray | None = None,
        checker: PlanChecker | None = None,
    ) -> None:
        self.model = model
        self.source = source
        self.motors = motors
        self.clock = clock
        self.retargeter = retargeter
        self.detector = detector
        self.speed_map = speed_map
        self.planner = planner
        self.config = config if config is not None else ClientConfig()
        if self.config.mode == "assist" and planner is None:
            raise ConfigError("assist mode needs a planner port")
        n = model.nv
        for name in ("manual_kp_nm_rad", "manual_kd_nm_s_rad"):
            if len(getattr(self.config, name)) != n:
                raise ConfigError(f"config.{name} needs {n} values")
        self.checker = (
            checker if checker is not None else PlanChecker(model, self.config.plan_check)
        )
        self.predictor = StartStatePredictor(model)
        unloaded = model.pin_model
        unloaded_data = unloaded.createData()

        def feedforward(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
            return np.array(pin.rnea(unloaded, unloaded_data, q, dq, ddq))

        self.blender = Blender(model.max_dq_rad_s, self.config.blend, feedforward=feedforward)
        self.peak_meter = PeakMeter(self.config.peak_meter)
        self.counters = ClientCounters()
        if self.checker.counters is None:  # each rejection counted by its kind
            self.checker.counters = self.counters
        self.intake = MocapIntake(self.config, self.counters)
        self.manual = ManualCommand(model, self.config, initial_q_rad)
        self.bound = StepBound(model, self.config, self.counters, self.manual)
        self.safe_state = SafeState(
            model, self.config, self.counters, motors=motors, clock=clock, bound=self.bound
        )
        self.plans = PlanLifecycle(
            model,
            self.config,
            self.counters,
            clock=clock,
            planner=planner,
            speed_map=speed_map,
            checker=self.checker,
            predictor=self.predictor,
            blender=self.blender,
        )

    # ------------------------------------------------------------------ state
    @property
    def is_safe_state(self) -> bool:
        return self.safe_state.is_active

    @property
    def is_mocap_lost(self) -> bool:
        """Whether the mocap stream counts as lost (``ClientConfig.mocap_timeout_s``)."""
        return self.intake.is_lost

    @property
    def intents(self) -> list[Intent]:
        """Every throw's intent, in order (a throw asked again adds one more)."""
        return self.plans.intents

    @property
    def replans(self) -> list[Replan]:
        """Every re-plan asked for, in order."""
        return self.plans.replans

    @property
    def accepted_plans(self) -> list[Plan]:
        """Every plan the blender ran, in order: a throw's plan, then its re-plan if it
        switched."""
        return self.plans.accepted_plans

    def clear_fault(self, measured_q_rad: np.ndarray | Sequence[float] | None = None) -> None:
        """Leave the safe state: manual control resumes from the next tick, from the arm's
        position now, at the manual rate limit (the manual command, the final step bound and
        the measured state all start there: no jump).

        Args:
            measured_q_rad: The arm's measured position now [rad], joint order of the model.
                After the EXIT policy it is required: the motors are out of motor mode and the
                arm fell limp, so enter motor mode again first and give the positions of its
                replies. Under HOLD it may be left out: the replies to the last acknowledged
                hold command are used (the position at the fault if none was acknowledged).
                Outside the safe state nothing is done (it is checked all the same).

        Raises:
            ConfigError: ``measured_q_rad`` is missing after the EXIT policy.
            StateError: ``measured_q_rad`` has the wrong length or is not finite.
        """
        is_cleared, q = self.safe_state.clear(measured_q_rad)
        if not is_cleared:
            return
        self.manual.resume(q)
        if self.intake.is_lost:
            self.manual.hold()  # no operator to follow: hold there

    def log_summary(self) -> None:
        """Log the counts of the faults logged only now and then (:func:`run` calls it at its
        end): HOLD commands not acknowledged, commands held back to the velocity limit, blend
        outputs not finite."""
        self.safe_state.flush_log()
        self.bound.flush_logs()

    # ------------------------------------------------------------------ the tick
    def tick(self, now_s: float) -> TickReport:
        """Run one control tick at ``now_s`` [s] (call once per period).

        The command sent is the blender's, bounded once more against the one sent last tick:
        no joint moves further than ``BlendConfig.velocity_margin`` of its velocity limit
        times ``period_s`` (the blend keeps to that by itself; should its inputs ever leave it
        no way to, the step is held back there, counted in ``ClientCounters.commands_bounded``
        and logged, and the report's ``output`` carries the command as sent). A blend output
        that is not finite is not sent: the last command sent is held (zero velocity, gravity
        feed-forward, manual gains), counted in ``ClientCounters.commands_not_finite`` and
        logged.

        Time between ticks: the manual target's step is scaled to the time since the last tick
        (``min(1, (now_s - last tick's now_s) / period_s)`` of a period's step), so two ticks
        close together after a stall of the loop move it only as far as the time between
        them allows. A plan's frames follow the plan's own time grid instead: each tick takes
        the frame for its time, ``round((now_s - start_s) / period_s)``, whatever the time
        since the last tick, so a tick that runs late skips ahead to its frame (held to one
        step by the bound above) and two ticks close together after a stall each take the
        plan's frame for their time (the next one, or the same): the plan keeps its timing,
        the release instant above all.
        """
        self.counters.ticks += 1
        if self.safe_state.is_active:
            return self._safe_tick(now_s)
        events = self._read_frames(now_s)
        if any(isinstance(event, ThrowEnded) for event in events):
            self.manual.release_ball()
        self.plans.follow(events)
        manual = self.manual.step(now_s, self._measured_q_rad())
        due = self.plans.take_due(now_s, is_mocap_lost=self.intake.is_lost)
        output = self.bound.apply(now_s, self.blender.step(now_s, manual), self._measured_q_rad())
        commands = output.motor_commands()
        sent_s, fault = self.safe_state.exchange(now_s, commands)
        if fault is not None:
            return self._enter_safe_state(now_s, fault, output, tuple(events), sent_s)
        measured = self.safe_state.measured
        intent, replan = self.plans.react(
            now_s,
            events,
            commands,
            measured=measured,
            is_mocap_lost=self.intake.is_lost,
            outcome=due.plan_outcome,
        )
        return TickReport(
            t_s=float(now_s),
            output=output,
            events=tuple(events),
            intent=intent,
            plan_outcome=due.plan_outcome,
            plan_check=due.plan_check,
            plan_message=due.plan_message,
            replan=replan,
            replan_outcome=due.replan_outcome,
            replan_message=due.replan_message,
            measured_q_rad=None if measured is None else measured[0],
            measured_dq_rad_s=None if measured is None else measured[1],
            latest_frame_arrival_s=self.intake.latest_arrival_s,
            commands_sent_s=sent_s,
            is_mocap_lost=self.intake.is_lost,
        )

    # ------------------------------------------------------------------ internals
    def _measured_q_rad(self) -> np.ndarray | None:
        """The arm's position the motors' replies last measured [rad], if any."""
        measured = self.safe_state.measured
        return None if measured is None else measured[0]

    def _read_frames(self, now_s: float) -> list[ClientEvent]:
        """Take the frames that have arrived, in time order (the intake's verdict on each):
        the detector's and the peak meter's events, the newest manual target, and the mocap
        watch's :class:`MocapLost` or :class:`MocapRestored`."""
        events: list[ClientEvent] = []
        for received in self.source.poll(now_s):
            admission = self.intake.admit(received)
            if not admission.is_used:
                continue
            if admission.is_restart:
                # that throw's frames are gone with its stream: no plan for it, and no retry
                self._forget_throw()
                self.manual.reset_filter()
                self.plans.cancel()
            if admission.has_gap:
                # the throw under way cannot be followed across the gap: no plan for it, no
                # retry, and no re-plan from its peak
                self._forget_throw()
                self.plans.replanner.drop_peak()
            events.extend(self._throw_events(received.frame))
            self.manual.follow(self.retargeter.retarget(received.frame), received.frame.t_s)
        change = self.intake.watch(
            now_s,
            is_stream_over=bool(getattr(self.source, "is_exhausted", False)),
            is_safe_state=self.safe_state.is_active,
        )
        if isinstance(change, MocapLost):
            self.manual.hold()  # the target is where the command is
        if change is not None:
            events.append(change)
        return events

    def _throw_events(self, frame: ArmFrame) -> list[ClientEvent]:
        """One frame through the detector and the peak meter: their events."""
        events: list[ClientEvent] = []
        for event in self.detector.update(frame):
            events.append(event)
            if isinstance(event, ThrowStarted):
                # not stopped at ThrowEnded: the detector ends a throw as the hand slows,
                # which can be before the peak's window is complete
                self.peak_meter.start(event.t_detected_s)
        peak = self.peak_meter.update(frame.t_s, frame.hand_m)
        if peak is not None:
            events.append(peak)
        return events

    def _forget_throw(self) -> None:
        """Drop the throw under way: the detector and the peak meter start afresh, its
        forecast and its remaining plan attempts go."""
        self.detector.reset()
        self.peak_meter.reset()
        self.plans.forget_throw()

    def _enter_safe_state(
        self,
        now_s: float,
        exc: MotorError,
        output: BlendOutput,
        events: tuple[ClientEvent, ...],
        sent_s: float | None,
    ) -> TickReport:
        self.blender.reset()
        self.plans.cancel()
        message = self.safe_state.enter(now_s, exc, output)
        return TickReport(
            t_s=float(now_s),
            output=None,
            events=events,
            commands_sent_s=sent_s,
            fault=message,
            is_safe_state=True,
            hold_q_rad=self.safe_state.hold_q_rad,
            is_mocap_lost=self.intake.is_lost,
        )

    def _safe_tick(self, now_s: float) -> TickReport:
        # the frames are read so that the detector and retargeter stay current; of their
        # events only the mocap watch's are reported (no throw is served in the safe state)
        events = self._read_frames(now_s)
        measured = self.safe_state.hold(now_s)
        return TickReport(
            t_s=float(now_s),
            output=None,
            events=tuple(e for e in events if isinstance(e, MocapLost | MocapRestored)),
            measured_q_rad=None if measured is None else measured[0],
            measured_dq_rad_s=None if measured is None else measured[1],
            is_safe_state=True,
            hold_q_rad=self.safe_state.hold_q_rad,
            is_mocap_lost=self.intake.is_lost,
        )


def run(
    client: TeleopClient,
    limiter: RateLimiter,
    *,
    duration_s: float | None = None,
    stop: threading.Event | None = None,
    on_tick: Callable[[TickReport], None] | None = None,
) -> int:
    """Run ``client`` paced by ``limiter`` until ``duration_s`` [s] passed or ``stop`` is set.

    Returns the number of ticks run. Late ticks are counted (and logged) by the limiter; at
    the end the client logs the counts of the faults it logs only now and then
    (:meth:`TeleopClient.log_summary`).
    """
    clock = limiter.clock
    start = clock.now_s()
    ticks = 0
    limiter.reset()
    while True:
        now = clock.now_s()
        if duration_s is not None and now - start >= duration_s - 1e-12:
            break
        if stop is not None and stop.is_set():
            break
        report = client.tick(now)
        ticks += 1
        if on_tick is not None:
            on_tick(report)
        limiter.sleep()
    client.log_summary()
    return ticks
