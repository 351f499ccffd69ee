"""The re-plan of the running plan at the hand's measured peak, and the switch to it.

Once the hand's peak speed has been *measured* (:class:`~throwopt.operator.handpeak.PeakMeter`,
about 30 ms after the peak) while a throw's plan runs, and it asks for a robot speed that
differs from the plan's by ``ClientConfig.replan_min_change`` or more, the running plan is
re-planned to that speed: from its own state a deadline ahead, releasing at the same instant,
warm-started from its own tail (:meth:`~throwopt.planner.result.Plan.continuation`). One
re-plan per throw. The re-plan goes through the client's check, and the blender switches to it
at its first frame (:meth:`~throwopt.teleop.blend.Blender.switch`); a re-plan that is late,
fails or is rejected leaves the running plan in charge.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from throwopt.errors import StateError, ThrowoptError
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

__all__ = ["Replan", "Replanner"]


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


class Replanner:
    """The throw's re-plan (see the module docstring): asked for from the measured peak, taken
    when due.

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
        self._replanned = False  # one re-plan per throw
        self._peak: PeakMeasured | None = None  # the throw's measured peak, not yet used

    @property
    def has_peak(self) -> bool:
        """Whether the throw's measured peak waits to be used."""
        return self._peak is not None

    def start_throw(self) -> None:
        """A new throw: it may be re-planned once, from its own peak."""
        self._replanned = False
        self._peak = None

    def note_peak(self, peak: PeakMeasured) -> None:
        """The hand's peak was measured: used at once, or once the throw's plan runs."""
        self._peak = peak

    def drop_peak(self) -> None:
        """Forget the measured peak (its throw is forgotten)."""
        self._peak = None

    def maybe_replan(
        self, now_s: float, *, is_request_in_flight: bool
    ) -> tuple[Replan | None, PlanInFlight | None]:
        """Ask for the re-plan of the running plan to the measured peak's speed at the tick at
        ``now_s`` [s], if it may and should be: the re-plan asked for (else ``None``), and its
        request in flight (``None`` when none was sent). Call it only with a peak waiting
        (:attr:`has_peak`); ``is_request_in_flight``: a plan request is in flight already."""
        peak = self._peak
        if peak is None:
            return None, None
        cfg = self.config
        if not cfg.replan or cfg.mode != "assist" or self.planner is None or self._replanned:
            self._peak = None
            return None, None
        plan = self.blender.plan
        last = self.blender.last_output
        if (
            is_request_in_flight
            or self.blender.phase is not BlendPhase.AUTO
            or plan is None
            or plan.request is None
            or plan.frames is None
            or last is None
            or last.plan_index < 0
        ):
            if self.blender.phase is BlendPhase.HANDBACK:
                self._peak = None  # that throw's plan is over
            return None, None  # kept for a plan still to come
        self._peak = None
        running = plan.request
        try:
            speed = self.speed_map.robot_speed_mps(
                peak.peak_speed_mps, running.azimuth_deg, running.elevation_deg
            )
        except ThrowoptError as exc:
            logger.info("peak measured at %.3f s: no re-plan (%s)", now_s, exc)
            return None, None
        change = speed / running.speed_mps - 1.0
        if abs(change) < cfg.replan_min_change:
            logger.info(
                "peak measured at %.3f s: %.2f m/s for the plan's %.2f m/s (%+.1f %%); no re-plan",
                now_s,
                speed,
                running.speed_mps,
                100.0 * change,
            )
            return None, None
        horizon_s = start_horizon_s(now_s, self.clock.now_s(), cfg)
        if horizon_s is None:
            return None, None
        frame = last.plan_index + round(horizon_s / cfg.period_s)
        if plan.frames.release_index - frame < cfg.replan_min_frames:
            logger.info(
                "peak measured at %.3f s: the re-plan would start %d frame(s) before the "
                "release (fewer than %d); no re-plan",
                now_s,
                plan.frames.release_index - frame,
                cfg.replan_min_frames,
            )
            return None, None
        until_due_s = now_s + horizon_s - self.clock.now_s()
        try:
            request = plan.continuation(
                frame, speed_mps=speed, timeout_ms=min(cfg.deadline_s, until_due_s) * 1e3
            )
        except ValueError as exc:
            logger.warning(
                "peak measured at %.3f s: the plan cannot be re-planned (%s)", now_s, exc
            )
            return None, None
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
        try:
            pending = self.planner.submit(request, now_s=now_s, deadline_s=until_due_s)
        except ThrowoptError as exc:
            self.counters.replans_failed += 1
            logger.warning("re-plan request failed: %s; the running plan goes on", exc)
            return replan, None
        return replan, PlanInFlight(pending, request, now_s + horizon_s, continues=(plan, frame))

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
