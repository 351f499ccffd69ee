"""The manual-versus-assistance experiment of the original study, in simulation.

Each *trial* is one operator input (a recording). It is run twice through the whole client and the
simulated robot (:func:`throwopt.cli.simulate.simulate`, lock-step): once in manual mode
(alpha = 0 always) and once in assist mode (alpha = 1 once a throw is detected and its plan is
accepted). The ball leaves the head by physics in both runs; its flight is filmed at 140 Hz and
measured as the study did (:func:`throwopt.sim.ball.measure_throw`): the direction from a least-squares
line through the flight projected on the xy-plane, the speed as the average velocity from the
release to the landing, and the launch speed from a ballistic fit of the first samples.

What each throw is compared with:

* **the operator's intent** — what the hand actually did, read from the whole recording afterwards
  (:func:`throwopt.operator.intent.hand_motion`): the direction of its fast-phase movement and its peak
  speed; the peak speed maps to a robot ball speed by the same :class:`~throwopt.teleop.speedmap.SpeedMap`
  the client uses (:attr:`TrialResult.intended_speed_mps`);
* **the plan** — where the accepted plan aimed: its release state flown ideally and measured the
  same way, from where the simulated ball is measured: where it is out of the head, 30 mm from
  the pocket along the pocket's normal with the pocket moving as the plan brakes it
  (:func:`plan_aim`), so that like is compared with like (an average speed over the flight is not
  a release speed, and the flight's first 30 ms are not filmed; measured from the lift-off
  instead, every assisted ball came out 1.1-1.5 % "fast");
* **the target** — a point on the floor the intent is aimed at: the floor point that a ball
  launched from the plan's release point, in the hand's direction at the forecast elevation and the
  intended robot speed, reaches. Both throws of a trial are scored by their distance from it.

Trials: seeded synthetic operators (:mod:`throwopt.operator.synthetic`; the default seed is not one any
part was tuned on) and, when ``../shared/data/mocap/csv_throwaligned`` exists, the real pitches in
it, read in place (never copied into the project).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.errors import RecordingError, ThrowoptError
from throwopt.operator.intent import HandMotion, hand_motion
from throwopt.operator.recording import Recording, read_recording
from throwopt.planner.reach import Envelope
from throwopt.planner.result import Plan, PlanRequest
from throwopt.robot.model import RobotModel, load_model
from throwopt.sim.ball import (
    DEFAULT_DRAG,
    Flight,
    MeasurementError,
    ThrowMeasurement,
    camera_samples,
    fly,
    measure_throw,
    predict_measurement,
)
from throwopt.teleop.client import ClientConfig, PlannerFunction
from throwopt.teleop.speedmap import SpeedMap, SpeedMapping

__all__ = [
    "DEFAULT_MOCAP_DIR",
    "DEFAULT_SEED",
    "DEFAULT_TRIALS",
    "EvaluationError",
    "Experiment",
    "ThrowOutcome",
    "Trial",
    "TrialResult",
    "angle_difference_deg",
    "constant_envelope",
    "plan_aim",
    "recorded_trials",
    "run_experiment",
    "run_trial",
    "spearman",
    "summarize",
    "synthetic_trials",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The shared real recordings, relative to the project root (read in place, never copied).
DEFAULT_MOCAP_DIR = Path(__file__).resolve().parents[3] / "shared" / "data" / "mocap"
#: Seed of the synthetic operators: no detector, speed map or planner setting was tuned on it.
DEFAULT_SEED = 20240607
#: Synthetic operators in ``throwopt evaluate``. The speed-rank check is a Spearman correlation,
#: and over 8 operators it is mostly luck of the draw: with the forecast's speed error (about
#: 3.4 % sd against the truth) it fell below 0.9 on 10 % of 120 seeds at 8 operators, 3 % at 16
#: (the forecast alone, against the measured hands; docs/handover.md, "Eighth session").
DEFAULT_TRIALS = 16
#: The issue's bars (issue 7, "Must show").
THRESHOLDS: dict[str, float] = {
    "plan_direction_median_deg": 1.0,
    "plan_direction_worst_deg": 2.0,
    "plan_speed_median_pct": 3.0,
    "plan_speed_worst_pct": 5.0,
    "hand_direction_median_deg": 3.0,
    "speed_rank_correlation_min": 0.9,
}


class EvaluationError(ThrowoptError):
    """The experiment could not be set up (no trials, a bad trial count...)."""


# --------------------------------------------------------------------------------- values
@dataclass(frozen=True, slots=True)
class Trial:
    """One operator input, run once per mode.

    Attributes:
        name: Short label (``"syn-03"``, ``"cmu_124_01"``).
        kind: ``"synthetic"`` or ``"recorded"``.
        recording: The operator's arm.
        hand: What the hand actually did (the intent's truth).
    """

    name: str
    kind: str
    recording: Recording = field(repr=False)
    hand: HandMotion


@dataclass(frozen=True, slots=True)
class ThrowOutcome:
    """One mode's throw of one trial.

    Attributes:
        mode: ``"manual"`` or ``"assist"``.
        is_thrown: Whether the ball left the head and could be measured.
        azimuth_deg, speed_mps, launch_speed_mps, launch_elevation_deg: The study's measurement
            (NaN when not thrown) [deg], [m/s].
        landing_position_m: Where the ball reached the floor, base frame [m] (NaN when not).
        release_t_s: When the ball left the head [s] (recording clock; NaN when it did not).
        samples_xy_m: Camera samples projected on the floor plane, (M, 2) [m].
        t_s, alpha: Per tick: time [s] and blend weight.
        pitch_cmd_rad, pitch_manual_rad, pitch_measured_rad: Shoulder pitch per tick: commanded,
            the manual target and measured by the motor [rad].
        plan_outcome: The client's verdict on the plan (``accepted``, ``late``...) or ``""``.
        run_time_s: Wall time of the run [s].
        plan_message: Why (the planner's message, the client check's reason, or when the plan
            arrived), or ``""``.
        plan_start_t_s: When the accepted plan's first frame ran [s] (NaN: none).
        ball_loaded_t_s: When the ball went into the head [s] (NaN: never: the pocket did not
            face up enough while the ball waited, see ``throwopt.cli.simulate.LOAD_POCKET_UP``).
        pocket_up_max: The most the pocket faced up while the ball waited (the normal's upward
            component; NaN when the run ended before the ball could go in).
        replan_outcome: What became of the throw's re-plan to the hand's measured peak
            (``ClientConfig.replan``: ``accepted``, ``late``...), ``""`` without one.
        replan_change_pct: The re-plan's robot speed against the running plan's [%] (NaN
            without one).
    """

    mode: str
    is_thrown: bool
    azimuth_deg: float
    speed_mps: float
    launch_speed_mps: float
    launch_elevation_deg: float
    landing_position_m: np.ndarray = field(repr=False)
    release_t_s: float
    samples_xy_m: np.ndarray = field(repr=False)
    t_s: np.ndarray = field(repr=False)
    alpha: np.ndarray = field(repr=False)
    pitch_cmd_rad: np.ndarray = field(repr=False)
    pitch_manual_rad: np.ndarray = field(repr=False)
    pitch_measured_rad: np.ndarray = field(repr=False)
    plan_outcome: str
    run_time_s: float
    plan_message: str = ""
    plan_start_t_s: float = math.nan
    ball_loaded_t_s: float = math.nan
    pocket_up_max: float = math.nan
    replan_outcome: str = ""
    replan_change_pct: float = math.nan

    @property
    def is_ball_loaded(self) -> bool:
        """Whether the ball went into the head at all."""
        return math.isfinite(self.ball_loaded_t_s)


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
            head (:func:`plan_aim`) [deg], [m/s] (NaN without an accepted plan).
        plan_landing_m: That ideal flight's landing point [m].
        target_m: The target on the floor (see the module docstring) [m] (NaN without a plan).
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
    """Every trial's result and the summary (see :func:`summarize`)."""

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


# --------------------------------------------------------------------------------- maths
def angle_difference_deg(a_deg: float, b_deg: float) -> float:
    """``a - b`` wrapped to (-180, 180] [deg] (NaN if either is NaN)."""
    if not (math.isfinite(a_deg) and math.isfinite(b_deg)):
        return math.nan
    d = (a_deg - b_deg + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d


def _ranks(values: np.ndarray) -> np.ndarray:
    """Average ranks (ties share the mean of their ranks), 1-based."""
    order = np.argsort(values, kind="mergesort")
    ranks = np.empty(values.size)
    sorted_values = values[order]
    i = 0
    while i < values.size:
        j = i
        while j + 1 < values.size and sorted_values[j + 1] == sorted_values[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation of the finite pairs (NaN with fewer than 3)."""
    a = np.asarray(x, dtype=float)
    b = np.asarray(y, dtype=float)
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    if a.size < 3:
        return math.nan
    ra, rb = _ranks(a), _ranks(b)
    ra -= ra.mean()
    rb -= rb.mean()
    denominator = math.sqrt(float(ra @ ra) * float(rb @ rb))
    return float(ra @ rb) / denominator if denominator > 0 else math.nan


def constant_envelope(speed_mps: float) -> Envelope:
    """The same reachable speed [m/s] in every direction."""

    def envelope(azimuth_deg: float, elevation_deg: float) -> float:
        return speed_mps

    return envelope


# --------------------------------------------------------------------------------- trials
def synthetic_trials(count: int, seed: int = DEFAULT_SEED) -> list[Trial]:
    """``count`` throws, each by a new random operator drawn from ``seed``."""
    from throwopt.operator.synthetic import random_operator, random_throw, synthesize_throw

    if count < 0:
        raise EvaluationError(f"synthetic trial count={count} must be >= 0")
    rng = np.random.default_rng(seed)
    trials = []
    for index in range(count):
        operator = random_operator(rng)
        made = synthesize_throw(random_throw(rng), operator, rng)
        recording = made.recording
        trials.append(Trial(f"syn-{index:02d}", "synthetic", recording, hand_motion(recording)))
    return trials


def recorded_trials(
    mocap_dir: str | Path | None = None, *, limit: int | None = None
) -> tuple[list[Trial], str | None]:
    """The real pitches of ``mocap_dir/csv_throwaligned`` (read in place).

    Returns the trials and a message when there are none (the folder is absent) or some files
    were left out because they cannot be read (each named with its error); else ``None``.
    """
    root = Path(mocap_dir) if mocap_dir is not None else DEFAULT_MOCAP_DIR
    folder = root / "csv_throwaligned"
    if not folder.is_dir():
        return [], f"no real recordings: {folder} is absent (skipped)"
    paths = sorted(folder.glob("*.csv"))
    if limit is not None:
        paths = paths[:limit]
    trials, unreadable = [], []
    for path in paths:
        try:
            recording = read_recording(path)
        except RecordingError as exc:  # one corrupt file does not cost the others
            logger.warning("left out %s", exc)
            unreadable.append(str(exc))
            continue
        trials.append(Trial(path.stem, "recorded", recording, hand_motion(recording)))
    notes = []
    if unreadable:
        notes.append(
            f"left out {len(unreadable)} unreadable recording(s): " + "; ".join(unreadable)
        )
    if not trials:
        notes.append(f"no real recordings: {folder} holds no readable CSV (skipped)")
    return trials, "; ".join(notes) or None


# --------------------------------------------------------------------------------- runs
def _outcome(payload: dict[str, Any], run_time_s: float) -> ThrowOutcome:
    commands = payload["commands"]
    q_cmd = np.array(commands["q_cmd_rad"], dtype=float)
    q_manual = np.array(commands["q_manual_rad"], dtype=float)
    q_measured = np.array(commands["measured_q_rad"], dtype=float)
    measured = payload["measured"]
    ball = payload["ball"]
    samples = np.array(ball["samples"]["position_m"], dtype=float).reshape(-1, 3)
    nan3 = np.full(3, math.nan)
    is_thrown = measured is not None
    plan = payload.get("plan") or {}
    replan = plan.get("replan") or {}
    change = math.nan
    if replan:
        change = 100.0 * (float(replan["speed_mps"]) / float(replan["from_speed_mps"]) - 1.0)
    return ThrowOutcome(
        mode=payload["mode"],
        is_thrown=is_thrown,
        azimuth_deg=float(measured["azimuth_deg"]) if is_thrown else math.nan,
        speed_mps=float(measured["speed_mps"]) if is_thrown else math.nan,
        launch_speed_mps=float(measured["launch_speed_mps"]) if is_thrown else math.nan,
        launch_elevation_deg=float(measured["launch_elevation_deg"]) if is_thrown else math.nan,
        landing_position_m=np.array(measured["landing_position_m"], float) if is_thrown else nan3,
        release_t_s=float(ball["release_t_s"]) if ball.get("release_t_s") is not None else math.nan,
        samples_xy_m=samples[:, :2].copy(),
        t_s=np.array(commands["t_s"], dtype=float),
        alpha=np.array(commands["alpha"], dtype=float),
        pitch_cmd_rad=q_cmd[:, 0].copy(),
        pitch_manual_rad=q_manual[:, 0].copy(),
        pitch_measured_rad=q_measured[:, 0].copy(),
        plan_outcome=str(plan.get("outcome", "")),
        run_time_s=run_time_s,
        plan_message=str(plan.get("message", "")),
        plan_start_t_s=_finite_or_nan(plan.get("start_t_s")),
        ball_loaded_t_s=_finite_or_nan(ball.get("loaded_t_s")),
        pocket_up_max=_finite_or_nan(ball.get("pocket_up_max")),
        replan_outcome=str(replan.get("outcome") or ""),
        replan_change_pct=change,
    )


def _finite_or_nan(value: object) -> float:
    return float(value) if isinstance(value, int | float) and math.isfinite(value) else math.nan


def plan_aim(
    plan: Plan, model: RobotModel, floor_z_m: float, *, rim_depth_m: float | None = None
) -> ThrowMeasurement:
    """Where ``plan`` aims, measured as the simulated ball is: the ideal flight from the plan's
    release (gravity and drag), filmed from where the ball is out of the head -- its offset from
    the pocket point along the pocket normal reaches ``rim_depth_m`` (default: the simulator's
    :class:`~throwopt.sim.physics.PocketContact`), the pocket moving as the plan's samples brake it
    -- to the floor, at the cameras' 140 Hz.

    Raises:
        MeasurementError: the plan has no release, or its flight cannot be measured.
    """
    from throwopt.sim.physics import PocketContact

    release = plan.release
    if release is None:
        raise MeasurementError("the plan has no release")
    rim = PocketContact().rim_depth_m if rim_depth_m is None else float(rim_depth_m)
    flight = fly(
        release.ball_position_m,
        release.ball_velocity_mps,
        floor_z_m=floor_z_m,
        drag=DEFAULT_DRAG,
        t0_s=release.t_s,
    )
    start = 0
    in_plan = np.flatnonzero(flight.t_s <= plan.t_s[-1])
    for k in in_plan:
        t = float(flight.t_s[k])
        q = np.array([np.interp(t, plan.t_s, plan.q_rad[:, j]) for j in range(model.nq)])
        pocket, _, normal = model.ball_state(q, np.zeros(model.nv))
        if float((flight.position_m[k] - pocket) @ normal) >= rim:
            start = int(k)
            break
    out = Flight(
        flight.t_s[start:],
        flight.position_m[start:],
        flight.velocity_mps[start:],
        flight.floor_z_m,
        flight.has_landed,
    )
    samples = camera_samples(out)
    return measure_throw(samples.t_s, samples.position_m, floor_z_m=floor_z_m)


def _plan_aim(plan: Plan | None, model: RobotModel, floor_z_m: float) -> ThrowMeasurement | None:
    if plan is None or plan.release is None:
        return None
    try:
        return plan_aim(plan, model, floor_z_m)
    except MeasurementError as exc:
        logger.warning("the plan's ideal flight cannot be measured: %s", exc)
        return None


def _target(
    plan: Plan | None,
    hand: HandMotion,
    elevation_deg: float,
    speed_mps: float,
    floor_z_m: float,
) -> np.ndarray:
    if plan is None or plan.release is None or not math.isfinite(hand.azimuth_deg):
        return np.full(3, math.nan)
    request = PlanRequest(hand.azimuth_deg, elevation_deg, speed_mps)
    try:
        aim = predict_measurement(
            plan.release.ball_position_m, request.target_velocity_mps(), floor_z_m
        )
    except MeasurementError:
        return np.full(3, math.nan)
    return np.asarray(aim.landing_position_m, dtype=float)


def run_trial(
    trial: Trial,
    *,
    model: RobotModel,
    solve: PlannerFunction,
    envelope: Envelope,
    mapping: SpeedMapping | None = None,
    config: ClientConfig | None = None,
    planner_latency_s: float | None = None,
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
    """
    from throwopt.cli.simulate import simulate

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
            planner_latency_s=planner_latency_s,
            executed=executed if mode == "assist" else None,
        )
        payloads[mode] = payload
        outcomes[mode] = _outcome(payload, time.perf_counter() - start)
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
        target_m=_target(plan, hand, forecast_elevation, intended, floor_z_m),
        manual=outcomes["manual"],
        assist=outcomes["assist"],
    )


def _stats(values: Sequence[float]) -> dict[str, float | int]:
    array = np.abs(np.asarray(values, dtype=float))
    array = array[np.isfinite(array)]
    if array.size == 0:
        return {"median": math.nan, "worst": math.nan, "count": 0}
    return {"median": float(np.median(array)), "worst": float(np.max(array)), "count": array.size}


def summarize(results: Sequence[TrialResult]) -> dict[str, Any]:
    """The experiment's figures.

    Keys: ``assist_vs_plan`` (direction [deg] and speed [%] errors, median and worst, of the
    assisted throws against where their plan aimed), ``assist_vs_hand`` and ``manual_vs_hand``
    (direction errors against the hand's direction [deg]; ``launch_speed_pct``: the ball's
    launch speed against the intended robot speed [%], both speeds at the release;
    ``speed_pct``: the study's mean speed from release to landing against that same intended
    release speed [%], which the flight raises by 11-32 % whoever threw: not a measure of the
    throw, kept for comparison with earlier runs), ``speed_rank_correlation`` (Spearman, hand
    peak speeds vs assisted ball speeds;
    ``speed_rank_correlation_stages`` splits it: hand vs the intended robot speed, and that vs
    the assisted ball's speed; ``hand_to_launch`` is the rank against the launch speeds),
    ``target_distance_m`` (median and worst per mode), ``counts`` and ``checks`` (each issue bar
    with its value and whether it holds), ``ball_lost_before_assist`` (the trials whose ball
    left the head before the assistance could act, in both modes: left out of every figure and
    counted, see :attr:`TrialResult.ball_lost_before_assist`), ``ball_never_loaded`` (the trials
    whose ball never went into the head: left out and counted, see
    :attr:`TrialResult.ball_never_loaded`).
    """
    plan_dir, plan_speed, plan_launch = [], [], []
    hand_dir: dict[str, list[float]] = {"manual": [], "assist": []}
    hand_speed: dict[str, list[float]] = {"manual": [], "assist": []}
    hand_launch: dict[str, list[float]] = {"manual": [], "assist": []}
    target: dict[str, list[float]] = {"manual": [], "assist": []}
    thrown = {"manual": 0, "assist": 0}
    operator_speeds, intended_speeds, assisted_speeds, launch_speeds = [], [], [], []
    accepted = 0
    lost = [r.trial.name for r in results if r.ball_lost_before_assist]
    not_loaded = [r.trial.name for r in results if r.ball_never_loaded]
    for result in results:
        if result.ball_lost_before_assist or result.ball_never_loaded:
            continue  # the wind-up's ball, or no ball at all: nothing to compare (counted)
        hand = result.trial.hand
        for mode, outcome in (("manual", result.manual), ("assist", result.assist)):
            if outcome is None or not outcome.is_thrown:
                continue
            thrown[mode] += 1
            hand_dir[mode].append(angle_difference_deg(outcome.azimuth_deg, hand.azimuth_deg))
            intended = result.intended_speed_mps
            if math.isfinite(intended) and intended > 0:
                hand_speed[mode].append(100.0 * (outcome.speed_mps / intended - 1.0))
                if math.isfinite(outcome.launch_speed_mps):
                    hand_launch[mode].append(100.0 * (outcome.launch_speed_mps / intended - 1.0))
            target[mode].append(result.target_distance_m(mode))
        assist = result.assist
        if assist is not None and assist.plan_outcome == "accepted":
            accepted += 1
        if assist is not None and assist.is_thrown and math.isfinite(result.plan_azimuth_deg):
            plan_dir.append(angle_difference_deg(assist.azimuth_deg, result.plan_azimuth_deg))
            plan_speed.append(100.0 * (assist.speed_mps / result.plan_speed_mps - 1.0))
            plan_launch.append(100.0 * (assist.launch_speed_mps / result.plan_launch_speed_mps - 1))
        if assist is not None and assist.is_thrown:
            operator_speeds.append(hand.peak_speed_mps)
            intended_speeds.append(result.intended_speed_mps)
            assisted_speeds.append(assist.speed_mps)
            launch_speeds.append(assist.launch_speed_mps)
    rank = spearman(operator_speeds, assisted_speeds)
    # where the order is lost: the forecast and the speed mapping (hand -> the robot speed the
    # plan was asked for), or the throw and its measure (that speed -> the ball's mean speed)
    rank_stages = {
        "hand_to_intended": spearman(operator_speeds, intended_speeds),
        "intended_to_assisted": spearman(intended_speeds, assisted_speeds),
        # not a check: the same with the launch speed instead of the study's mean speed from
        # release to landing, which also depends on the direction (a ball thrown down gains
        # 11-32 % on its way): what the flight adds to the rank's noise
        "hand_to_launch": spearman(operator_speeds, launch_speeds),
    }
    summary: dict[str, Any] = {
        "counts": {
            "trials": len(results),
            "manual_thrown": thrown["manual"],
            "assist_thrown": thrown["assist"],
            "plans_accepted": accepted,
            "replans_accepted": sum(
                r.assist is not None and r.assist.replan_outcome == "accepted" for r in results
            ),
            "assist_compared_with_plan": len(plan_dir),
            "ball_lost_before_assist": len(lost),
            "ball_never_loaded": len(not_loaded),
        },
        "ball_lost_before_assist": lost,
        "ball_never_loaded": not_loaded,
        "assist_vs_plan": {
            "direction_deg": _stats(plan_dir),
            "speed_pct": _stats(plan_speed),
            "launch_speed_pct": _stats(plan_launch),
        },
        "assist_vs_hand": {
            "direction_deg": _stats(hand_dir["assist"]),
            "launch_speed_pct": _stats(hand_launch["assist"]),
            "speed_pct": _stats(hand_speed["assist"]),
        },
        "manual_vs_hand": {
            "direction_deg": _stats(hand_dir["manual"]),
            "launch_speed_pct": _stats(hand_launch["manual"]),
            "speed_pct": _stats(hand_speed["manual"]),
        },
        "speed_rank_correlation": rank,
        "speed_rank_correlation_stages": rank_stages,
        "target_distance_m": {
            "manual": _stats(target["manual"]),
            "assist": _stats(target["assist"]),
        },
    }
    summary["checks"] = _checks(summary)
    return summary


def _checks(summary: dict[str, Any]) -> dict[str, dict[str, Any]]:
    t = THRESHOLDS
    plan = summary["assist_vs_plan"]
    manual_dir = summary["manual_vs_hand"]["direction_deg"]["median"]
    assist_dir = summary["assist_vs_hand"]["direction_deg"]["median"]

    def at_most(value: float, bound: float) -> dict[str, Any]:
        return {"value": value, "bound": bound, "holds": bool(value <= bound)}

    rank = summary["speed_rank_correlation"]
    return {
        "plan_direction_median_deg": at_most(
            plan["direction_deg"]["median"], t["plan_direction_median_deg"]
        ),
        "plan_direction_worst_deg": at_most(
            plan["direction_deg"]["worst"], t["plan_direction_worst_deg"]
        ),
        "plan_speed_median_pct": at_most(plan["speed_pct"]["median"], t["plan_speed_median_pct"]),
        "plan_speed_worst_pct": at_most(plan["speed_pct"]["worst"], t["plan_speed_worst_pct"]),
        "hand_direction_median_deg": at_most(assist_dir, t["hand_direction_median_deg"]),
        "manual_clearly_worse": {
            "value": manual_dir,
            "bound": assist_dir,
            "holds": bool(manual_dir > 2.0 * assist_dir),
        },
        "speed_rank_correlation": {
            "value": rank,
            "bound": t["speed_rank_correlation_min"],
            "holds": bool(rank >= t["speed_rank_correlation_min"]),
        },
    }


def run_experiment(
    trials: Sequence[Trial],
    *,
    model: RobotModel | None = None,
    solve: PlannerFunction | None = None,
    max_speed_mps: float | None = None,
    envelope: Envelope | None = None,
    mapping: SpeedMapping | None = None,
    config: ClientConfig | None = None,
    planner_latency_s: float | None = None,
    skipped: Sequence[str] = (),
    progress: Callable[[int, int, TrialResult], None] | None = None,
) -> Experiment:
    """Run every trial in both modes and summarize.

    Args:
        trials: The operator inputs.
        model: The robot (default: the agile arm).
        solve: The planner function (default: ``throwopt.planner.Planner`` in-process,
            :func:`throwopt.cli.simulate.planner_for_latency`).
        max_speed_mps: Reachable speed used as a constant envelope when ``envelope`` is None;
            ``None`` (default) uses the planner's shipped envelope table (7 m/s without one).
        envelope: Reachable speed per direction [m/s].
        mapping: Speed mapping.
        config: Client settings.
        planner_latency_s: Count this planning latency instead of the measured one [s].
        skipped: Messages about trial sources that were skipped (kept in the result).
        progress: Called after each trial with (index, count, result).

    Raises:
        EvaluationError: no trials.
    """
    if not trials:
        raise EvaluationError("the experiment needs at least one trial")
    model = model if model is not None else load_model()
    if solve is None:
        from throwopt.cli.simulate import planner_for_latency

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
