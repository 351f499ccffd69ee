"""One throw as the study measured it, and where it should have gone.

A throw is one mode's run of a trial (:class:`ThrowOutcome`, read from the lock-step simulator's
payload). It is compared with where the accepted plan aimed (:func:`plan_aim`: the plan's release
state flown ideally and measured from where the simulated ball is measured) and with the target on
the floor (:func:`target_point`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from throwopt.operator.handpeak import HandMotion
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel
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

__all__ = ["ThrowOutcome", "angle_difference_deg", "plan_aim", "target_point"]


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
            face up enough while the ball waited, see ``throwopt.sim.lockstep.LOAD_POCKET_UP``).
        pocket_up_max: The most the pocket faced up while the ball waited (the normal's upward
            component; NaN when the run ended before the ball could go in).
        replan_outcome: What became of the throw's re-plan to the hand's measured peak
            (``ClientConfig.replan``: ``accepted``, ``late``...), ``""`` without one.
        replan_change_pct: The re-plan's robot speed against the running plan's [%] (NaN
            without one).
        q_measured_rad, q_auto_rad: Per tick, every joint: measured and the automatic input of
            the blend (the plan's setpoint while one runs) [rad], (K, n).
        phase: Per tick, the blend's phase (``manual``, ``auto``, ``handback``).
        ball_t_s, ball_position_m: The ball's filmed flight: times [s] and positions (base
            frame) [m], (M,) and (M, 3).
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
    q_measured_rad: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    q_auto_rad: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    phase: tuple[str, ...] = field(default=(), repr=False)
    ball_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    ball_position_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)

    @property
    def is_ball_loaded(self) -> bool:
        """Whether the ball went into the head at all."""
        return math.isfinite(self.ball_loaded_t_s)

    @classmethod
    def from_payload(cls, payload: dict[str, Any], run_time_s: float) -> ThrowOutcome:
        """The throw of one lock-step run, from :func:`throwopt.sim.lockstep.simulate`'s payload;
        ``run_time_s`` is the run's wall time [s]."""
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
        return cls(
            mode=payload["mode"],
            is_thrown=is_thrown,
            azimuth_deg=float(measured["azimuth_deg"]) if is_thrown else math.nan,
            speed_mps=float(measured["speed_mps"]) if is_thrown else math.nan,
            launch_speed_mps=float(measured["launch_speed_mps"]) if is_thrown else math.nan,
            launch_elevation_deg=float(measured["launch_elevation_deg"]) if is_thrown else math.nan,
            landing_position_m=np.array(measured["landing_position_m"], float)
            if is_thrown
            else nan3,
            release_t_s=float(ball["release_t_s"])
            if ball.get("release_t_s") is not None
            else math.nan,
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
            q_measured_rad=q_measured,
            q_auto_rad=np.array(commands["q_auto_rad"], dtype=float),
            phase=tuple(str(p) for p in commands["phase"]),
            ball_t_s=np.array(ball["samples"]["t_s"], dtype=float),
            ball_position_m=samples,
        )


def angle_difference_deg(a_deg: float, b_deg: float) -> float:
    """``a - b`` wrapped to (-180, 180] [deg] (NaN if either is NaN)."""
    if not (math.isfinite(a_deg) and math.isfinite(b_deg)):
        return math.nan
    d = (a_deg - b_deg + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d


def _finite_or_nan(value: object) -> float:
    return float(value) if isinstance(value, int | float) and math.isfinite(value) else math.nan


def plan_aim(
    plan: Plan, model: RobotModel, floor_z_m: float, *, rim_depth_m: float | None = None
) -> ThrowMeasurement:
    """Where ``plan`` aims, measured as the simulated ball is: the ideal flight from the plan's
    release (gravity and drag), filmed from where the ball is out of the head -- its offset from
    the pocket point along the pocket normal reaches ``rim_depth_m`` (default: the simulator's
    :class:`~throwopt.sim.head.PocketContact`), the pocket moving as the plan's samples brake it
    -- to the floor, at the cameras' 140 Hz.

    Raises:
        MeasurementError: the plan has no release, or its flight cannot be measured.
    """
    from throwopt.sim.head import PocketContact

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


def target_point(
    plan: Plan | None,
    hand: HandMotion,
    elevation_deg: float,
    speed_mps: float,
    floor_z_m: float,
) -> np.ndarray:
    """The target on the floor [m], base frame: where a ball launched from ``plan``'s release
    point, in the hand's direction at ``elevation_deg`` [deg] and ``speed_mps`` [m/s], reaches
    the floor at ``floor_z_m`` [m] (all NaN without a plan's release, a hand direction or a
    measurable flight).
    """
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
