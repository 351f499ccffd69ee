"""The manual-versus-assistance experiment of the original study, in simulation.

Each *trial* (:mod:`throwopt.experiment.trials`) is one operator input (a recording). It is run
twice through the whole client and the simulated robot (:func:`throwopt.sim.lockstep.simulate`,
lock-step): once in manual mode (alpha = 0 always) and once in assist mode (alpha = 1 once a throw
is detected and its plan is accepted). The ball leaves the head by physics in both runs; its
flight is filmed at 140 Hz and measured as the study did (:func:`throwopt.sim.ball.measure_throw`):
the direction from a least-squares line through the flight projected on the xy-plane, the speed as
the average velocity from the release to the landing, and the launch speed from a ballistic fit of
the first samples (:class:`~throwopt.experiment.throw.ThrowOutcome`).

What each throw is compared with:

* **the operator's intent** — what the hand actually did, read from the whole recording
  afterwards (:func:`throwopt.operator.handpeak.hand_motion`): the direction of its fast-phase
  movement and its peak speed; the peak speed maps to a robot ball speed by the same
  :class:`~throwopt.teleop.speedmap.SpeedMap` the client uses
  (:attr:`~throwopt.experiment.result.TrialResult.intended_speed_mps`);
* **the plan** — where the accepted plan aimed: its release state flown ideally and measured the
  same way, from where the simulated ball is measured: where it is out of the head, 30 mm from
  the pocket along the pocket's normal with the pocket moving as the plan brakes it
  (:func:`~throwopt.experiment.throw.plan_aim`), so that like is compared with like (an average
  speed over the flight is not a release speed, and the flight's first 30 ms are not filmed;
  measured from the lift-off instead, every assisted ball came out 1.1-1.5 % "fast");
* **the target** — a point on the floor the intent is aimed at: the floor point that a ball
  launched from the plan's release point, in the hand's direction at the elevation the thrown
  plan was asked for (the forecast's, as the re-plans refined it) and the intended robot speed,
  reaches (:func:`~throwopt.experiment.throw.target_point`). Both throws
  of a trial are scored by their distance from it.

The figures and checks over all trials are :func:`throwopt.experiment.summary.summarize`'s.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from throwopt.experiment.result import Experiment, TrialResult
from throwopt.experiment.summary import summarize
from throwopt.experiment.throw import ThrowOutcome, plan_aim, target_point
from throwopt.experiment.trials import EvaluationError, Trial
from throwopt.operator.config import DetectorConfig
from throwopt.planner.reach import ReachableSpeed
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel, load_model
from throwopt.sim.ball import MeasurementError, ThrowMeasurement
from throwopt.sim.lockstep import constant_envelope, planner_for_latency, simulate
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.plannerport import PlannerFunction
from throwopt.teleop.speedmap import SpeedMap, SpeedMapping

__all__ = ["run_experiment", "run_trial"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


def _plan_aim(plan: Plan | None, model: RobotModel, floor_z_m: float) -> ThrowMeasurement | None:
    if plan is None or plan.release is None:
        return None
    try:
        return plan_aim(plan, model, floor_z_m)
    except MeasurementError as exc:
        logger.warning("the plan's ideal flight cannot be measured: %s", exc)
        return None


def run_trial(
    trial: Trial,
    *,
    model: RobotModel,
    solve: PlannerFunction,
    envelope: ReachableSpeed,
    mapping: SpeedMapping | None = None,
    config: ClientConfig | None = None,
    planner_latency_s: float | None = None,
    detector_config: DetectorConfig | None = None,
) -> TrialResult:
    """Run ``trial`` in manual and in assist mode and compare (see the module docstring).

    Args:
        trial: The operator input.
        model: The robot.
        solve: The planner function ``(request, deadline_s) -> Plan`` (in-process or Zenoh).
        envelope: Reachable speed per direction [m/s].
        mapping: Speed mapping (default: faithful).
        config: Client settings (its ``mode`` is set per run).
        planner_latency_s: Count this planning latency instead of the measured one [s].
        detector_config: Detector settings (an operator profile's; default: the defaults).
    """
    floor_z_m = -model.arm.shoulder_height_m
    executed: list[Plan] = []
    outcomes: dict[str, ThrowOutcome] = {}
    payloads: dict[str, dict[str, Any]] = {}
    for mode in ("manual", "assist"):
        start = time.perf_counter()
        payload = simulate(
            trial.recording,
            mode=mode,
            model=model,
            solve=solve if mode == "assist" else None,
            envelope=envelope,
            mapping=mapping,
            config=config,
            detector_config=detector_config,
            planner_latency_s=planner_latency_s,
            executed=executed if mode == "assist" else None,
            calibration=trial.calibration,
        )
        payloads[mode] = payload
        outcomes[mode] = ThrowOutcome.from_payload(payload, time.perf_counter() - start)
    assist = payloads["assist"]
    intent = assist["intent"]
    # the plan the arm threw with: the throw's, or its re-plan when the client switched to it
    plan = executed[-1] if executed else None
    aim = _plan_aim(plan, model, floor_z_m)
    speed_map = SpeedMap(envelope, mapping)
    hand = trial.hand
    intended = math.nan
    if math.isfinite(hand.peak_speed_mps) and math.isfinite(hand.azimuth_deg):
        intended = speed_map.robot_speed_mps(
            hand.peak_speed_mps, hand.azimuth_deg, hand.elevation_deg
        )
    nan = math.nan
    forecast_elevation = float(intent["elevation_deg"]) if intent else nan
    return TrialResult(
        trial=trial,
        intended_speed_mps=intended,
        detected_t_s=float(intent["t_s"]) if intent else nan,
        forecast_azimuth_deg=float(intent["azimuth_deg"]) if intent else nan,
        forecast_elevation_deg=forecast_elevation,
        forecast_hand_speed_mps=float(intent["hand_speed_mps"]) if intent else nan,
        forecast_robot_speed_mps=float(intent["speed_mps"]) if intent else nan,
        plan_azimuth_deg=aim.azimuth_deg if aim else nan,
        plan_speed_mps=aim.speed_mps if aim else nan,
        plan_launch_speed_mps=aim.launch_speed_mps if aim else nan,
        plan_landing_m=np.asarray(aim.landing_position_m) if aim else np.full(3, nan),
        target_m=target_point(
            plan, hand, _aimed_elevation(plan, forecast_elevation), intended, floor_z_m
        ),
        manual=outcomes["manual"],
        assist=outcomes["assist"],
    )


def _aimed_elevation(plan: Plan | None, forecast_elevation_deg: float) -> float:
    """The elevation the thrown plan was asked for [deg]: a re-plan to a refined forecast takes
    its direction too (``ClientConfig.replan_forecast_min_deg``), and the target is where the
    throw was meant to go when it was thrown, not where the first forecast pointed."""
    if plan is not None and plan.request is not None:
        return float(plan.request.elevation_deg)
    return forecast_elevation_deg


def run_experiment(
    trials: Sequence[Trial],
    *,
    model: RobotModel | None = None,
    solve: PlannerFunction | None = None,
    max_speed_mps: float | None = None,
    envelope: ReachableSpeed | None = None,
    mapping: SpeedMapping | None = None,
    config: ClientConfig | None = None,
    planner_latency_s: float | None = None,
    skipped: Sequence[str] = (),
    progress: Callable[[int, int, TrialResult], None] | None = None,
    detector_config: DetectorConfig | None = None,
) -> Experiment:
    """Run every trial in both modes and summarize.

    Args:
        trials: The operator inputs.
        model: The robot (default: the agile arm).
        solve: The planner function (default: ``throwopt.planner.Planner`` in-process,
            :func:`throwopt.sim.lockstep.planner_for_latency`).
        max_speed_mps: Reachable speed used as a constant envelope when ``envelope`` is None;
            ``None`` (default) uses the planner's shipped envelope table (7 m/s without one).
        envelope: Reachable speed per direction [m/s].
        mapping: Speed mapping.
        config: Client settings.
        planner_latency_s: Count this planning latency instead of the measured one [s].
        skipped: Messages about trial sources that were skipped (kept in the result).
        progress: Called after each trial with (index, count, result).
        detector_config: Detector settings (an operator profile's; default: the defaults).

    Raises:
        EvaluationError: no trials.
    """
    if not trials:
        raise EvaluationError("the experiment needs at least one trial")
    model = model if model is not None else load_model()
    if solve is None:
        solve = planner_for_latency(model, planner_latency_s)
    if envelope is None:
        from throwopt.planner.envelope import reachable_speed

        table = None if max_speed_mps is not None else reachable_speed(model.urdf_path)
        envelope = table or constant_envelope(7.0 if max_speed_mps is None else max_speed_mps)
    results = []
    for index, trial in enumerate(trials):
        result = run_trial(
            trial,
            model=model,
            solve=solve,
            envelope=envelope,
            mapping=mapping,
            config=config,
            planner_latency_s=planner_latency_s,
            detector_config=detector_config,
        )
        results.append(result)
        logger.info("trial %s done", trial.name)
        if progress is not None:
            progress(index, len(trials), result)
    settings = {
        "max_speed_mps": max_speed_mps,
        "mapping": (mapping or SpeedMapping()).mode,
        "planner_latency_s": planner_latency_s,
        "trials": len(trials),
    }
    return Experiment(tuple(results), summarize(results), settings, tuple(skipped))
