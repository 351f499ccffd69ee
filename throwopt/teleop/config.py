"""The teleop client's settings (:class:`ClientConfig`) and its fault policy."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from throwopt.errors import ConfigError
from throwopt.operator.filters import OneEuroConfig
from throwopt.operator.handpeak import PeakMeterConfig
from throwopt.teleop.blend import BlendConfig
from throwopt.teleop.plancheck import PlanCheckConfig

__all__ = ["MAX_CLIENT_TIME_S", "ClientConfig", "FaultPolicy"]

#: The longest period, plan deadline or reply timeout the client takes [s]: a throw is over
#: long before, and the start-state prediction integrates the whole deadline.
MAX_CLIENT_TIME_S = 1.0


class FaultPolicy(StrEnum):
    """What the client does when a motor fails."""

    #: Hold the last measured position with damping (gains ``hold_kp``/``hold_kd``).
    HOLD = "hold"
    #: Exit motor mode on every motor (limp); nothing more is sent.
    EXIT = "exit"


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
            manual target (:mod:`throwopt.operator.filters`; ``None``: none). Unfiltered, the
            mocap's noise shook the head at +-5-9 g from tick to tick and lifted the ball off
            the net before throws; measured in ``docs/handover.md``.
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
        late_join_ticks: A throw's plan that has not arrived by the tick it is due may still
            be taken at the next tick (1) or not (0): it then joins at its frame 1 (the
            frames go on at the plan's own clock, the release keeps its instant), and the arm
            ran the manual law meanwhile. The planner's budget covers that tick. A plan that
            comes later still is retried (``plan_attempts``). Live, a plan's round trip has a
            tail of 1-20 ms over a 10 ms deadline, and a retry from the arm's later state is
            rarely feasible. A join at frame 1 costs about 1 deg at the median, one at frame 2
            missed by 5.5 deg (worst 159 deg), so no more than one tick is allowed
            (``docs/handover.md``).
        blend: The blender's tuning.
        replan: Re-plan the running plan once the hand's peak has been measured (step 7 of
            :mod:`throwopt.teleop.client`).
        replan_min_change: Re-plan only when the measured peak asks for a robot speed this
            fraction or more away from the running plan's (a re-plan that changes nothing is a
            risk for nothing).
        replan_forecast_min_change, replan_forecast_min_deg: While the throw's plan runs and
            the peak is not yet measured, re-plan to a refined forecast when it asks for a
            robot speed this fraction or more away from the running plan's, or a direction
            this many degrees or more away from it (the angle between the two). The forecast's
            refits move its speed by a few per cent (it is off by -8.7 +- 3.4 % before the
            peak, ``docs/forecast.md``); smaller changes are left to the measured peak.
        replan_min_interval_s: At least this long between two re-plan requests of one throw
            [s]: with one request in flight at a time, the planner serves each within its
            deadline before the next is asked for.
        replan_max_per_throw: At most this many re-plans per throw; the last one is kept for
            the measured peak (forecast re-plans use the others).
        replan_min_frames: Re-plan only when the re-plan would still have this many frames
            before the release (a re-plan close to the release must change the arm's motion
            faster, and is more often infeasible within the deadline).
        peak_meter: How the hand's peak is measured.
        plan_check: The tolerances of the client's plan check
            (:class:`~throwopt.teleop.plancheck.PlanChecker`, when none is given to the client).
        mocap_timeout_s: The mocap stream counts as lost when no frame has been used for
            longer than this [s] (from the first tick until the first frame); ``None``: never.
            What the client does then is in :mod:`throwopt.teleop.client` ("Mocap loss").
            100 ms is 12 frames at 120 Hz and 10 ticks; the stalls of a shared 2-core VM reach
            60 ms (rarely 130 ms, ``throwopt.teleop.clock``).
        mocap_source: The only mocap source id the client locks onto (``None``: the first one
            heard; see :mod:`throwopt.teleop.sourcelock`).
        mocap_max_time_lead_s: A mocap frame whose time runs ahead of the last frame used by
            more than its arrival does, plus this [s], is dropped (``frames_ahead``): jitter
            of the network delays a frame by less.
        mocap_source_takeover_s: Silence of the followed mocap source after which another may
            take over [s] (``None``: never; the bridge restarted with the same source id
            announces a new session instead).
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
    late_join_ticks: int = 1
    blend: BlendConfig = field(default_factory=BlendConfig)
    replan: bool = True
    replan_min_change: float = 0.01
    replan_forecast_min_change: float = 0.03
    replan_forecast_min_deg: float = 2.0
    replan_min_interval_s: float = 0.02
    replan_max_per_throw: int = 3
    replan_min_frames: int = 5
    peak_meter: PeakMeterConfig = field(default_factory=PeakMeterConfig)
    plan_check: PlanCheckConfig = field(default_factory=PlanCheckConfig)
    mocap_timeout_s: float | None = 0.1
    mocap_source: str | None = None
    mocap_max_time_lead_s: float = 0.25
    mocap_source_takeover_s: float | None = None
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
        if self.late_join_ticks not in (0, 1) or isinstance(self.late_join_ticks, bool):
            raise ConfigError(
                f"late_join_ticks={self.late_join_ticks} must be 0 or 1: a plan joined two "
                "frames late missed by 5.5 deg at the median (docs/handover.md)"
            )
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
        if not (
            math.isfinite(self.replan_forecast_min_change)
            and 0.0 < self.replan_forecast_min_change < 1.0
        ):
            raise ConfigError(
                f"replan_forecast_min_change={self.replan_forecast_min_change} must be in (0, 1)"
            )
        if not (math.isfinite(self.replan_forecast_min_deg) and 0.0 < self.replan_forecast_min_deg):
            raise ConfigError(
                f"replan_forecast_min_deg={self.replan_forecast_min_deg} must be > 0 deg"
            )
        interval = self.replan_min_interval_s
        if not (math.isfinite(interval) and 0.0 <= interval <= MAX_CLIENT_TIME_S):
            raise ConfigError(
                f"replan_min_interval_s={interval} must be in [0, {MAX_CLIENT_TIME_S:g}] s"
            )
        if not (isinstance(self.replan_max_per_throw, int) and self.replan_max_per_throw >= 1):
            raise ConfigError(
                f"replan_max_per_throw={self.replan_max_per_throw} must be an int >= 1"
            )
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
        lead = self.mocap_max_time_lead_s
        if not (math.isfinite(lead) and 0.0 < lead <= MAX_CLIENT_TIME_S):
            raise ConfigError(
                f"mocap_max_time_lead_s={lead} must be > 0 s and at most {MAX_CLIENT_TIME_S:g} s"
            )
        takeover = self.mocap_source_takeover_s
        if takeover is not None and not (math.isfinite(takeover) and takeover > 0.0):
            raise ConfigError(f"mocap_source_takeover_s={takeover} must be > 0 s (or None)")
        if self.mocap_source is not None and not self.mocap_source:
            raise ConfigError("mocap_source must be a non-empty source id (or None)")
        interval = self.fault_log_interval_s
        if not (math.isfinite(interval) and interval > 0.0):
            raise ConfigError(f"fault_log_interval_s={interval} must be > 0 s")
