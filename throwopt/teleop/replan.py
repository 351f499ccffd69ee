"""Re-plans of the running plan as the throw's estimate improves, and the switch to them.

While a throw's plan runs, the running plan is re-planned (from its own state a deadline ahead,
releasing at the same instant, warm-started from its own tail:
:meth:`~throwopt.planner.result.Plan.continuation`) when

* **the forecast moved**: a refined forecast (``ForecastUpdated``) asks for a robot speed
  ``ClientConfig.replan_forecast_min_change`` or more away from the running plan's, or a
  direction ``ClientConfig.replan_forecast_min_deg`` or more away from it (the angle between
  the two directions). The re-plan takes the forecast's speed and direction;
* **the hand's peak was measured** (:class:`~throwopt.operator.handpeak.PeakMeter`, about
  30 ms after the peak) and asks for a robot speed ``ClientConfig.replan_min_change`` or more
  away from the running plan's. The re-plan takes that speed and keeps the direction. Once
  the peak is measured, forecasts no longer move the plan.

The re-plans never ask more of the planner than it can serve in time: one request in flight
at a time (the throw's own plan included), at least ``ClientConfig.replan_min_interval_s``
between two re-plan requests, at most ``ClientConfig.replan_max_per_throw`` per throw, and
only while ``replan_min_frames`` frames remain before the release. A change that has to wait
(a request in flight, the interval) is weighed again at a later tick with the newest estimate.
Each re-plan goes through the client's check, and the blender switches to it at its first
frame (:meth:`~throwopt.teleop.blend.Blender.switch`); a re-plan that is late, fails or is
rejected leaves the running plan in charge.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from throwopt.errors import StateError, ThrowoptError
from throwopt.operator.forecast import Forecast
from throwopt.operator.handpeak import PeakMeasured
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel
from throwopt.teleop.blend import Blender, BlendPhase
from throwopt.teleop.clock import Clock
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.inflight import PlanInFlight, PlanOutcome, count_outcome, start_horizon_s
from throwopt.teleop.plancheck import PlanChecker
from throwopt.teleop.plannerport import PlannerPort
from throwopt.teleop.speedmap import SpeedMap

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["Replan", "Replanner", "direction_change_deg"]


def direction_change_deg(
    azimuth_deg: float, elevation_deg: float, to_azimuth_deg: float, to_elevation_deg: float
) -> float:
    """The angle between two directions given as azimuth and elevation [deg]."""
    a0, e0, a1, e1 = np.radians([azimuth_deg, elevation_deg, to_azimuth_deg, to_elevation_deg])
    u = np.array([np.cos(e0) * np.cos(a0), np.cos(e0) * np.sin(a0), np.sin(e0)])
    v = np.array([np.cos(e1) * np.cos(a1), np.cos(e1) * np.sin(a1), np.sin(e1)])
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), float(u @ v))))


@dataclass(frozen=True, slots=True)
class Replan:
    """A re-plan asked for: the throw's newer estimate against the running plan.

    Attributes:
        t_s: When it was asked for (client clock) [s].
        t_peak_s: When the hand's peak was, measured or forecast (mocap clock) [s].
        hand_speed_mps: The measured or forecast peak hand speed [m/s].
        from_speed_mps: The running plan's robot ball speed [m/s].
        speed_mps: The re-plan's robot ball speed [m/s].
        frame: The running plan's frame the re-plan starts at.
        request: The request (its direction is the re-plan's).
        reason: ``"peak"`` (the measured peak) or ``"forecast"`` (a refined forecast).
        direction_change_deg: The angle from the running plan's direction to the re-plan's
            [deg] (0 for ``"peak"``).
    """

    t_s: float
    t_peak_s: float
    hand_speed_mps: float
    from_speed_mps: float
    speed_mps: float
    frame: int
    request: PlanRequest
    reason: str = "peak"
    direction_change_deg: float = 0.0


class Replanner:
    """The throw's re-plans (see the module docstring): asked for from refined forecasts and
    the measured peak, taken when due.

    Args:
        model: The client's robot model (velocity limits, joint names).
        config: The client's settings.
        counters: Where re-plans are counted.
        clock: The client's clock (how late the tick runs).
        planner: The planner port (``None``: no re-plans).
        speed_map: Hand speed -> robot speed.
        checker: The client's plan check.
        blender: The blender running the plan.
        accepted_plans: Where each re-plan the blender switched to is appended.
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
        blender: Blender,
        accepted_plans: list[Plan],
    ) -> None:
        self.model = model
        self.config = config
        self.counters = counters
        self.clock = clock
        self.planner = planner
        self.speed_map = speed_map
        self.checker = checker
        self.blender = blender
        self.accepted_plans = accepted_plans
        self.replans: list[Replan] = []
        self._replans_left = config.replan_max_per_throw
        self._is_peak_used = False  # the throw's peak was weighed: forecasts no longer count
        self._peak: PeakMeasured | None = None  # the throw's measured peak, not yet used
        self._forecast: Forecast | None = None  # the throw's newest forecast, not yet weighed
        self._last_request_s = -math.inf

    @property
    def has_peak(self) -> bool:
        """Whether the throw's measured peak waits to be used."""
        return self._peak is not None

    @property
    def has_news(self) -> bool:
        """Whether a measured peak or a refined forecast waits to be weighed."""
        return self._peak is not None or self._forecast is not None

    def start_throw(self) -> None:
        """A new throw: it may be re-planned ``replan_max_per_throw`` times."""
        self._replans_left = self.config.replan_max_per_throw
        self._is_peak_used = False
        self._peak = None
        self._forecast = None
        self._last_request_s = -math.inf

    def note_peak(self, peak: PeakMeasured) -> None:
        """The hand's peak was measured: used at once, or once the throw's plan runs."""
        self._peak = peak
        self._forecast = None

    def note_forecast(self, forecast: Forecast) -> None:
        """A refined forecast of the throw: weighed once the throw's plan runs (until the
        peak is measured)."""
        if not self._is_peak_used and self._peak is None:
            self._forecast = forecast

    def drop_peak(self) -> None:
        """Forget the measured peak and the forecast (their throw is forgotten)."""
        self._peak = None
        self._forecast = None

    def maybe_replan(
        self, now_s: float, *, is_request_in_flight: bool
    ) -> tuple[Replan | None, PlanInFlight | None]:
        """Ask for a re-plan of the running plan at the tick at ``now_s`` [s], if it may and
        should be (the module docstring): the re-plan asked for (else ``None``), and its
        request in flight (``None`` when none was sent). ``is_request_in_flight``: a plan
        request is in flight already."""
        if not self.has_news:
            return None, None
        cfg = self.config
        if not cfg.replan or cfg.mode != "assist" or self.planner is None:
            self.drop_peak()
            return None, None
        plan = self.blender.plan
        last = self.blender.last_output
        if self.blender.phase is BlendPhase.HANDBACK or self._replans_left <= 0:
            self.drop_peak()  # that throw's plan is over, or re-planned enough
            return None, None
        if (
            is_request_in_flight
            or now_s < self._last_request_s + cfg.replan_min_interval_s - 1e-9
            or self.blender.phase is not BlendPhase.AUTO
            or plan is None
            or plan.request is None
            or plan.frames is None
            or last is None
            or last.plan_index < 0
        ):
            return None, None  # kept for a later tick (or a plan still to come)
        running = plan.request
        if self._peak is not None:
            peak, self._peak = self._peak, None
            self._is_peak_used = True
            target = (
                peak.t_peak_s,
                peak.peak_speed_mps,
                running.azimuth_deg,
                running.elevation_deg,
                "peak",
            )
        else:
            forecast, self._forecast = self._forecast, None
            if forecast is None or self._replans_left <= 1:
                return None, None  # the last re-plan is kept for the measured peak
            target = (
                forecast.t_peak_s,
                forecast.peak_speed_mps,
                forecast.azimuth_deg,
                forecast.elevation_deg,
                "forecast",
            )
        return self._replan_to(now_s, plan, last.plan_index, *target)

    def _replan_to(
        self,
        now_s: float,
        plan: Plan,
        plan_index: int,
        t_peak_s: float,
        hand_speed_mps: float,
        azimuth_deg: float,
        elevation_deg: float,
        reason: str,
    ) -> tuple[Replan | None, PlanInFlight | None]:
        """The re-plan of ``plan`` (at its frame ``plan_index`` this tick) to the hand's speed
        and direction, if it changes enough and there is time for it."""
        cfg = self.config
        running = plan.request
        frames = plan.frames
        if running is None or frames is None or self.planner is None:
            return None, None
        try:
            speed = self.speed_map.robot_speed_mps(hand_speed_mps, azimuth_deg, elevation_deg)
        except ThrowoptError as exc:
            logger.info("%s at %.3f s: no re-plan (%s)", reason, now_s, exc)
            return None, None
        change = speed / running.speed_mps - 1.0
        turn_deg = direction_change_deg(
            running.azimuth_deg, running.elevation_deg, azimuth_deg, elevation_deg
        )
        if reason == "peak":
            is_worth = abs(change) >= cfg.replan_min_change
        else:
            is_worth = (
                abs(change) >= cfg.replan_forecast_min_change
                or turn_deg >= cfg.replan_forecast_min_deg
            )
        if not is_worth:
            logger.info(
                "%s at %.3f s: %.2f m/s for the plan's %.2f m/s (%+.1f %%), %.2f deg away; "
                "no re-plan",
                reason,
                now_s,
                speed,
                running.speed_mps,
                100.0 * change,
                turn_deg,
            )
            return None, None
        horizon_s = start_horizon_s(now_s, self.clock.now_s(), cfg)
        if horizon_s is None:
            return None, None
        frame = plan_index + round(horizon_s / cfg.period_s)
        if frames.release_index - frame < cfg.replan_min_frames:
            logger.info(
                "%s at %.3f s: the re-plan would start %d frame(s) before the release (fewer "
                "than %d); no re-plan",
                reason,
                now_s,
                frames.release_index - frame,
                cfg.replan_min_frames,
            )
            return None, None
        # as a throw's plan, it may still be taken late_join_ticks after it is due (joining at
        # its frame for that tick): the planner has until then
        join_s = cfg.late_join_ticks * cfg.period_s
        wait_s = now_s + horizon_s - self.clock.now_s() + join_s
        try:
            request = plan.continuation(
                frame, speed_mps=speed, timeout_ms=min(cfg.deadline_s + join_s, wait_s) * 1e3
            )
        except ValueError as exc:
            logger.warning("%s at %.3f s: the plan cannot be re-planned (%s)", reason, now_s, exc)
            return None, None
        if reason == "forecast":
            request = dataclasses.replace(
                request, azimuth_deg=float(azimuth_deg), elevation_deg=float(elevation_deg)
            )
        self._replans_left -= 1
        self._last_request_s = float(now_s)
        self.counters.replans_requested += 1
        replan = Replan(
            t_s=float(now_s),
            t_peak_s=float(t_peak_s),
            hand_speed_mps=float(hand_speed_mps),
            from_speed_mps=running.speed_mps,
            speed_mps=speed,
            frame=frame,
            request=request,
            reason=reason,
            direction_change_deg=turn_deg if reason == "forecast" else 0.0,
        )
        self.replans.append(replan)
        logger.info(
            "%s at %.3f s: hand %.2f m/s -> robot %.2f m/s (the plan's %.2f, %+.1f %%), "
            "%.2f deg away; re-plan from frame %d",
            reason,
            now_s,
            hand_speed_mps,
            speed,
            running.speed_mps,
            100.0 * change,
            replan.direction_change_deg,
            frame,
        )
        try:
            pending = self.planner.submit(request, now_s=now_s, deadline_s=wait_s)
        except ThrowoptError as exc:
            self.counters.replans_failed += 1
            logger.warning("re-plan request failed: %s; the running plan goes on", exc)
            return replan, None
        due_s = now_s + horizon_s
        return replan, PlanInFlight(
            pending,
            request,
            due_s,
            continues=(plan, frame),
            join_until_s=due_s + join_s if join_s > 0.0 else None,
        )

    def take_due(self, now_s: float, in_flight: PlanInFlight) -> tuple[PlanOutcome, str]:
        """The re-plan ``in_flight``, due at the tick at ``now_s`` [s]: what became of it and
        why. Whatever it is, the arm is never without a plan: a re-plan not taken leaves the
        running one in charge."""
        if in_flight.continues is None:
            raise StateError("take_due needs a re-plan: PlanInFlight.continues is None")
        base, frame = in_flight.continues
        plan, outcome, message = in_flight.arrived_plan(now_s)
        if plan is None:
            return self._not_taken(outcome, message)
        blender = self.blender
        if blender.phase is not BlendPhase.AUTO or blender.plan is not base:
            return self._not_taken(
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
            return self._not_taken(
                PlanOutcome.REJECTED,
                f"due at the running plan's frame {index}, made for frame {frame}",
            )
        check = self.checker.check(plan, in_flight.request)
        if not check.is_ok:
            return self._not_taken(
                PlanOutcome.REJECTED, f"rejected by the client's check: {check.reason}"
            )
        step = np.abs(frames.q_rad[late] - last.q_auto_rad)
        limit = self.model.max_dq_rad_s * self.config.period_s
        if np.any(step > limit):
            j = int(np.argmax(step / limit))
            return self._not_taken(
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

    def _not_taken(self, outcome: PlanOutcome, message: str) -> tuple[PlanOutcome, str]:
        """Count and log a re-plan that is not taken; the running plan goes on."""
        count_outcome(self.counters, "replans", outcome)
        logger.warning("re-plan %s; the running plan goes on", message)
        return outcome, message
