"""The client's own check of a plan before it runs.

The teleop client does not trust the planner, nor whoever answers its plan queries: every plan is
verified against the client's own copy of the limits (its :class:`~throwopt.robot.model.RobotModel`
and the AK80 codec tables) and against the request it sent, and everything the check can
recompute is recomputed, before a single frame reaches the motors. A plan that fails is rejected
with the reason and the kind of failure (:attr:`PlanCheck.kind`, counted per kind in
:class:`~throwopt.teleop.counters.ClientCounters`), and the arm stays manual. The check is a pure
function: :func:`check_plan` ``(plan, model, ...) -> PlanCheck``.

What is checked, in order (the first failure is the reason; its kind in brackets):

1. the status is usable and there are frames and 1 ms samples [malformed];
2. shapes: ``t_s`` (N,), ``q/dq/ddq/tau`` (N, n), frames (K, n) with gains (n,), the frame
   period equal to the control period and ``t_s[k] = k * period`` [malformed];
3. every number is finite [malformed];
4. joint position limits, on the samples and on the frames' setpoints [limits];
5. joint velocity limits, on the samples and on the frames' velocity setpoints [limits];
6. torque: ``pinocchio.rnea`` recomputed on the 1 ms samples, with the ball's mass before the
   release (:meth:`RobotModel.loaded_model`) and without it after, within the torque limits (and
   the plan's own ``tau_nm`` too) [limits];
7. frames within the AK80 codec ranges of each joint's motor (p, v, t, kp, kd) [limits], the
   position setpoints as the motor gets them, ``direction * q + zero_offset``
   (:mod:`throwopt.motors.mounting`): a setpoint inside the joint's range that a motor mounted
   off zero would get outside its codec's range (where the codec clamps it, a jump) is refused
   [motor_range]; the samples lie on a uniform time grid and integrate their own velocities and accelerations,
   step by step (``sample_*_tolerance``) [samples]: the torque of step 6 is recomputed from
   those accelerations, so they must be the motion's;
8. the frames' gains within the client's band (``PlanCheckConfig.max_kp_nm_rad``,
   ``max_kd_nm_s_rad``: by default no stiffer than the client's own manual gains) [gains];
9. the plan answers the request the client sent (when given to :meth:`PlanChecker.check`:
   the plan's echo of it has the same target, start and release frame; the deadline and the
   warm start may differ), its start state (samples at t = 0) matches that request's start
   within tolerance, and it releases at the requested frame (a re-plan's ``release_frames``)
   [request];
10. per tick, the setpoints step no further than the velocity limit allows in one period, the
    first frame's from the requested start: a plan whose frames begin away from where the arm
    is would make the hand-over jump [limits];
11. the ball's velocity at the release, recomputed by forward kinematics on the plan's own
    sample at the release instant (the first sample without the ball), matches the request's
    target: speed within ``release_speed_tolerance`` (relative), direction within
    ``release_direction_tolerance_deg`` [target]. The plan's echo and its ``release`` record are
    not used: a plan solved for another direction with a forged echo fails here;
12. the frames reproduce the samples: at each frame's midpoint sample (the last frame, held at
    the end, at the last sample) the setpoints p*, v* are within ``setpoint_tolerance_rad``
    (default: half a period at the velocity limit) and ``setpoint_velocity_tolerance`` (a share
    of the velocity limit) of the sample, and the torque the firmware law applies,
    ``kp (p* - q) + kd (v* - dq) + tau_ff``, matches on average over the frame (Simpson's rule
    on its start, middle and end samples) ``pinocchio.rnea`` on the samples, within
    ``feedforward_tolerance`` (a share of the torque limit) [frames].

The cost on the 10 ms path is one RNEA per 1 ms sample (step 6) plus one per frame (step 12) and
one forward kinematics (step 11): :func:`~throwopt.teleop.plancheckcost.measure_check_cost`
measures it on genuine plans (the figure is in ``docs/services.md``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from throwopt.errors import ConfigError
from throwopt.motors.ak80 import ParameterTable, parameter_table
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.motorrange import check_motor_positions
from throwopt.teleop.recompute import (
    REJECTION_KINDS,
    PlanDynamics,
    _Reject,
    check_ball_leaves,
    check_frames_reproduce_samples,
    check_gains,
    check_release_target,
    check_sample_integration,
)

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["REJECTION_KINDS", "PlanCheck", "PlanCheckConfig", "PlanChecker", "check_plan"]


@dataclass(frozen=True, slots=True)
class PlanCheckConfig:
    """Tolerances of the plan check.

    Attributes:
        period_s: The client's control period [s]; frames must use it.
        position_tolerance_rad: Allowed excess over a joint position limit [rad].
        velocity_tolerance_rad_s: Allowed excess over a velocity limit [rad/s].
        torque_tolerance_nm: Allowed excess of the recomputed torque over its limit [N m]
            (rnea on sampled accelerations is exact up to rounding when the samples come from
            forward dynamics).
        start_position_tolerance_rad: Allowed |q(0) - requested start| [rad].
        start_velocity_tolerance_rad_s: Allowed |dq(0) - requested start| [rad/s].
        step_margin: Share of ``max_dq * period`` one frame-to-frame step may use.
        rim_depth_m: How far the ball must get off the pocket, along its normal, to be out of the
            head [m] (the simulated head's 30 mm): from the release on, the ball flying free must
            reach it before the pocket catches it again (``None``: not checked, for a planner
            double without a head).
        sample_velocity_tolerance_rad_s: How far the mean velocity of a step between two 1 ms
            samples, ``(q[k+1] - q[k]) / dt``, may lie outside the range of ``dq[k]`` and
            ``dq[k+1]`` [rad/s] (every integrator keeps it inside: the planner's exact
            quadratics at the midpoint; on the shipped planner's plans through the wire the
            largest miss is 2e-4).
        sample_acceleration_tolerance_rad_s2: The same for ``(dq[k+1] - dq[k]) / dt`` and the
            range of ``ddq[k]`` and ``ddq[k+1]`` [rad/s^2] (largest miss 2e-3). Together they
            keep a plan from hiding, behind forged accelerations, the torque its motion needs.
        firmware: AK80 firmware whose codec table bounds the frames.
        max_kp_nm_rad, max_kd_nm_s_rad: The stiffest gains a plan's frames may carry, per joint
            or one for all [N m/rad], [N m s/rad] (default: one for all, the stiffest of the
            client's manual gains, :class:`~throwopt.teleop.config.ClientConfig`, the shoulder's
            60 and 2; the shipped planner's frames carry less). The codec allows 500 and 5:
            frames that stiff turn any setpoint error into peak torque.
        release_speed_tolerance: Allowed |speed at the release - target| / target, the speed
            recomputed from the plan's own samples (the planner meets its target as a
            constraint, to 1e-4 relative on the shipped planner).
        release_direction_tolerance_deg: Allowed angle between the recomputed ball velocity at
            the release and the target direction [deg]. ``None`` (either): not checked, for
            a planner that does not aim (a test double); a rogue peer's plan for another
            direction then runs.
        setpoint_tolerance_rad: Allowed |p* - q| at a frame's midpoint sample [rad], per joint
            or one for all (default ``None``: half a period at the joint's velocity limit, the
            furthest a setpoint on the path can be from the frame's midpoint state).
        setpoint_velocity_tolerance: Allowed |v* - dq| at a frame's midpoint sample, a share of
            the joint's velocity limit.
        feedforward_tolerance: Allowed |mean over a frame of kp (p* - q) + kd (v* - dq) +
            tau_ff - rnea| on the frame's samples, a share of the joint's torque limit (the
            shipped planner's frames: at most 0.6 % on 260 plans and re-plans; a feed-forward
            saturated at the codec's range misses by tens of percent).
    """

    period_s: float = 0.01
    position_tolerance_rad: float = 1e-6
    velocity_tolerance_rad_s: float = 1e-6
    torque_tolerance_nm: float = 1e-3
    start_position_tolerance_rad: float = 1e-3
    start_velocity_tolerance_rad_s: float = 1e-2
    step_margin: float = 1.0
    rim_depth_m: float | None = 0.030
    sample_velocity_tolerance_rad_s: float = 0.02
    sample_acceleration_tolerance_rad_s2: float = 2.0
    firmware: str = "V1.0.8"
    max_kp_nm_rad: float | tuple[float, ...] = 60.0
    max_kd_nm_s_rad: float | tuple[float, ...] = 2.0
    release_speed_tolerance: float | None = 0.02
    release_direction_tolerance_deg: float | None = 2.0
    setpoint_tolerance_rad: float | tuple[float, ...] | None = None
    setpoint_velocity_tolerance: float = 0.1
    feedforward_tolerance: float = 0.03

    def __post_init__(self) -> None:
        for name in (
            "max_kp_nm_rad",
            "max_kd_nm_s_rad",
            "setpoint_tolerance_rad",
            "release_speed_tolerance",
            "release_direction_tolerance_deg",
        ):
            value = getattr(self, name)
            values = () if value is None else np.atleast_1d(np.asarray(value, dtype=float))
            if any(not (math.isfinite(v) and v >= 0.0) for v in values):
                raise ConfigError(f"{name}={value} must be finite numbers >= 0")
        for name in (
            "setpoint_velocity_tolerance",
            "feedforward_tolerance",
            "period_s",
            "position_tolerance_rad",
            "velocity_tolerance_rad_s",
            "torque_tolerance_nm",
            "start_position_tolerance_rad",
            "start_velocity_tolerance_rad_s",
            "step_margin",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"{name}={value} must be a finite number >= 0")
        if self.period_s <= 0.0:
            raise ConfigError(f"period_s={self.period_s} must be > 0 s")


@dataclass(frozen=True, slots=True)
class PlanCheck:
    """The verdict on one plan.

    Attributes:
        is_ok: Whether the plan may run.
        reason: Why not (empty when ``is_ok``): quantity, index, joint, value, bound and unit.
        kind: What failed (empty when ``is_ok``): one of :data:`REJECTION_KINDS`.
        max_torque_ratio: Largest |recomputed tau| / limit over joints and samples (nan when
            not computed).
        max_step_ratio: Largest frame step / (max_dq * period) (nan when not computed).
        max_tau_mismatch_nm: Largest |rnea - plan.tau_nm| [N m] (informative; nan when not
            computed).
    """

    is_ok: bool
    reason: str = ""
    kind: str = ""
    max_torque_ratio: float = float("nan")
    max_step_ratio: float = float("nan")
    max_tau_mismatch_nm: float = float("nan")
    details: dict[str, float] = field(default_factory=dict)


def _first_excess(
    values: np.ndarray, bound: np.ndarray, tolerance: float
) -> tuple[int, int] | None:
    """(row, joint) of the first |value| > bound + tolerance, or None."""
    over = np.abs(values) > bound[np.newaxis, :] + tolerance
    if not over.any():
        return None
    row, joint = np.argwhere(over)[0]
    return int(row), int(joint)


class PlanChecker:
    """Checks plans against one model; builds the loaded/unloaded models and codec tables once.

    Args:
        model: The client's robot model (its limits are the ones enforced).
        config: Tolerances.
        tables: Codec table per joint (default: ``parameter_table(actuator, firmware)``, the
            firmware ``model.arm.firmware`` names, else ``config.firmware``).
        counters: Where each rejection is counted by kind (``rejected_<kind>``), if anywhere;
            the client sets its own.
    """

    def __init__(
        self,
        model: RobotModel,
        config: PlanCheckConfig | None = None,
        *,
        tables: tuple[ParameterTable, ...] | None = None,
        counters: ClientCounters | None = None,
    ) -> None:
        self.model = model
        self.config = config if config is not None else PlanCheckConfig()
        self.counters = counters
        n = model.nv
        cfg = self.config
        self._max_kp = _per_joint(cfg.max_kp_nm_rad, n, "max_kp_nm_rad")
        self._max_kd = _per_joint(cfg.max_kd_nm_s_rad, n, "max_kd_nm_s_rad")
        half_period = 0.5 * cfg.period_s * model.max_dq_rad_s
        self._setpoint_tol = (
            half_period
            if cfg.setpoint_tolerance_rad is None
            else _per_joint(cfg.setpoint_tolerance_rad, n, "setpoint_tolerance_rad")
        )
        self._dynamics = PlanDynamics(model)
        self._unloaded, self._unloaded_data = self._dynamics.unloaded, self._dynamics.unloaded_data
        self._loaded, self._loaded_data = self._dynamics.loaded, self._dynamics.loaded_data
        if tables is None:  # the robot file's firmware per joint, where it says
            firmware = model.arm.firmware or (self.config.firmware,) * model.nv
            tables = tuple(
                parameter_table(actuator or "AK80-9", fw)
                for actuator, fw in zip(model.actuators, firmware, strict=True)
            )
        if len(tables) != model.nv:
            raise ConfigError(f"{len(tables)} codec tables for {model.nv} joints")
        self.tables = tables

    def check(self, plan: Plan, request: PlanRequest | None = None) -> PlanCheck:
        """The verdict on ``plan`` (never raises for a bad plan: a bad plan is a verdict).

        Args:
            plan: The plan as it arrived.
            request: The request the client sent for it (``None``: the plan's own echo of its
                request is trusted). A plan whose echo differs from it in the target or the
                start answers another request (a planner service's bug, a reply crossed with
                another query's) and is rejected.
        """
        details: dict[str, float] = {}
        try:
            self._check(plan, details, request)
        except _Reject as reject:
            logger.warning("plan rejected (%s): %s", reject.kind, reject.reason)
            if self.counters is not None:
                name = f"rejected_{reject.kind}"
                setattr(self.counters, name, getattr(self.counters, name) + 1)
            return PlanCheck(
                is_ok=False,
                reason=reject.reason,
                kind=reject.kind,
                max_torque_ratio=details.get("max_torque_ratio", float("nan")),
                max_step_ratio=details.get("max_step_ratio", float("nan")),
                max_tau_mismatch_nm=details.get("max_tau_mismatch_nm", float("nan")),
                details=details,
            )
        return PlanCheck(
            is_ok=True,
            max_torque_ratio=details["max_torque_ratio"],
            max_step_ratio=details["max_step_ratio"],
            max_tau_mismatch_nm=details["max_tau_mismatch_nm"],
            details=details,
        )

    # ------------------------------------------------------------------ the checks
    def _check(self, plan: Plan, details: dict[str, float], sent: PlanRequest | None) -> None:
        model, cfg = self.model, self.config
        n = model.nv
        names = model.joint_names
        if not plan.status.is_usable:
            raise _Reject(f"status is {plan.status.value}: {plan.message}")
        frames = plan.frames
        if frames is None:
            raise _Reject("the plan has no frames")
        if plan.release is None:
            raise _Reject("the plan has no release")
        samples = plan.t_s.size
        if samples < 2:
            raise _Reject(f"the plan has {samples} samples; at least 2 are needed")
        for name in ("q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm"):
            shape = getattr(plan, name).shape
            if shape != (samples, n):
                raise _Reject(f"plan.{name} has shape {shape}, expected ({samples}, {n})")
        count = frames.count
        if count < 1:
            raise _Reject("the plan has no frame rows")
        for name in ("q_rad", "dq_rad_s", "tau_ff_nm"):
            shape = getattr(frames, name).shape
            if shape != (count, n):
                raise _Reject(f"frames.{name} has shape {shape}, expected ({count}, {n})")
        for name in ("kp_nm_rad", "kd_nm_s_rad"):
            shape = getattr(frames, name).shape
            if shape != (n,):
                raise _Reject(f"frames.{name} has shape {shape}, expected ({n},)")
        if not (0 <= frames.release_index <= count):
            raise _Reject(f"frames.release_index={frames.release_index} is outside [0, {count}]")
        # finite
        arrays = {
            "plan.t_s": plan.t_s,
            "plan.q_rad": plan.q_rad,
            "plan.dq_rad_s": plan.dq_rad_s,
            "plan.ddq_rad_s2": plan.ddq_rad_s2,
            "plan.tau_nm": plan.tau_nm,
            "frames.t_s": frames.t_s,
            "frames.q_rad": frames.q_rad,
            "frames.dq_rad_s": frames.dq_rad_s,
            "frames.tau_ff_nm": frames.tau_ff_nm,
            "frames.kp_nm_rad": frames.kp_nm_rad,
            "frames.kd_nm_s_rad": frames.kd_nm_s_rad,
        }
        for label, values in arrays.items():
            bad = np.argwhere(~np.isfinite(values))
            if bad.size:
                index = tuple(int(i) for i in bad[0])
                raise _Reject(
                    f"{label}{list(index)} is {values[index]}: every entry must be finite"
                )
        if not math.isfinite(plan.release.t_s):
            raise _Reject(f"release.t_s is {plan.release.t_s}")
        # timing
        if abs(frames.period_s - cfg.period_s) > 1e-9:
            raise _Reject(
                f"frames.period_s={frames.period_s} s is not the control period {cfg.period_s} s"
            )
        expected = np.arange(count) * frames.period_s
        if np.max(np.abs(frames.t_s - expected)) > 1e-9:
            k = int(np.argmax(np.abs(frames.t_s - expected)))
            raise _Reject(f"frames.t_s[{k}]={frames.t_s[k]} s is not {k} * {frames.period_s} s")
        if abs(plan.t_s[0]) > 1e-9 or np.any(np.diff(plan.t_s) <= 0.0):
            raise _Reject("plan.t_s must start at 0 s and increase strictly")
        # joint limits
        low, high = model.min_q_rad, model.max_q_rad
        for label, q in (("plan.q_rad", plan.q_rad), ("frames.q_rad", frames.q_rad)):
            below = q < low[np.newaxis, :] - cfg.position_tolerance_rad
            above = q > high[np.newaxis, :] + cfg.position_tolerance_rad
            if below.any() or above.any():
                row, j = (np.argwhere(below | above)[0]).tolist()
                raise _Reject(
                    f"{label}[{row}, {j}] ({names[j]}) = {q[row, j]:.4f} rad is outside "
                    f"[{low[j]:.4f}, {high[j]:.4f}] rad",
                    "limits",
                )
        # velocity limits
        for label, dq in (("plan.dq_rad_s", plan.dq_rad_s), ("frames.dq_rad_s", frames.dq_rad_s)):
            hit = _first_excess(dq, model.max_dq_rad_s, cfg.velocity_tolerance_rad_s)
            if hit is not None:
                row, j = hit
                raise _Reject(
                    f"{label}[{row}, {j}] ({names[j]}) = {dq[row, j]:.3f} rad/s exceeds the limit "
                    f"{model.max_dq_rad_s[j]:.2f} rad/s",
                    "limits",
                )
        # torque: recomputed with rnea on the samples (the ball is carried until the release)
        tau = self.recompute_torque(plan)
        ratio = np.abs(tau) / model.max_tau_nm[np.newaxis, :]
        details["max_torque_ratio"] = float(ratio.max())
        details["max_tau_mismatch_nm"] = float(np.max(np.abs(tau - plan.tau_nm)))
        for label, values in (("recomputed torque", tau), ("plan.tau_nm", plan.tau_nm)):
            hit = _first_excess(values, model.max_tau_nm, cfg.torque_tolerance_nm)
            if hit is not None:
                row, j = hit
                raise _Reject(
                    f"{label} at t={plan.t_s[row]:.3f} s ({names[j]}) = {values[row, j]:.3f} N m "
                    f"exceeds the limit {model.max_tau_nm[j]:.2f} N m",
                    "limits",
                )
        # codec ranges
        for j, table in enumerate(self.tables):
            checks = (
                ("p", frames.q_rad[:, j], -table.max_p_rad, table.max_p_rad, "rad"),
                ("v", frames.dq_rad_s[:, j], -table.max_v_rad_s, table.max_v_rad_s, "rad/s"),
                ("t", frames.tau_ff_nm[:, j], -table.max_t_nm, table.max_t_nm, "N m"),
                ("kp", frames.kp_nm_rad[j : j + 1], 0.0, table.max_kp, "N m/rad"),
                ("kd", frames.kd_nm_s_rad[j : j + 1], 0.0, table.max_kd, "N m s/rad"),
            )
            for field_name, values, lo, hi, unit in checks:
                outside = np.flatnonzero((values < lo) | (values > hi))
                if outside.size:
                    k = int(outside[0])
                    raise _Reject(
                        f"frame {k} {field_name} of {names[j]} = {values[k]:.4f} {unit} is outside "
                        f"the {table.name} codec range [{lo}, {hi}] {unit}",
                        "limits",
                    )
        check_motor_positions(frames.q_rad, model, self.tables)
        # the samples integrate their own velocities and accelerations (after the limits, whose
        # reasons say more of a plan that breaks one; before anything trusts the accelerations
        # further)
        check_sample_integration(
            plan,
            details,
            self.model.joint_names,
            velocity_tolerance=cfg.sample_velocity_tolerance_rad_s,
            acceleration_tolerance=cfg.sample_acceleration_tolerance_rad_s2,
            max_step_s=cfg.period_s,
        )
        check_gains(frames.kp_nm_rad, frames.kd_nm_s_rad, self._max_kp, self._max_kd, names)
        # the request it answers, and its start state
        if sent is not None:
            _check_echo(plan.request, sent)
        request = sent if sent is not None else plan.request
        if (
            request is not None
            and request.release_frames is not None
            and frames.release_index != request.release_frames
        ):
            raise _Reject(
                f"the plan releases at frame {frames.release_index}; the request asked for "
                f"frame {request.release_frames}",
                "request",
            )
        for name, row, tolerance, unit in (
            ("start_q_rad", plan.q_rad[0], cfg.start_position_tolerance_rad, "rad"),
            ("start_dq_rad_s", plan.dq_rad_s[0], cfg.start_velocity_tolerance_rad_s, "rad/s"),
        ):
            if request is not None:
                _check_start(row, getattr(request, name), tolerance, names, name, unit, details)
        # per-tick steps of the setpoints, the first from where the arm starts
        step_limit = cfg.step_margin * model.max_dq_rad_s * frames.period_s
        setpoints = frames.q_rad
        if request is not None and request.start_q_rad is not None:
            setpoints = np.vstack([np.asarray(request.start_q_rad, dtype=float), setpoints])
        if len(setpoints) >= 2:
            steps = np.abs(np.diff(setpoints, axis=0))
            details["max_step_ratio"] = float(np.max(steps / step_limit[np.newaxis, :]))
            hit = _first_excess(steps, step_limit, 1e-12)
            if hit is not None:
                row, j = hit
                offset = len(setpoints) - count  # 1 with the start in front
                where = (
                    "from the requested start to frame 0"
                    if row < offset
                    else f"frames step {row - offset}->{row - offset + 1}"
                )
                raise _Reject(
                    f"{where} of {names[j]} is {steps[row, j]:.4f} rad, more "
                    f"than {step_limit[j]:.4f} rad (the velocity limit "
                    f"{model.max_dq_rad_s[j]:.2f} rad/s over {frames.period_s} s)",
                    "limits",
                )
        else:
            details["max_step_ratio"] = 0.0
        # what the plan's own samples say: where the ball goes, and what the frames do
        if request is not None:
            check_release_target(
                self._dynamics,
                plan,
                request,
                cfg.release_speed_tolerance,
                cfg.release_direction_tolerance_deg,
                details,
            )
        if cfg.rim_depth_m is not None:
            check_ball_leaves(self.model, plan, cfg.rim_depth_m, details)
        check_frames_reproduce_samples(
            self._dynamics,
            plan,
            tau,
            self._setpoint_tol,
            cfg.setpoint_velocity_tolerance,
            cfg.feedforward_tolerance,
            details,
        )

    def recompute_torque(self, plan: Plan) -> np.ndarray:
        """Inverse dynamics on the plan's 1 ms samples [N m], shape (N, n).

        Samples before ``plan.release.t_s`` use the arm with the ball; from the release on,
        the arm alone.
        """
        carried = plan.ball_carried() if plan.release is not None else np.ones(plan.t_s.size, bool)
        tau = np.empty_like(plan.q_rad)
        for k in range(plan.t_s.size):
            if carried[k]:
                model, data = self._loaded, self._loaded_data
            else:
                model, data = self._unloaded, self._unloaded_data
            tau[k] = pin.rnea(model, data, plan.q_rad[k], plan.dq_rad_s[k], plan.ddq_rad_s2[k])
        return tau


def _check_start(
    planned: np.ndarray,
    requested: tuple[float, ...] | None,
    tolerance: float,
    names: Sequence[str],
    field: str,
    unit: str,
    details: dict[str, float],
) -> None:
    """The plan's first sample ``planned`` within ``tolerance`` [``unit``] of the request's
    ``field`` (``requested``; ``None``: none asked); the largest error into ``details``."""
    if requested is None:
        return
    start = np.asarray(requested, dtype=float)
    if start.shape != planned.shape:
        raise _Reject(
            f"request.{field} has {start.size} entries, expected {planned.size}", "request"
        )
    error = np.abs(planned - start)
    j = int(np.argmax(error))
    details[f"{field}_error"] = float(error[j])
    if error[j] > tolerance:
        raise _Reject(
            f"{field.replace('_', ' ', 1)}[{j}] ({names[j]}) = {planned[j]:.4f} {unit} differs "
            f"from the requested {start[j]:.4f} {unit} by more than {tolerance} {unit}",
            "request",
        )


def _check_echo(echo: PlanRequest | None, sent: PlanRequest) -> None:
    """Raise :class:`_Reject` unless ``echo`` is ``sent`` (the deadline aside: a planner
    service may fill in the budget it gave the solver)."""
    if echo is None:
        raise _Reject("the plan does not say which request it answers", "request")
    for name in ("azimuth_deg", "elevation_deg", "speed_mps", "agility", "release_frames"):
        if getattr(echo, name) != getattr(sent, name):
            raise _Reject(
                f"the plan answers another request: its {name} is {getattr(echo, name)!r}, "
                f"the request sent had {getattr(sent, name)!r}",
                "request",
            )
    for name in ("start_q_rad", "start_dq_rad_s"):
        a, b = getattr(echo, name), getattr(sent, name)
        if (a is None) != (b is None) or (
            a is not None and not np.array_equal(np.asarray(a, float), np.asarray(b, float))
        ):
            raise _Reject(
                f"the plan answers another request: its {name} is {a!r}, the request sent had {b!r}",
                "request",
            )


def _per_joint(value: float | tuple[float, ...], n: int, name: str) -> np.ndarray:
    """One value for every joint, or one per joint; any other count is refused."""
    values = np.asarray(value, dtype=float).reshape(-1)
    if values.size not in (1, n):
        raise ConfigError(f"PlanCheckConfig.{name} has {values.size} values: give 1 or {n}")
    return np.resize(values, n)


def check_plan(
    plan: Plan,
    model: RobotModel,
    config: PlanCheckConfig | None = None,
    request: PlanRequest | None = None,
) -> PlanCheck:
    """Check ``plan`` against ``model``'s limits (see the module docstring); ``request``: the
    request sent for it, if known."""
    return PlanChecker(model, config).check(plan, request)
