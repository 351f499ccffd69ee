"""The headless teleop client core: one 100 Hz tick from mocap frames to MIT frames.

Per tick (:meth:`TeleopClient.tick`):

1. the mocap frames that arrived since the last tick go through the detector (every frame) and
   the retargeter (the latest gives the manual target);
2. the manual target is limited to the joint limits and to ``manual_velocity_share`` of the
   velocity limit per tick, with gravity compensation as feed-forward (:class:`ManualTarget`);
3. a plan requested earlier is due: it is taken if it arrived by its deadline, is usable and
   passes the client's own check (:class:`~throwopt.teleop.plancheck.PlanChecker`), else it is dropped
   (late, failed or rejected: logged and counted) and the arm stays manual;
4. the blender (:class:`~throwopt.teleop.blend.Blender`) gives the command; it is sent to the motors;
5. on ``ThrowStarted`` (assist mode, blender idle): the intent's speed is mapped to robot scale
   (:class:`~throwopt.teleop.speedmap.SpeedMap`), the robot's state at the plan's start (one deadline
   ahead, rounded up to whole ticks) is predicted from the motors' replies with the command just
   sent held (:class:`StartStatePredictor`), and the plan is requested through the planner port;
6. when that plan fails, comes late or is rejected while the throw lasts, it is requested once
   more (``ClientConfig.plan_attempts``) from the arm's state then, with the detector's latest
   (refined) forecast;
7. once the hand's peak speed has been *measured* (:class:`~throwopt.operator.handpeak.PeakMeter`, about
   30 ms after the peak) while the plan runs, and it asks for a robot speed that differs from the
   plan's by ``ClientConfig.replan_min_change`` or more, the running plan is re-planned to that
   speed: from its own state a deadline ahead, releasing at the same instant, warm-started from
   its own tail (:meth:`~throwopt.planner.result.Plan.continuation`). The re-plan goes through
   the same check, and the blender switches to it at its first frame
   (:meth:`~throwopt.teleop.blend.Blender.switch`); a re-plan that is late, fails or is rejected
   leaves the running plan in charge.

A motor fault (no reply in time, an error code, a refused frame) puts the client in a defined
safe state (:class:`FaultPolicy`): hold the last measured position with damping, or exit motor
mode. It stays there until :meth:`TeleopClient.clear_fault` (given the arm's position measured
then: required after EXIT, where the arm fell limp). A HOLD command the motors do not
acknowledge is counted (``ClientCounters.holds_unacknowledged``); the first is logged, then a
count at most every ``ClientConfig.fault_log_interval_s`` and once more at the end of
:func:`run` (:meth:`TeleopClient.log_summary`), not a line per tick.

**Mocap loss.** When no frame has been used for longer than ``ClientConfig.mocap_timeout_s``
(default 100 ms; counted from the first tick until the first frame), the mocap stream counts as
lost: the tick reports :class:`MocapLost` (once; logged once as a warning, counted in
``ClientCounters.mocap_losses``) and, once frames are used again, :class:`MocapRestored`. While
it is lost:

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

:class:`MocapRestored` says which (``frame_gap_s``, ``is_throw_kept``), and so does its log line.

The command never steps further in one tick than the velocity limit allows: the manual target
moves by at most ``manual_velocity_share`` of it per period, scaled down for a tick that comes
sooner than a period after the one before (two ticks close together after a stall of the loop
each move only by the time between them: the manual command then lags a little more, which is
safe; a tick that runs late does not move further than a period's step), the blend by at most
``BlendConfig.velocity_margin`` of it per tick, and the command sent is bounded once more
against the one sent before (:meth:`TeleopClient.tick`); a blend output that is not finite is
never sent (the last command sent is held instead). The manual command starts at
``initial_q_rad`` (the arm's measured position, in the teleop service), after
:meth:`TeleopClient.clear_fault` at the arm's position measured then, and moves from there to
the operator's pose at that rate. The one exception is the HOLD safe state: it commands the
arm's last measured position, with soft gains.

Everything is injected: the mocap source, the planner port, the motors and the clock, so the
same core runs lock-step in ``throwopt simulate`` and in real time in the teleop service
(:func:`run`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

import numpy as np
import pinocchio as pin

from throwopt.errors import ConfigError, MotorError, StateError, ThrowoptError
from throwopt.motors.ak80 import MotorReply
from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import MotorTimeoutError
from throwopt.operator.filters import OneEuroConfig, OneEuroFilter
from throwopt.operator.handpeak import PeakMeasured, PeakMeter, PeakMeterConfig
from throwopt.operator.intent import (
    Forecast,
    ForecastUpdated,
    ThrowDetector,
    ThrowEnded,
    ThrowEvent,
    ThrowStarted,
)
from throwopt.operator.recording import ArmFrame, Recording
from throwopt.operator.retarget import Retargeter
from throwopt.planner.result import Plan, PlanRequest, PlanStatus
from throwopt.robot.model import RobotModel
from throwopt.teleop.blend import BlendConfig, Blender, BlendOutput, BlendPhase, ManualTarget
from throwopt.teleop.clock import Clock, RateLimiter
from throwopt.teleop.plancheck import PlanCheck, PlanChecker
from throwopt.teleop.speedmap import SpeedMap

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "ClientConfig",
    "ClientCounters",
    "ClientEvent",
    "FaultPolicy",
    "InProcessPlannerPort",
    "Intent",
    "MocapLost",
    "MocapRestored",
    "MocapSource",
    "MotorSink",
    "PendingPlan",
    "PlanOutcome",
    "PlanReply",
    "PlannerFunction",
    "PlannerPort",
    "QueueSource",
    "ReceivedFrame",
    "RecordingSource",
    "Replan",
    "StartStatePredictor",
    "TeleopClient",
    "ThreadedPlannerPort",
    "TickReport",
    "run",
]


@dataclass(frozen=True, slots=True)
class MocapLost:
    """No mocap frame used for longer than ``ClientConfig.mocap_timeout_s`` (see the module
    docstring: the manual command holds, no new plan starts, the throw under way is kept until
    frames come back and show whether any are missing).

    Attributes:
        t_s: The tick that noticed (client clock) [s].
        last_arrival_s: When the newest frame used arrived (client clock) [s]; ``None``: no
            frame since the client's first tick.
        is_stream_over: The source says it has no more frames (a replayed recording ended).
    """

    t_s: float
    last_arrival_s: float | None
    is_stream_over: bool = False


@dataclass(frozen=True, slots=True)
class MocapRestored:
    """Mocap frames used again after a :class:`MocapLost`.

    Attributes:
        t_s: The tick that used them (client clock) [s].
        lost_for_s: From the tick that noticed the loss to this one [s].
        frame_gap_s: Frame time (mocap clock) from the last frame used before the loss to the
            first one used after it [s]; ``inf`` when no frame was used before, negative when
            the stream restarted its clock.
        is_throw_kept: Whether the throw under way was kept: the frames were only late
            (``0 < frame_gap_s <= mocap_timeout_s``). Otherwise it was forgotten (module
            docstring, "Mocap loss").
    """

    t_s: float
    lost_for_s: float
    frame_gap_s: float = math.inf
    is_throw_kept: bool = False


#: What a tick reports as happened: the detector's events, the peak meter's, and the mocap
#: stream's loss and return.
ClientEvent = ThrowEvent | PeakMeasured | MocapLost | MocapRestored

#: A planner as a function: ``(request, deadline_s) -> Plan`` (e.g. ``ZenohPlanner``).
PlannerFunction = Callable[[PlanRequest, float], Plan]


# ---------------------------------------------------------------------------------- ports
@dataclass(frozen=True, slots=True)
class ReceivedFrame:
    """A mocap frame and when it reached the client (client clock) [s]."""

    frame: ArmFrame
    arrival_s: float


class MocapSource(Protocol):
    """Where mocap frames come from."""

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        """Every frame that arrived since the last poll, oldest first."""
        ...


class MotorSink(Protocol):
    """The motors, as :class:`throwopt.motors.driver.AK80Driver` offers them."""

    def send_commands(self, commands: Sequence[MotorCommand]) -> None: ...

    def collect_replies(self, *, timeout_s: float | None = None) -> tuple[MotorReply, ...]: ...

    def safe_stop(self) -> tuple[int, ...]: ...


@dataclass(frozen=True, slots=True)
class PlanReply:
    """A planner's answer and when it arrived (client clock) [s]. Also a resolved
    :class:`PendingPlan`: ``poll`` returns it once ``now_s >= arrived_s``."""

    plan: Plan
    arrived_s: float

    @classmethod
    def ready(cls, plan: Plan, *, arrived_s: float) -> PlanReply:
        return cls(plan, float(arrived_s))

    def poll(self, now_s: float) -> PlanReply | None:
        return self if now_s >= self.arrived_s - 1e-12 else None

    def cancel(self) -> None:
        return None


class PendingPlan(Protocol):
    """A plan request in flight."""

    def poll(self, now_s: float) -> PlanReply | None:
        """The reply if it has arrived by ``now_s``, else ``None`` (never blocks)."""
        ...

    def cancel(self) -> None:
        """The client no longer wants the answer."""
        ...


class PlannerPort(Protocol):
    """How the client asks for plans."""

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float) -> PendingPlan:
        """Send ``request`` at ``now_s``; the answer is wanted within ``deadline_s`` [s]."""
        ...


class InProcessPlannerPort:
    """Solves synchronously in ``submit`` (lock-step simulation).

    The reply's arrival time is ``now_s`` plus the measured wall-clock solve time, or plus
    ``latency_s`` when given (deterministic runs).

    Args:
        solve: The planner function.
        latency_s: Fixed latency to report instead of the measured one [s].
    """

    def __init__(self, solve: PlannerFunction, *, latency_s: float | None = None) -> None:
        self.solve = solve
        self.latency_s = latency_s
        self.last_solve_s = math.nan

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float) -> PendingPlan:
        start = time.perf_counter()
        plan = self.solve(request, deadline_s)
        self.last_solve_s = time.perf_counter() - start
        latency = self.last_solve_s if self.latency_s is None else self.latency_s
        return PlanReply.ready(plan, arrived_s=now_s + latency)


class _ThreadedPending:
    def __init__(self) -> None:
        self.reply: PlanReply | None = None
        self.cancelled = False
        self.lock = threading.Lock()

    def poll(self, now_s: float) -> PlanReply | None:
        with self.lock:
            return self.reply

    def cancel(self) -> None:
        with self.lock:
            self.cancelled = True


class ThreadedPlannerPort:
    """Solves on a worker thread so the real-time loop never blocks (teleop service).

    Args:
        solve: The planner function (e.g. :class:`throwopt.net.planclient.ZenohPlanner`).
        clock: Stamps the arrival of each reply.
    """

    def __init__(self, solve: PlannerFunction, clock: Clock) -> None:
        self.solve = solve
        self.clock = clock

    def submit(self, request: PlanRequest, *, now_s: float, deadline_s: float) -> PendingPlan:
        pending = _ThreadedPending()

        def work() -> None:
            try:
                plan = self.solve(request, deadline_s)
            except ThrowoptError as exc:
                plan = Plan(
                    status=PlanStatus.FAILED,
                    message=f"planner port: {exc}",
                    solve_time_ms=math.nan,
                    request=request,
                    joint_names=(),
                    urdf="",
                    ball_frame="",
                )
            arrived = self.clock.now_s()
            with pending.lock:
                if not pending.cancelled:
                    pending.reply = PlanReply(plan, arrived)

        threading.Thread(target=work, name="plan-request", daemon=True).start()
        return pending


class RecordingSource:
    """Replays a recording on the client's clock: frame ``k`` arrives at
    ``start_s + (t_k - t_0) + latency_s``."""

    def __init__(self, recording: Recording, *, start_s: float, latency_s: float = 0.0) -> None:
        self.recording = recording
        self.start_s = float(start_s)
        self.latency_s = float(latency_s)
        self._index = 0
        self._t0 = float(recording.t_s[0]) if len(recording) else 0.0

    @property
    def is_exhausted(self) -> bool:
        return self._index >= len(self.recording)

    def arrival_s(self, index: int) -> float:
        return self.start_s + float(self.recording.t_s[index]) - self._t0 + self.latency_s

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        out = []
        while self._index < len(self.recording) and self.arrival_s(self._index) <= now_s + 1e-12:
            out.append(
                ReceivedFrame(self.recording.frame(self._index), self.arrival_s(self._index))
            )
            self._index += 1
        return out


class QueueSource:
    """Frames pushed from another thread (a NatNet callback, a Zenoh subscriber), stamped with
    the client clock on arrival."""

    def __init__(self, clock: Clock, *, max_frames: int = 1024) -> None:
        self.clock = clock
        self._frames: deque[ReceivedFrame] = deque(maxlen=max_frames)
        self._lock = threading.Lock()

    def push(self, frame: ArmFrame) -> None:
        received = ReceivedFrame(frame, self.clock.now_s())
        with self._lock:
            self._frames.append(received)

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        with self._lock:
            out = list(self._frames)
            self._frames.clear()
        return out


# ---------------------------------------------------------------------------------- prediction
#: The longest period, plan deadline or reply timeout the client takes [s]: a throw is over
#: long before, and the start-state prediction integrates the whole deadline.
MAX_CLIENT_TIME_S = 1.0
#: The longest start-state prediction [s]: the deadline, a late tick and a period on top.
MAX_PREDICTION_S = 2.0


class StartStatePredictor:
    """Predicts the arm's state a few ticks ahead under held MIT commands.

    The firmware law ``tau = kp (p* - q) + kd (v* - dq) + tau_ff`` (saturated at the peak
    torque) drives Pinocchio's forward dynamics of the arm carrying the ball, integrated with
    semi-implicit Euler at ``step_s``.
    """

    def __init__(self, model: RobotModel, *, step_s: float = 5e-4, with_ball: bool = True) -> None:
        if not (math.isfinite(step_s) and 0.0 < step_s <= 1e-3):
            raise ConfigError(f"step_s={step_s} must be in (0, 0.001] s")
        self.model = model
        self.step_s = float(step_s)
        self._pin = model.loaded_model() if with_ball else model.pin_model
        self._data = self._pin.createData()

    def predict(
        self,
        q_rad: np.ndarray,
        dq_rad_s: np.ndarray,
        commands: Sequence[MotorCommand],
        duration_s: float,
        *,
        period_s: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """State after ``duration_s`` [s] from ``(q, dq)`` with ``commands`` held.

        With ``period_s``, a horizon of several periods extrapolates the later ticks'
        commands: each period's ``p*`` is the previous one moved on at its ``v*`` (a manual
        target following the operator), instead of holding the first ``p*`` for all of them.
        """
        if not (math.isfinite(duration_s) and 0.0 <= duration_s <= MAX_PREDICTION_S):
            raise ConfigError(f"duration_s={duration_s} must be in [0, {MAX_PREDICTION_S:g}] s")
        q = np.array(q_rad, dtype=float)
        dq = np.array(dq_rad_s, dtype=float)
        p = np.array([c.p_rad for c in commands])
        v = np.array([c.v_rad_s for c in commands])
        kp = np.array([c.kp for c in commands])
        kd = np.array([c.kd for c in commands])
        ff = np.array([c.tau_ff_nm for c in commands])
        peak = self.model.max_tau_nm
        steps = max(round(duration_s / self.step_s), 0)
        per_tick = None if period_s is None else max(round(period_s / self.step_s), 1)
        for i in range(steps):
            if per_tick is not None and i > 0 and i % per_tick == 0:
                p = p + v * (per_tick * self.step_s)
            tau = np.clip(kp * (p - q) + kd * (v - dq) + ff, -peak, peak)
            ddq = pin.aba(self._pin, self._data, q, dq, tau)
            dq = dq + self.step_s * ddq
            q = q + self.step_s * dq
        return q, dq


# ---------------------------------------------------------------------------------- values
class FaultPolicy(StrEnum):
    """What the client does when a motor fails."""

    #: Hold the last measured position with damping (gains ``hold_kp``/``hold_kd``).
    HOLD = "hold"
    #: Exit motor mode on every motor (limp); nothing more is sent.
    EXIT = "exit"


class PlanOutcome(StrEnum):
    """What became of one plan request."""

    PENDING = "pending"
    ACCEPTED = "accepted"
    LATE = "late"
    FAILED = "failed"
    REJECTED = "rejected"


@dataclass(frozen=True, slots=True)
class ClientConfig:
    """Settings of the client.

    Attributes:
        mode: ``"manual"`` (alpha = 0 always) or ``"assist"``.
        period_s: Control period [s] (100 Hz).
        deadline_s: Planning deadline [s]: the plan starts at the first tick at least this long
            after the request is sent (a tick that runs late moves the start to a later tick),
            and must have arrived by then; the request's ``timeout_ms`` is this.
        manual_kp_nm_rad, manual_kd_nm_s_rad: Gains of manual control, per joint.
        manual_velocity_share: Share of the velocity limit the manual target may move at (at
            most ``blend.velocity_margin``). Its step is that share of the limit times the time
            since the last tick, at most ``period_s``.
        agility: Passed to the planner (0 faithful .. 1 aggressive).
        reply_timeout_s: Deadline for the motors' replies to one tick's frames [s].
        max_missed_replies: Consecutive ticks whose replies may be missing (timed out) before
            the client goes to its safe state; the missing ticks reuse the last measured state
            and are counted and logged. 1 = the first missed reply is a fault. A reply with an
            error code is always a fault at once.
        fault_policy: What to do on a motor fault.
        hold_kp_nm_rad, hold_kd_nm_s_rad: Gains of the HOLD safe state.
        limit_margin_rad: The manual target stays this far inside the joint limits [rad]: soft
            limits inside the hard stops, so that tracking overshoot or noise at a limit (an arm
            hanging straight has its elbow at 0) does not bang the stop.
        manual_lead_max_rad: The manual target never leads the measured arm by more than this
            [rad] (``None``: no limit). An operator's fast throw otherwise puts the target
            0.3-0.5 rad ahead, the PD saturates every motor at its peak torque and slams the arm;
            at a hand-over the saturated arm leaves the plan's path and the correction pulls the
            pocket away from the ball. Measured with ``throwopt evaluate --trials 8 --recorded 0``:
            no limit: assisted vs plan 12.8 deg / 33 % (medians), manual vs hand 84 deg;
            0.25 rad: 2.4 deg / 31 %, manual 4.7 deg; 0.15 rad: 1.9 deg / 3.2 %, manual 11.5 deg.
        manual_filter: The 1 Euro filter the retargeted angles pass before they become the
            manual target (:mod:`throwopt.operator.filters`; ``None``: none). Unfiltered, the mocap's
            noise shook the head at +-5-9 g from tick to tick and lifted the ball off the net
            before throws; measured in ``docs/handover.md``.
        plan_attempts: Plan requests per throw. A plan that fails, comes late or is rejected is
            asked for again at once, from the arm's state then and with the detector's latest
            forecast, while the throw lasts (1: no second request). Each request has the whole
            ``deadline_s``. Measured with ``run_experiment`` on 8 seeds of 8 synthetic
            operators: see ``docs/handover.md``.
        stream_restart_frames: Mocap frames must come in time order; one whose ``t_s`` is
            not after the last frame used (a duplicate, a stale or reordered network sample, a
            non-finite time) is dropped and counted (``ClientCounters.frames_dropped``). After
            this many such frames in a row, the source is taken to have restarted its clock (a
            mocap bridge restarted, a recording replayed again): the detector and the manual
            filter start afresh and the frame that made the count is the new stream's first
            (``ClientCounters.stream_restarts``). 24 is 0.1 s at 240 Hz, in which the manual
            target holds.
        blend: The blender's tuning.
        replan: Re-plan the running plan once the hand's peak has been measured (step 7 of the
            module docstring).
        replan_min_change: Re-plan only when the measured peak asks for a robot speed this
            fraction or more away from the running plan's (a re-plan that changes nothing is a
            risk for nothing).
        replan_min_frames: Re-plan only when the re-plan would still have this many frames
            before the release (a re-plan close to the release must change the arm's motion
            faster, and is more often infeasible within the deadline).
        peak_meter: How the hand's peak is measured.
        mocap_timeout_s: The mocap stream counts as lost when no frame has been used for
            longer than this [s] (from the first tick until the first frame); ``None``: never.
            What the client does then is in the module docstring ("Mocap loss"). 100 ms is 12
            frames at 120 Hz and 10 ticks; the stalls of this shared VM reach 60 ms (rarely
            130 ms, ``throwopt.teleop.clock``).
        fault_log_interval_s: A fault that repeats every tick (a HOLD command the motors do
            not acknowledge, a command the final step bound had to hold back) is logged the
            first time, then as a count at most this often [s].
    """

    mode: str = "assist"
    period_s: float = 0.01
    deadline_s: float = 0.01
    manual_kp_nm_rad: tuple[float, ...] = (60.0, 60.0, 30.0, 30.0)
    manual_kd_nm_s_rad: tuple[float, ...] = (2.0, 2.0, 1.0, 1.0)
    manual_velocity_share: float = 0.9
    agility: float = 0.5
    reply_timeout_s: float = 0.004
    max_missed_replies: int = 3
    fault_policy: FaultPolicy = FaultPolicy.HOLD
    hold_kp_nm_rad: float = 10.0
    hold_kd_nm_s_rad: float = 1.0
    limit_margin_rad: float = 0.03
    manual_lead_max_rad: float | None = 0.15
    manual_filter: OneEuroConfig | None = field(default_factory=OneEuroConfig)
    plan_attempts: int = 2
    stream_restart_frames: int = 24
    blend: BlendConfig = field(default_factory=BlendConfig)
    replan: bool = True
    replan_min_change: float = 0.01
    replan_min_frames: int = 5
    peak_meter: PeakMeterConfig = field(default_factory=PeakMeterConfig)
    mocap_timeout_s: float | None = 0.1
    fault_log_interval_s: float = 5.0

    def __post_init__(self) -> None:
        if self.mode not in ("manual", "assist"):
            raise ConfigError(f"mode={self.mode!r} must be 'manual' or 'assist'")
        for name in ("period_s", "deadline_s", "reply_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value <= MAX_CLIENT_TIME_S):
                raise ConfigError(f"{name}={value} must be in (0, {MAX_CLIENT_TIME_S:g}] s")
        if not (isinstance(self.plan_attempts, int) and self.plan_attempts >= 1):
            raise ConfigError(f"plan_attempts={self.plan_attempts} must be an int >= 1")
        if not (isinstance(self.stream_restart_frames, int) and self.stream_restart_frames >= 1):
            raise ConfigError(
                f"stream_restart_frames={self.stream_restart_frames} must be an int >= 1"
            )
        if not (isinstance(self.max_missed_replies, int) and self.max_missed_replies >= 1):
            raise ConfigError(f"max_missed_replies={self.max_missed_replies} must be an int >= 1")
        lead = self.manual_lead_max_rad
        if lead is not None and not (math.isfinite(lead) and lead > 0.0):
            raise ConfigError(f"manual_lead_max_rad={lead} must be > 0 rad (or None)")
        if not (math.isfinite(self.limit_margin_rad) and 0.0 <= self.limit_margin_rad < 0.5):
            raise ConfigError(f"limit_margin_rad={self.limit_margin_rad} must be in [0, 0.5) rad")
        if not (0.0 < self.manual_velocity_share <= 1.0):
            raise ConfigError(
                f"manual_velocity_share={self.manual_velocity_share} must be in (0, 1]"
            )
        if self.manual_velocity_share > self.blend.velocity_margin:
            raise ConfigError(
                f"manual_velocity_share={self.manual_velocity_share} must be at most "
                f"blend.velocity_margin={self.blend.velocity_margin}: the command sent may step "
                "only that share of the velocity limit per tick, and manual control would be "
                "held back to it every tick it moves at its own rate"
            )
        if not (math.isfinite(self.replan_min_change) and 0.0 <= self.replan_min_change < 1.0):
            raise ConfigError(f"replan_min_change={self.replan_min_change} must be in [0, 1)")
        if not (isinstance(self.replan_min_frames, int) and self.replan_min_frames >= 1):
            raise ConfigError(f"replan_min_frames={self.replan_min_frames} must be an int >= 1")
        if abs(self.blend.period_s - self.period_s) > 1e-12:
            raise ConfigError(
                f"blend.period_s={self.blend.period_s} must equal period_s={self.period_s}"
            )
        timeout = self.mocap_timeout_s
        if timeout is not None and not (
            math.isfinite(timeout) and self.period_s < timeout <= MAX_CLIENT_TIME_S
        ):
            raise ConfigError(
                f"mocap_timeout_s={timeout} must be longer than period_s={self.period_s} s and "
                f"at most {MAX_CLIENT_TIME_S:g} s (or None)"
            )
        interval = self.fault_log_interval_s
        if not (math.isfinite(interval) and interval > 0.0):
            raise ConfigError(f"fault_log_interval_s={interval} must be > 0 s")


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
class Replan:
    """A re-plan asked for: the hand's measured peak against the running plan's speed.

    Attributes:
        t_s: When it was asked for (client clock) [s].
        t_peak_s: When the hand's peak was (mocap clock) [s].
        hand_speed_mps: The measured peak hand speed [m/s].
        from_speed_mps: The running plan's robot ball speed [m/s].
        speed_mps: The re-plan's robot ball speed [m/s].
        frame: The running plan's frame the re-plan starts at.
        request: The request.
    """

    t_s: float
    t_peak_s: float
    hand_speed_mps: float
    from_speed_mps: float
    speed_mps: float
    frame: int
    request: PlanRequest


@dataclass(slots=True)
class ClientCounters:
    """What happened so far (mutable counters, read them as a snapshot with ``copy``).

    Among them: ``mocap_losses``, the times the mocap stream was lost
    (``ClientConfig.mocap_timeout_s``); ``holds_unacknowledged``, HOLD commands of the safe
    state the motors did not acknowledge; ``commands_bounded``, ticks whose command the final
    step bound held back (the blend stepped further than the velocity limit allows: see
    :meth:`TeleopClient.tick`); ``commands_not_finite``, ticks whose blend output was not
    finite, for which the last command sent was held instead.
    """

    ticks: int = 0
    frames: int = 0
    throws_detected: int = 0
    plans_requested: int = 0
    plans_retried: int = 0
    plans_accepted: int = 0
    plans_late: int = 0
    plans_failed: int = 0
    plans_rejected: int = 0
    replans_requested: int = 0
    replans_accepted: int = 0
    replans_late: int = 0
    replans_failed: int = 0
    replans_rejected: int = 0
    motor_faults: int = 0
    missed_replies: int = 0
    frames_dropped: int = 0
    stream_restarts: int = 0
    mocap_losses: int = 0
    holds_unacknowledged: int = 0
    commands_bounded: int = 0
    commands_not_finite: int = 0

    def copy(self) -> ClientCounters:
        return dataclasses.replace(self)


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


class _RepeatLog:
    """A condition that may repeat every tick: the first time is logged, the later times are
    counted and logged as a count at most every ``interval_s`` [s] (tick time), and
    :meth:`flush` logs the count in all."""

    def __init__(self, what: str, interval_s: float, level: int) -> None:
        self.what = what
        self.interval_s = float(interval_s)
        self.level = level
        self.total = 0
        self._unlogged = 0
        self._logged_s = -math.inf
        self._detail = ""

    def hit(self, now_s: float, detail: str) -> None:
        """One more time at ``now_s`` [s]; ``detail`` says what it was."""
        self.total += 1
        self._detail = detail
        if self.total == 1:
            logger.log(
                self.level,
                "%s (%s); repeats are counted and logged at most every %g s",
                self.what,
                detail,
                self.interval_s,
            )
            self._logged_s = now_s
            return
        self._unlogged += 1
        if now_s - self._logged_s >= self.interval_s:
            logger.log(
                self.level,
                "%s: %d more time(s) in the last %.1f s, %d in all (the last: %s)",
                self.what,
                self._unlogged,
                now_s - self._logged_s,
                self.total,
                detail,
            )
            self._unlogged = 0
            self._logged_s = now_s

    def flush(self) -> None:
        """Log the count in all, if there was more than the first time."""
        if self.total > 1:
            logger.log(
                self.level,
                "%s: %d time(s) in all, %d since the last count (the last: %s)",
                self.what,
                self.total,
                self._unlogged,
                self._detail,
            )
            self._unlogged = 0


def _is_only_late(frame_gap_s: float, timeout_s: float) -> bool:
    """Whether frames back after a loss were only late: the first one used after it follows
    the last one used before it by ``frame_gap_s`` [s] of frame time, more than 0 and at
    most ``timeout_s`` [s] (``ClientConfig.mocap_timeout_s``)."""
    return 0.0 < frame_gap_s <= timeout_s + 1e-9


#: The fields of a :class:`BlendOutput` that go to the motors.
_SENT_FIELDS = ("q_cmd_rad", "dq_cmd_rad_s", "tau_ff_nm", "kp_nm_rad", "kd_nm_s_rad")


def _not_finite_fields(output: BlendOutput) -> list[str]:
    """The fields of ``output`` that would send the motors a value that is not finite."""
    return [name for name in _SENT_FIELDS if not np.all(np.isfinite(getattr(output, name)))]


# ---------------------------------------------------------------------------------- the client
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
        self.checker = checker if checker is not None else PlanChecker(model)
        self.predictor = StartStatePredictor(model)
        unloaded = model.pin_model
        unloaded_data = unloaded.createData()

        def feedforward(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
            return np.array(pin.rnea(unloaded, unloaded_data, q, dq, ddq))

        self.blender = Blender(model.max_dq_rad_s, self.config.blend, feedforward=feedforward)
        self._loaded = model.loaded_model()
        self._loaded_data = self._loaded.createData()
        self._unloaded_data = model.pin_model.createData()
        self._kp = np.asarray(self.config.manual_kp_nm_rad, dtype=float)
        self._kd = np.asarray(self.config.manual_kd_nm_s_rad, dtype=float)
        self._step_limit = (
            self.config.manual_velocity_share * model.max_dq_rad_s * self.config.period_s
        )
        self._q_target: np.ndarray | None = (
            None
            if initial_q_rad is None
            else np.clip(initial_q_rad, model.min_q_rad, model.max_q_rad)
        )
        self._q_manual: np.ndarray | None = (
            None if self._q_target is None else self._q_target.copy()
        )
        #: the manual command's velocity, and the time of the tick that made it [s]
        self._dq_manual = np.zeros(n)
        self._manual_s: float | None = None
        self._filter = (
            None if self.config.manual_filter is None else OneEuroFilter(self.config.manual_filter)
        )
        self._has_ball = True
        #: the throw under way: its latest forecast, and the plan requests it may still make
        self._throw_forecast: Forecast | None = None
        self._attempts_left = 0
        self._pending: PendingPlan | None = None
        self._pending_start_s = math.nan
        self._pending_request: PlanRequest | None = None
        #: the pending request is a re-plan of this plan, from this frame
        self._replan_of: tuple[Plan, int] | None = None
        self._replanned = False  # one re-plan per throw
        self._peak: PeakMeasured | None = None  # the throw's measured peak, not yet used
        self.peak_meter = PeakMeter(self.config.peak_meter)
        self._measured: tuple[np.ndarray, np.ndarray] | None = None
        self._latest_arrival_s: float | None = None
        self._last_frame_t_s = -math.inf
        self._out_of_order = 0  # frames in a row not after the last one used
        self._is_safe_state = False
        self._missed_in_a_row = 0
        self._hold_q: np.ndarray | None = None
        self._is_hold_measured = False  # a reply acknowledged a hold since the fault
        #: the mocap watch (ClientConfig.mocap_timeout_s)
        self._first_tick_s: float | None = None
        self._is_mocap_lost = False
        self._mocap_lost_s = math.nan
        #: frames back after a loss: the frame-time gap, judged at the first frame used
        self._return_gap_s: float | None = None
        #: the final step bound: the position last sent, and the most one tick may move it
        self._last_sent_q: np.ndarray | None = None
        self._max_step_rad = (
            self.config.blend.velocity_margin * model.max_dq_rad_s * self.config.period_s
        )
        interval = self.config.fault_log_interval_s
        self._hold_log = _RepeatLog(
            "safe state: hold command not acknowledged", interval, logging.ERROR
        )
        self._bound_log = _RepeatLog(
            "command held back to the velocity limit", interval, logging.WARNING
        )
        self._not_finite_log = _RepeatLog(
            "blend output not finite: the last command sent is held", interval, logging.ERROR
        )
        self.counters = ClientCounters()
        self.intents: list[Intent] = []
        self.replans: list[Replan] = []
        #: every plan the blender ran, in order: a throw's plan, then its re-plan if it switched
        self.accepted_plans: list[Plan] = []

    # ------------------------------------------------------------------ state
    @property
    def is_safe_state(self) -> bool:
        return self._is_safe_state

    @property
    def is_mocap_lost(self) -> bool:
        """Whether the mocap stream counts as lost (``ClientConfig.mocap_timeout_s``)."""
        return self._is_mocap_lost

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
        given = None if measured_q_rad is None else self._checked_position(measured_q_rad)
        if not self._is_safe_state:
            return
        n = self.model.nv
        q: np.ndarray | None
        if given is not None:
            q, dq = given, np.zeros(n)  # its velocity: the first tick's replies tell
        elif self.config.fault_policy is FaultPolicy.EXIT:
            raise ConfigError(
                "clear_fault after the EXIT fault policy needs measured_q_rad: the arm fell limp "
                "and is no longer where it was at the fault; enter motor mode again and give "
                "the positions of its replies [rad]"
            )
        elif self._measured is not None:
            if not self._is_hold_measured:
                logger.warning(
                    "clear_fault: no reply acknowledged the hold since the fault; manual "
                    "control resumes from the position measured at the fault (give "
                    "measured_q_rad to resume from the arm's position now)"
                )
            q, dq = self._measured[0].copy(), self._measured[1].copy()
        else:
            q, dq = (None if self._hold_q is None else self._hold_q.copy()), np.zeros(n)
        self._is_safe_state = False
        self._q_manual = q
        self._dq_manual = np.zeros(n)
        if q is not None:
            self._last_sent_q = q.copy()
            self._measured = (q.copy(), dq)
        if self._is_mocap_lost and self._q_manual is not None:
            self._q_target = self._q_manual.copy()  # no operator to follow: hold there
        self._hold_q = None
        self._missed_in_a_row = 0

    def _checked_position(self, q_rad: np.ndarray | Sequence[float]) -> np.ndarray:
        """``q_rad`` [rad] as a float array of the model's joints; a wrong length or a value
        that is not finite raises :class:`~throwopt.errors.StateError`."""
        n = self.model.nv
        q = np.array(q_rad, dtype=float).reshape(-1)
        if q.size != n:
            raise StateError(
                f"measured_q_rad has {q.size} entries, expected {n} "
                f"({', '.join(self.model.joint_names)})"
            )
        bad = np.flatnonzero(~np.isfinite(q))
        if bad.size:
            j = int(bad[0])
            raise StateError(
                f"measured_q_rad[{j}] ({self.model.joint_names[j]}) = {q[j]} rad is not finite"
            )
        return q

    def log_summary(self) -> None:
        """Log the counts of the faults logged only now and then (:func:`run` calls it at its
        end): HOLD commands not acknowledged, commands held back to the velocity limit, blend
        outputs not finite."""
        for log in (self._hold_log, self._bound_log, self._not_finite_log):
            log.flush()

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
        if self._is_safe_state:
            return self._safe_tick(now_s)
        events = self._read_frames_and_watch(now_s)
        for event in events:
            if isinstance(event, ThrowEnded):
                self._has_ball = False
                self._throw_forecast = None
            elif isinstance(event, ForecastUpdated) and self._throw_forecast is not None:
                self._throw_forecast = event.forecast
        manual = self._manual_target(now_s)
        outcome, check, plan_message = None, None, ""
        replan_outcome, replan_message = None, ""
        if self._replan_of is not None:
            replan_outcome, replan_message = self._take_due_replan(now_s)
        else:
            outcome, check, plan_message = self._take_due_plan(now_s)
        output = self._bounded(now_s, self.blender.step(now_s, manual))
        commands = output.motor_commands()
        sent_s: float | None = None
        self._last_sent_q = np.array(output.q_cmd_rad)
        try:
            self.motors.send_commands(commands)
            sent_s = self.clock.now_s()
            replies = self.motors.collect_replies(timeout_s=self.config.reply_timeout_s)
        except MotorTimeoutError as exc:
            self._missed_in_a_row += 1
            self.counters.missed_replies += 1
            if self._missed_in_a_row >= self.config.max_missed_replies:
                return self._enter_safe_state(now_s, exc, output, tuple(events), sent_s)
            logger.warning(
                "tick %.3f s: %s (%d in a row of %d allowed): keeping the last measured state",
                now_s,
                exc,
                self._missed_in_a_row,
                self.config.max_missed_replies,
            )
            replies = None
        except MotorError as exc:
            return self._enter_safe_state(now_s, exc, output, tuple(events), sent_s)
        if replies is not None:
            self._missed_in_a_row = 0
            self._measured = (
                np.array([r.position_rad for r in replies]),
                np.array([r.velocity_rad_s for r in replies]),
            )
        intent = None
        replan = None
        for event in events:
            if isinstance(event, ThrowStarted):
                intent = self._on_throw_started(now_s, event, commands)
            elif isinstance(event, PeakMeasured):
                self._peak = event
        if self._peak is not None and not self._is_mocap_lost:
            # at once, or once the throw's plan runs (the peak may come before it is due);
            # while mocap is lost the peak is kept until frames come back (module docstring)
            replan = self._maybe_replan(now_s, self._peak)
        if (
            intent is None
            and outcome in (PlanOutcome.LATE, PlanOutcome.FAILED, PlanOutcome.REJECTED)
            and self._throw_forecast is not None
            and self._may_request_plan()
        ):
            # ask again: the arm has moved on, and the forecast has been refined since
            self.counters.plans_retried += 1
            logger.info("throw at %.3f s: asking for the plan again", now_s)
            intent = self._intent_and_request(now_s, self._throw_forecast, commands)
        return TickReport(
            t_s=float(now_s),
            output=output,
            events=tuple(events),
            intent=intent,
            plan_outcome=outcome,
            plan_check=check,
            plan_message=plan_message,
            replan=replan,
            replan_outcome=replan_outcome,
            replan_message=replan_message,
            measured_q_rad=None if self._measured is None else self._measured[0],
            measured_dq_rad_s=None if self._measured is None else self._measured[1],
            latest_frame_arrival_s=self._latest_arrival_s,
            commands_sent_s=sent_s,
            is_mocap_lost=self._is_mocap_lost,
        )

    # ------------------------------------------------------------------ internals
    def _read_frames_and_watch(self, now_s: float) -> list[ClientEvent]:
        """:meth:`_read_frames`, then the mocap watch: its :class:`MocapLost` or
        :class:`MocapRestored` joins the tick's events."""
        before = self.counters.frames
        events = self._read_frames(now_s)
        change = self._watch_mocap(now_s, has_new_frames=self.counters.frames > before)
        if change is not None:
            events.append(change)
        return events

    def _watch_mocap(
        self, now_s: float, *, has_new_frames: bool
    ) -> MocapLost | MocapRestored | None:
        """Whether the mocap stream was lost or came back at this tick (module docstring,
        "Mocap loss")."""
        timeout_s = self.config.mocap_timeout_s
        if self._first_tick_s is None:
            self._first_tick_s = float(now_s)
        if timeout_s is None:
            return None
        if self._is_mocap_lost:
            if not has_new_frames:
                return None
            self._is_mocap_lost = False
            lost_for_s = float(now_s) - self._mocap_lost_s
            gap_s = math.inf if self._return_gap_s is None else self._return_gap_s
            self._return_gap_s = None
            is_kept = _is_only_late(gap_s, timeout_s)
            if is_kept:
                how = (
                    f"the frames were only late ({1e3 * gap_s:.1f} ms of frame time from the "
                    f"last one before, at most mocap_timeout_s {1e3 * timeout_s:.0f} ms): the "
                    "throw under way is kept"
                )
            elif math.isinf(gap_s):
                how = "the first frames since the start"
            elif gap_s <= 0.0:
                how = "the stream restarted: the throw under way is forgotten"
            else:
                how = (
                    f"{1e3 * gap_s:.0f} ms of frame time missing (more than mocap_timeout_s "
                    f"{1e3 * timeout_s:.0f} ms): the throw under way is forgotten"
                )
            then = (
                "the client stays in its safe state until clear_fault"
                if self._is_safe_state
                else "manual control follows the operator again"
            )
            logger.warning(
                "mocap restored at %.3f s after %.3f s lost; %s; %s",
                now_s,
                lost_for_s,
                how,
                then,
            )
            return MocapRestored(float(now_s), lost_for_s, float(gap_s), is_kept)
        last_s = self._latest_arrival_s
        since_s = self._first_tick_s if last_s is None else last_s
        if now_s - since_s <= timeout_s + 1e-9:
            return None
        self._is_mocap_lost = True
        self._mocap_lost_s = float(now_s)
        self.counters.mocap_losses += 1
        is_over = bool(getattr(self.source, "is_exhausted", False))
        logger.log(
            logging.INFO if is_over else logging.WARNING,
            "mocap lost at %.3f s: %s for %.0f ms (mocap_timeout_s %.0f ms)%s; %s, no new "
            "plan starts, the throw under way is kept until frames show whether any are missing",
            now_s,
            "no frame since the start" if last_s is None else "no new frame",
            1e3 * (now_s - since_s),
            1e3 * timeout_s,
            ": the recording is over" if is_over else "",
            "the safe state holds"
            if self._is_safe_state
            else "the manual command holds its position, a running plan goes on",
        )
        if self._q_manual is not None:  # hold: the target is where the command is
            self._q_target = self._q_manual.copy()
        # the throw under way is kept: whether its frames are gone or only late is known when
        # they come back (_read_frames), by frame time
        self._return_gap_s = None
        return MocapLost(float(now_s), last_s, is_over)

    def _judge_return(self, last_t_s: float, first_t_s: float) -> None:
        """The first frame used after a loss, at ``first_t_s`` (mocap clock) [s], against the
        last one used before it, at ``last_t_s`` [s]: only late, the throw under way goes on;
        a real gap of frame time (or a restarted stream), it is forgotten. Called before the
        detector sees the frame."""
        gap_s = first_t_s - last_t_s  # inf: no frame before
        self._return_gap_s = gap_s
        timeout_s = self.config.mocap_timeout_s
        if timeout_s is not None and _is_only_late(gap_s, timeout_s):
            return
        # the throw under way cannot be followed across the gap: no plan for it, no retry,
        # and no re-plan from its peak
        self._forget_throw()
        self._peak = None

    def _forget_throw(self) -> None:
        """Drop the throw under way: the detector and the peak meter start afresh, its
        forecast and its remaining plan attempts go."""
        self.detector.reset()
        self.peak_meter.reset()
        self._throw_forecast = None
        self._attempts_left = 0

    def _bounded(self, now_s: float, output: BlendOutput) -> BlendOutput:
        """``output`` with its position held to one step of the velocity limit from the one
        sent last (see :meth:`tick`); an output that is not finite is replaced by the hold of
        the last command sent."""
        bad = _not_finite_fields(output)
        if bad:
            return self._held_output(now_s, output, bad)
        last = self._last_sent_q
        if last is None:
            return output
        step = np.asarray(output.q_cmd_rad) - last
        limit = self._max_step_rad
        if np.all(np.abs(step) <= limit * (1.0 + 1e-9)):
            return output
        j = int(np.argmax(np.abs(step) / limit))
        self.counters.commands_bounded += 1
        self._bound_log.hit(
            now_s,
            f"{output.phase.value} at {now_s:.3f} s: {self.model.joint_names[j]} would step "
            f"{step[j]:+.4f} rad, more than {limit[j]:.4f} rad in one tick",
        )
        q = last + np.clip(step, -limit, limit)
        q.setflags(write=False)
        return dataclasses.replace(output, q_cmd_rad=q)

    def _held_output(self, now_s: float, output: BlendOutput, bad: list[str]) -> BlendOutput:
        """``output`` (its fields ``bad`` not finite) replaced by a hold: the last position sent
        (else the measured one, else the manual target), zero velocity, gravity feed-forward,
        manual gains."""
        candidates = [self._last_sent_q, None if self._measured is None else self._measured[0]]
        candidates.append(self._q_manual)
        q = next((c.copy() for c in candidates if c is not None and np.all(np.isfinite(c))), None)
        if q is None:
            raise StateError(
                f"tick at {now_s:.3f} s: the blend output is not finite ({', '.join(bad)}) and "
                "no finite position is known to hold"
            )
        self.counters.commands_not_finite += 1
        self._not_finite_log.hit(
            now_s, f"{output.phase.value} at {now_s:.3f} s: {', '.join(bad)} not finite"
        )
        dq, tau, kp, kd = np.zeros_like(q), self._gravity_nm(q), self._kp.copy(), self._kd.copy()
        for array in (q, dq, tau, kp, kd):
            array.setflags(write=False)
        return dataclasses.replace(
            output, q_cmd_rad=q, dq_cmd_rad_s=dq, tau_ff_nm=tau, kp_nm_rad=kp, kd_nm_s_rad=kd
        )

    def _read_frames(self, now_s: float) -> list[ClientEvent]:
        """Take the frames that have arrived, in time order: the detector's and the peak
        meter's events, and the newest manual target."""
        events: list[ClientEvent] = []
        for received in self.source.poll(now_s):
            last_t_s = self._last_frame_t_s
            if not self._in_time_order(received.frame.t_s):
                continue
            if self._is_mocap_lost and self._return_gap_s is None:
                # the first frame back after a loss: were frames missing, or only late?
                self._judge_return(last_t_s, received.frame.t_s)
            self.counters.frames += 1
            for event in self.detector.update(received.frame):
                events.append(event)
                if isinstance(event, ThrowStarted):
                    # not stopped at ThrowEnded: the detector ends a throw as the hand slows,
                    # which can be before the peak's window is complete
                    self.peak_meter.start(event.t_detected_s)
            peak = self.peak_meter.update(received.frame.t_s, received.frame.hand_m)
            if peak is not None:
                events.append(peak)
            self._q_target = self._smoothed(received)
            self._latest_arrival_s = received.arrival_s
        return events

    def _in_time_order(self, t_s: float) -> bool:
        """Whether a frame at ``t_s`` may be used: after the last one used, or the first of a
        restarted stream (``ClientConfig.stream_restart_frames``). The others are counted."""
        if t_s > self._last_frame_t_s and math.isfinite(t_s):
            self._last_frame_t_s = t_s
            self._out_of_order = 0
            return True
        self._out_of_order += 1
        if math.isfinite(t_s) and self._out_of_order >= self.config.stream_restart_frames:
            logger.warning(
                "mocap stream restarted: %d frames in a row before the last one used (%.4f s), "
                "now at %.4f s; the detector and the manual filter start afresh",
                self._out_of_order,
                self._last_frame_t_s,
                t_s,
            )
            self.counters.stream_restarts += 1
            # that throw's frames are gone with its stream: no plan for it, and no retry
            self._forget_throw()
            if self._filter is not None:
                self._filter.reset()
            if self._pending is not None:
                self._pending.cancel()
                self._pending = None
                self._replan_of = None
            self._last_frame_t_s = t_s
            self._out_of_order = 0
            return True
        self.counters.frames_dropped += 1
        if self._out_of_order == 1:
            logger.warning(
                "mocap frame at t=%r s is not after the last one used (%.4f s): dropped "
                "(ClientCounters.frames_dropped; %d in a row restart the stream)",
                t_s,
                self._last_frame_t_s,
                self.config.stream_restart_frames,
            )
        return False

    def _smoothed(self, received: ReceivedFrame) -> np.ndarray:
        """The frame's retargeted angles, through ``ClientConfig.manual_filter`` if any (at the
        frame's own sample time: the spacing the source sampled at, not the network's)."""
        q = self.retargeter.retarget(received.frame)
        if self._filter is None:
            return q
        return self._filter(q, received.frame.t_s)

    def _manual_target(self, now_s: float) -> ManualTarget:
        """This tick's manual command: the target within the soft joint limits and the lead
        limit, reached from the last command at ``manual_velocity_share`` of the velocity
        limit for the time since the last tick (at most ``period_s``)."""
        model = self.model
        n = model.nv
        previous = self._q_manual
        target = self._q_target
        if target is None:
            target = (
                self._measured[0].copy()
                if self._measured is not None
                else np.clip(np.zeros(n), model.min_q_rad, model.max_q_rad)
            )
            self._q_target = target
        margin = self.config.limit_margin_rad
        target = np.clip(target, model.min_q_rad + margin, model.max_q_rad - margin)
        lead = self.config.manual_lead_max_rad
        if lead is not None and self._measured is not None:
            measured = self._measured[0]
            target = np.clip(target, measured - lead, measured + lead)
        period_s = self.config.period_s
        elapsed_s = period_s if self._manual_s is None else float(now_s) - self._manual_s
        self._manual_s = float(now_s)
        if previous is None:
            q = target
            dq = np.zeros(n)
        else:
            # a period's step per period, less for a tick sooner than that after the last one
            # (two ticks close together after a stall); snapped to 1 against rounding of now_s
            scale = 1.0 if elapsed_s >= period_s * (1.0 - 1e-6) else max(elapsed_s, 0.0) / period_s
            limit = self._step_limit * scale
            step = np.clip(target - previous, -limit, limit)
            q = previous + step
            # its velocity over the time it took; a tick at the same instant keeps the last one
            dq = step / (scale * period_s) if scale > 1e-6 else self._dq_manual.copy()
        self._q_manual = q
        self._dq_manual = dq
        return ManualTarget(q, dq, self._gravity_nm(q), self._kp, self._kd)

    def _gravity_nm(self, q_rad: np.ndarray) -> np.ndarray:
        """Gravity compensation at ``q_rad`` [N m], with the ball while the arm holds it."""
        if self._has_ball:
            tau = pin.computeGeneralizedGravity(self._loaded, self._loaded_data, q_rad)
        else:
            tau = pin.computeGeneralizedGravity(self.model.pin_model, self._unloaded_data, q_rad)
        return np.array(tau)

    def _take_due_plan(self, now_s: float) -> tuple[PlanOutcome | None, PlanCheck | None, str]:
        """The plan due at this tick, if any: what became of it, its check and why."""
        if self._pending is None or now_s < self._pending_start_s - 1e-9:
            return None, None, ""
        pending, self._pending = self._pending, None
        if self._is_mocap_lost:
            pending.cancel()
            self.counters.plans_rejected += 1
            message = "mocap lost: no new plan starts without the operator"
            logger.warning("plan dropped (%s); staying manual", message)
            return PlanOutcome.REJECTED, None, message
        plan, outcome, message = self._arrived_plan(pending, now_s)
        if plan is None:
            self._count("plans", outcome)
            logger.warning("plan %s; staying manual", message)
            return outcome, None, message
        check = self.checker.check(plan, self._pending_request)
        if not check.is_ok:
            self.counters.plans_rejected += 1
            message = f"rejected by the client's check: {check.reason}"
            logger.warning("plan %s; staying manual", message)
            return PlanOutcome.REJECTED, check, message
        if not self.blender.is_idle:
            self.counters.plans_rejected += 1
            message = f"arrived while the blender is {self.blender.phase.value}; dropped"
            logger.warning("plan %s", message)
            return PlanOutcome.REJECTED, check, message
        self.blender.engage(plan, start_s=now_s)
        self.accepted_plans.append(plan)
        self.counters.plans_accepted += 1
        return PlanOutcome.ACCEPTED, check, plan.message

    def _arrived_plan(
        self, pending: PendingPlan, now_s: float
    ) -> tuple[Plan | None, PlanOutcome, str]:
        """The usable plan that ``pending`` brought by its due time; else ``None``, with
        :attr:`PlanOutcome.LATE` (not back by then: cancelled) or ``FAILED`` and why."""
        reply = pending.poll(now_s)
        if reply is None or reply.arrived_s > self._pending_start_s + 1e-9:
            pending.cancel()
            message = f"late: due at {self._pending_start_s:.3f} s, " + (
                "not arrived" if reply is None else f"arrived at {reply.arrived_s:.4f} s"
            )
            return None, PlanOutcome.LATE, message
        if not reply.plan.status.is_usable:
            return None, PlanOutcome.FAILED, f"{reply.plan.status.value}: {reply.plan.message}"
        return reply.plan, PlanOutcome.ACCEPTED, ""

    def _count(self, kind: str, outcome: PlanOutcome) -> None:
        """One more in ``ClientCounters.<kind>_<outcome>`` (``kind``: plans or replans)."""
        name = f"{kind}_{outcome.value}"
        setattr(self.counters, name, getattr(self.counters, name) + 1)

    def _start_horizon_s(self, now_s: float) -> float | None:
        """How long after ``now_s`` a plan asked for now starts [s]: at the first tick at least
        ``deadline_s`` from *now* (a tick that runs late, from motor I/O or a stalled machine,
        must not eat the planner's budget); ``None`` when the tick ran so late that the
        throw is over."""
        cfg = self.config
        behind_s = max(0.0, self.clock.now_s() - now_s)
        ticks = max(1, math.ceil((cfg.deadline_s + behind_s) / cfg.period_s - 1e-9))
        horizon_s = ticks * cfg.period_s
        if horizon_s > MAX_PREDICTION_S:  # a tick a second late: that throw is over
            logger.warning(
                "throw at %.3f s: the tick ran %.3f s late; no plan asked for", now_s, behind_s
            )
            return None
        return horizon_s

    def _maybe_replan(self, now_s: float, peak: PeakMeasured) -> Replan | None:
        """Ask for the re-plan of the running plan to the measured peak's speed (step 7 of the
        module docstring), if it may and should be: the re-plan asked for, else ``None``."""
        cfg = self.config
        if not cfg.replan or cfg.mode != "assist" or self.planner is None or self._replanned:
            self._peak = None
            return None
        plan = self.blender.plan
        last = self.blender.last_output
        if (
            self._pending is not None
            or self.blender.phase is not BlendPhase.AUTO
            or plan is None
            or plan.request is None
            or plan.frames is None
            or last is None
            or last.plan_index < 0
        ):
            if self.blender.phase is BlendPhase.HANDBACK:
                self._peak = None  # that throw's plan is over
            return None  # kept for a plan still to come
        self._peak = None
        running = plan.request
        try:
            speed = self.speed_map.robot_speed_mps(
                peak.peak_speed_mps, running.azimuth_deg, running.elevation_deg
            )
        except ThrowoptError as exc:
            logger.info("peak measured at %.3f s: no re-plan (%s)", now_s, exc)
            return None
        change = speed / running.speed_mps - 1.0
        if abs(change) < cfg.replan_min_change:
            logger.info(
                "peak measured at %.3f s: %.2f m/s for the plan's %.2f m/s (%+.1f %%); no re-plan",
                now_s,
                speed,
                running.speed_mps,
                100.0 * change,
            )
            return None
        horizon_s = self._start_horizon_s(now_s)
        if horizon_s is None:
            return None
        frame = last.plan_index + round(horizon_s / cfg.period_s)
        if plan.frames.release_index - frame < cfg.replan_min_frames:
            logger.info(
                "peak measured at %.3f s: the re-plan would start %d frame(s) before the "
                "release (fewer than %d); no re-plan",
                now_s,
                plan.frames.release_index - frame,
                cfg.replan_min_frames,
            )
            return None
        until_due_s = now_s + horizon_s - self.clock.now_s()
        try:
            request = plan.continuation(
                frame, speed_mps=speed, timeout_ms=min(cfg.deadline_s, until_due_s) * 1e3
            )
        except ValueError as exc:
            logger.warning(
                "peak measured at %.3f s: the plan cannot be re-planned (%s)", now_s, exc
            )
            return None
        self._replanned = True
        self.counters.replans_requested += 1
        replan = Replan(
            t_s=float(now_s),
            t_peak_s=peak.t_peak_s,
            hand_speed_mps=peak.peak_speed_mps,
            from_speed_mps=running.speed_mps,
            speed_mps=speed,
            frame=frame,
            request=request,
        )
        self.replans.append(replan)
        logger.info(
            "peak measured at %.3f s: hand %.2f m/s -> robot %.2f m/s (the plan's %.2f, %+.1f %%); "
            "re-plan from frame %d",
            now_s,
            peak.peak_speed_mps,
            speed,
            running.speed_mps,
            100.0 * change,
            frame,
        )
        self._pending_start_s = now_s + horizon_s
        self._pending_request = request
        self._replan_of = (plan, frame)
        try:
            self._pending = self.planner.submit(request, now_s=now_s, deadline_s=until_due_s)
        except ThrowoptError as exc:
            self._pending = None
            self._replan_of = None
            self.counters.replans_failed += 1
            logger.warning("re-plan request failed: %s; the running plan goes on", exc)
        return replan

    def _take_due_replan(self, now_s: float) -> tuple[PlanOutcome | None, str]:
        """The re-plan due at this tick, if any: what became of it and why. Whatever it is, the
        arm is never without a plan: a re-plan not taken leaves the running one in charge."""
        if self._pending is None or self._replan_of is None:
            self._replan_of = None
            return None, ""
        if now_s < self._pending_start_s - 1e-9:
            return None, ""
        pending, self._pending = self._pending, None
        base, frame = self._replan_of
        self._replan_of = None
        plan, outcome, message = self._arrived_plan(pending, now_s)
        if plan is None:
            return self._replan_not_taken(outcome, message)
        blender = self.blender
        if blender.phase is not BlendPhase.AUTO or blender.plan is not base:
            return self._replan_not_taken(
                PlanOutcome.REJECTED,
                f"the plan it continues is no longer running ({blender.phase.value})",
            )
        # the running plan's frame this tick sends: ``frame`` on time; a tick that ran late (a
        # real-time loop) is further on, and the re-plan then joins at its own frame for this
        # instant, so that the setpoints go on instead of stepping back
        index = round((now_s - blender.start_s) / self.config.period_s)
        late = index - frame
        frames = plan.frames
        last = blender.last_output
        if frames is None or not 0 <= late < frames.release_index or last is None:
            return self._replan_not_taken(
                PlanOutcome.REJECTED,
                f"due at the running plan's frame {index}, made for frame {frame}",
            )
        check = self.checker.check(plan, self._pending_request)
        if not check.is_ok:
            return self._replan_not_taken(
                PlanOutcome.REJECTED, f"rejected by the client's check: {check.reason}"
            )
        step = np.abs(frames.q_rad[late] - last.q_auto_rad)
        limit = self.model.max_dq_rad_s * self.config.period_s
        if np.any(step > limit):
            j = int(np.argmax(step / limit))
            return self._replan_not_taken(
                PlanOutcome.REJECTED,
                f"joining {late} frame(s) late, {self.model.joint_names[j]} would step "
                f"{step[j]:.4f} rad, more than {limit[j]:.4f} rad in one tick",
            )
        if late:
            logger.info("re-plan due at frame %d joins %d frame(s) late", frame, late)
        blender.switch(plan, start_s=blender.start_s + frame * self.config.period_s)
        self.accepted_plans.append(plan)
        self.counters.replans_accepted += 1
        return PlanOutcome.ACCEPTED, plan.message

    def _replan_not_taken(self, outcome: PlanOutcome, message: str) -> tuple[PlanOutcome, str]:
        """Count and log a re-plan that is not taken; the running plan goes on."""
        self._count("replans", outcome)
        logger.warning("re-plan %s; the running plan goes on", message)
        return outcome, message

    def _on_throw_started(
        self, now_s: float, event: ThrowStarted, commands: Sequence[MotorCommand]
    ) -> Intent:
        self.counters.throws_detected += 1
        self._throw_forecast = event.forecast
        self._attempts_left = self.config.plan_attempts
        self._replanned = False
        self._peak = None
        return self._intent_and_request(now_s, event.forecast, commands)

    def _may_request_plan(self) -> bool:
        """Whether a plan may be requested now: assist mode, the blender idle, no request
        pending, one of the throw's ``plan_attempts`` left, and the mocap stream not lost."""
        return (
            self.config.mode == "assist"
            and self.blender.is_idle
            and self._pending is None
            and self._attempts_left > 0
            and not self._is_mocap_lost
        )

    def _request_plan(
        self, now_s: float, forecast: Forecast, speed: float, commands: Sequence[MotorCommand]
    ) -> PlanRequest | None:
        """Ask for the plan of ``forecast`` at ``speed`` (one of the throw's ``plan_attempts``):
        the request sent, or ``None`` when the tick ran too late to ask."""
        self._attempts_left -= 1
        cfg = self.config
        horizon_s = self._start_horizon_s(now_s)
        if horizon_s is None:
            self._attempts_left = 0
            return None
        if self._measured is not None:
            q_now, dq_now = self._measured
        else:
            q_now = np.array([c.p_rad for c in commands])
            dq_now = np.array([c.v_rad_s for c in commands])
        q_start, dq_start = self.predictor.predict(
            q_now, dq_now, commands, horizon_s, period_s=cfg.period_s
        )
        q_start = np.clip(q_start, self.model.min_q_rad, self.model.max_q_rad)
        dq_start = np.clip(dq_start, -self.model.max_dq_rad_s, self.model.max_dq_rad_s)
        # due at now_s + horizon_s, at least deadline_s from now: the planner gets deadline_s
        # to solve, and its reply is awaited until the plan is due
        until_due_s = now_s + horizon_s - self.clock.now_s()
        budget_s = min(cfg.deadline_s, until_due_s)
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
        self._pending_start_s = now_s + horizon_s
        self._pending_request = request
        try:
            self._pending = self.planner.submit(request, now_s=now_s, deadline_s=until_due_s)
        except ThrowoptError as exc:
            self._pending = None
            self.counters.plans_failed += 1
            logger.warning("plan request failed: %s; staying manual", exc)
        return request

    def _intent_and_request(
        self, now_s: float, forecast: Forecast, commands: Sequence[MotorCommand]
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
            self._request_plan(now_s, forecast, speed, commands)
            if self._may_request_plan()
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

    def _hold_commands(self) -> tuple[MotorCommand, ...]:
        q = self._hold_q if self._hold_q is not None else np.zeros(self.model.nv)
        tau = pin.computeGeneralizedGravity(self.model.pin_model, self._unloaded_data, q)
        return tuple(
            MotorCommand(
                p_rad=float(q[i]),
                v_rad_s=0.0,
                kp=self.config.hold_kp_nm_rad,
                kd=self.config.hold_kd_nm_s_rad,
                tau_ff_nm=float(tau[i]),
            )
            for i in range(self.model.nv)
        )

    def _enter_safe_state(
        self,
        now_s: float,
        exc: MotorError,
        output: BlendOutput,
        events: tuple[ClientEvent, ...],
        sent_s: float | None,
    ) -> TickReport:
        self.counters.motor_faults += 1
        self._is_safe_state = True
        self.blender.reset()
        if self._pending is not None:
            self._pending.cancel()
            self._pending = None
            self._replan_of = None
        message = f"{type(exc).__name__}: {exc}"
        logger.error(
            "motor fault at %.3f s (%s); safe state %s",
            now_s,
            message,
            self.config.fault_policy.value,
        )
        if self._measured is not None:
            self._hold_q = self._measured[0].copy()
        else:
            self._hold_q = np.array(output.q_cmd_rad)
        self._is_hold_measured = False
        if self.config.fault_policy is FaultPolicy.EXIT:
            self._last_sent_q = None  # nothing is commanded any more
            self.motors.safe_stop()
        else:
            self._send_hold(now_s)
        return TickReport(
            t_s=float(now_s),
            output=None,
            events=events,
            commands_sent_s=sent_s,
            fault=message,
            is_safe_state=True,
            hold_q_rad=self._held_q(),
            is_mocap_lost=self._is_mocap_lost,
        )

    def _held_q(self) -> np.ndarray | None:
        """The HOLD position commanded (read-only copy), ``None`` under EXIT."""
        if self.config.fault_policy is not FaultPolicy.HOLD or self._hold_q is None:
            return None
        q = self._hold_q.copy()
        q.setflags(write=False)
        return q

    def _send_hold(self, now_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Send the HOLD command: the arm's state its replies measured [rad, rad/s] (kept as
        the measured state, from which :meth:`clear_fault` resumes), or ``None`` when the
        motors did not acknowledge it: counted, and logged now and then
        (``ClientConfig.fault_log_interval_s``), not every tick."""
        commands = self._hold_commands()
        self._last_sent_q = np.array([c.p_rad for c in commands])
        try:
            self.motors.send_commands(commands)
            replies = self.motors.collect_replies(timeout_s=self.config.reply_timeout_s)
        except MotorError as exc:
            self.counters.holds_unacknowledged += 1
            self._hold_log.hit(now_s, f"{type(exc).__name__}: {exc}")
            return None
        self._measured = (
            np.array([r.position_rad for r in replies]),
            np.array([r.velocity_rad_s for r in replies]),
        )
        self._is_hold_measured = True
        return self._measured

    def _safe_tick(self, now_s: float) -> TickReport:
        # the frames are read so that the detector and retargeter stay current; of their
        # events only the mocap watch's are reported (no throw is served in the safe state)
        events = self._read_frames_and_watch(now_s)
        measured = None
        if self.config.fault_policy is FaultPolicy.HOLD:
            measured = self._send_hold(now_s)
        return TickReport(
            t_s=float(now_s),
            output=None,
            events=tuple(e for e in events if isinstance(e, MocapLost | MocapRestored)),
            measured_q_rad=None if measured is None else measured[0],
            measured_dq_rad_s=None if measured is None else measured[1],
            is_safe_state=True,
            hold_q_rad=self._held_q(),
            is_mocap_lost=self._is_mocap_lost,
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
