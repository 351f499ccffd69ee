"""What one trial and the whole experiment gave: both modes' throws and what they are compared
with (see :mod:`throwopt.experiment.evaluate`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from throwopt.experiment.throw import ThrowOutcome, angle_difference_deg
from throwopt.experiment.trials import Trial

__all__ = ["Experiment", "TrialResult"]


@dataclass(frozen=True, slots=True)
class TrialResult:
    """Both modes of one trial and what they are compared with.

    Attributes:
        trial: The trial.
        intended_speed_mps: The hand's peak speed mapped to a robot ball speed [m/s].
        detected_t_s: When the detector fired [s] (NaN: never).
        forecast_azimuth_deg, forecast_elevation_deg, forecast_hand_speed_mps: The detector's
            forecast at that moment [deg], [m/s] (NaN: never).
        forecast_robot_speed_mps: Its mapped robot speed [m/s] (what the plan was asked for).
        plan_azimuth_deg, plan_speed_mps, plan_launch_speed_mps: Where the accepted plan aimed,
            measured as the cameras would measure the ideal flight from where it leaves the
            head (:func:`~throwopt.experiment.throw.plan_aim`) [deg], [m/s] (NaN without an
            accepted plan).
        plan_landing_m: That ideal flight's landing point [m].
        target_m: The target on the floor (:func:`~throwopt.experiment.throw.target_point`) [m]
            (NaN without a plan).
        manual, assist: The two throws.
    """

    trial: Trial
    intended_speed_mps: float
    detected_t_s: float
    forecast_azimuth_deg: float
    forecast_elevation_deg: float
    forecast_hand_speed_mps: float
    forecast_robot_speed_mps: float
    plan_azimuth_deg: float
    plan_speed_mps: float
    plan_launch_speed_mps: float
    plan_landing_m: np.ndarray = field(repr=False)
    target_m: np.ndarray = field(repr=False)
    manual: ThrowOutcome | None = None
    assist: ThrowOutcome | None = None

    @property
    def ball_never_loaded(self) -> bool:
        """Whether the ball never went into the head, in either mode: the operator's posture,
        copied, never turned the pocket up (each real pitch: a pitcher's forearm turned in
        towards the body, the pocket at most 0.23-0.56 of the 0.7 upwards the loading needs).
        Nothing was thrown; such a trial is left out of the comparisons (and counted)."""
        outcomes = [o for o in (self.manual, self.assist) if o is not None]
        return bool(outcomes) and not any(o.is_ball_loaded for o in outcomes)

    @property
    def ball_lost_before_assist(self) -> bool:
        """Whether the assist run's ball left the head before any assistance could act: before
        its accepted plan started or, without one, before the throw was detected (the operator's
        wind-up, copied under manual control, flung it out). Such a trial says nothing about
        the assistance and is left out of the comparisons (and counted)."""
        assist = self.assist
        if assist is None or not assist.is_thrown:
            return False
        start = assist.plan_start_t_s
        reference = start if math.isfinite(start) else self.detected_t_s
        return math.isfinite(reference) and assist.release_t_s < reference

    def target_distance_m(self, mode: str) -> float:
        """Distance on the floor from the target to where ``mode``'s ball landed [m]."""
        outcome = self.manual if mode == "manual" else self.assist
        if outcome is None or not outcome.is_thrown:
            return math.nan
        return float(np.linalg.norm(outcome.landing_position_m[:2] - self.target_m[:2]))

    def to_json(self) -> dict[str, Any]:
        """The per-trial row of the JSON (no time series)."""
        hand = self.trial.hand

        def throw(outcome: ThrowOutcome | None) -> dict[str, Any] | None:
            if outcome is None:
                return None
            return {
                "is_thrown": outcome.is_thrown,
                "azimuth_deg": outcome.azimuth_deg,
                "speed_mps": outcome.speed_mps,
                "launch_speed_mps": outcome.launch_speed_mps,
                "launch_elevation_deg": outcome.launch_elevation_deg,
                "landing_position_m": outcome.landing_position_m.tolist(),
                "release_t_s": outcome.release_t_s,
                "plan_outcome": outcome.plan_outcome,
                "plan_message": outcome.plan_message,
                "plan_start_t_s": outcome.plan_start_t_s,
                "ball_loaded_t_s": outcome.ball_loaded_t_s,
                "pocket_up_max": outcome.pocket_up_max,
                "replan_outcome": outcome.replan_outcome,
                "replan_change_pct": outcome.replan_change_pct,
                "direction_error_deg": angle_difference_deg(outcome.azimuth_deg, hand.azimuth_deg),
                "target_distance_m": self.target_distance_m(outcome.mode),
                "run_time_s": outcome.run_time_s,
            }

        return {
            "name": self.trial.name,
            "kind": self.trial.kind,
            "source": self.trial.recording.source,
            "hand": {
                "azimuth_deg": hand.azimuth_deg,
                "elevation_deg": hand.elevation_deg,
                "peak_speed_mps": hand.peak_speed_mps,
                "t_peak_s": hand.t_peak_s,
            },
            "intended_speed_mps": self.intended_speed_mps,
            "forecast": {
                "t_s": self.detected_t_s,
                "azimuth_deg": self.forecast_azimuth_deg,
                "elevation_deg": self.forecast_elevation_deg,
                "hand_speed_mps": self.forecast_hand_speed_mps,
                "robot_speed_mps": self.forecast_robot_speed_mps,
            },
            "plan": {
                "azimuth_deg": self.plan_azimuth_deg,
                "speed_mps": self.plan_speed_mps,
                "launch_speed_mps": self.plan_launch_speed_mps,
                "landing_position_m": self.plan_landing_m.tolist(),
            },
            "target_m": self.target_m.tolist(),
            "ball_lost_before_assist": self.ball_lost_before_assist,
            "ball_never_loaded": self.ball_never_loaded,
            "manual": throw(self.manual),
            "assist": throw(self.assist),
        }


@dataclass(frozen=True, slots=True)
class Experiment:
    """Every trial's result and the summary (:func:`throwopt.experiment.summary.summarize`)."""

    results: tuple[TrialResult, ...]
    summary: dict[str, Any]
    settings: dict[str, Any]
    skipped: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "settings": self.settings,
            "summary": self.summary,
            "skipped": list(self.skipped),
            "trials": [r.to_json() for r in self.results],
        }
