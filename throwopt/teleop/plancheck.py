"""The client's own check of a plan before it runs.

The teleop client does not trust the planner: every plan is verified against the client's own
copy of the limits (its :class:`~throwopt.robot.model.RobotModel` and the AK80 codec tables)
before a single frame reaches the motors. A plan that fails is rejected with the reason and the
arm stays manual. The check is a pure function:
:func:`check_plan` ``(plan, model, ...) -> PlanCheck``.

What is checked, in order (the first failure is the reason):

1. the status is usable and there are frames and 1 ms samples;
2. shapes: ``t_s`` (N,), ``q/dq/ddq/tau`` (N, n), frames (K, n) with gains (n,), the frame
   period equal to the control period and ``t_s[k] = k * period``;
3. every number is finite;
4. joint position limits, on the samples and on the frames' setpoints;
5. joint velocity limits, on the samples and on the frames' velocity setpoints;
6. torque: ``pinocchio.rnea`` recomputed on the 1 ms samples, with the ball's mass before the
   release (:meth:`RobotModel.loaded_model`) and without it after, within the torque limits (and
   the plan's own ``tau_nm`` too);
7. frames within the AK80 codec ranges of each joint's motor (p, v, t, kp, kd);
8. the plan answers the request the client sent (when given to :meth:`PlanChecker.check`:
   the plan's echo of it has the same target, start and release frame; the deadline and the
   warm start may differ), its start state (samples at t = 0) matches that request's start
   within tolerance, and it releases at the requested frame (a re-plan's ``release_frames``);
9. per tick, the setpoints step no further than the velocity limit allows in one period, the
   first frame's from the requested start: a plan whose frames begin away from where the arm
   is would make the hand-over jump.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from throwopt.errors import ConfigError
from throwopt.motors.ak80 import ParameterTable, parameter_table
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["PlanCheck", "PlanCheckConfig", "PlanChecker", "check_plan"]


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
        firmware: AK80 firmware whose codec table bounds the frames.
    """

    period_s: float = 0.01
    position_tolerance_rad: float = 1e-6
    velocity_tolerance_rad_s: float = 1e-6
    torque_tolerance_nm: float = 1e-3
    start_position_tolerance_rad: float = 1e-3
    start_velocity_tolerance_rad_s: float = 1e-2
    step_margin: float = 1.0
    firmware: str = "V1.0.8"

    def __post_init__(self) -> None:
        for name in (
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
        max_torque_ratio: Largest |recomputed tau| / limit over joints and samples (nan when
            not computed).
        max_step_ratio: Largest frame step / (max_dq * period) (nan when not computed).
        max_tau_mismatch_nm: Largest |rnea - plan.tau_nm| [N m] (informative; nan when not
            computed).
    """

    is_ok: bool
    reason: str = ""
    max_torque_ratio: float = float("nan")
    max_step_ratio: float = float("nan")
    max_tau_mismatch_nm: float = float("nan")
    details: dict[str, float] = field(default_factory=dict)


class _Reject(Exception):  # noqa: N818 (internal control flow, never escapes)
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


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
        tables: Codec table per joint (default: ``parameter_table(actuator, config.firmware)``).
    """

    def __init__(
        self,
        model: RobotModel,
        config: PlanCheckConfig | None = None,
        *,
        tables: tuple[ParameterTable, ...] | None = None,
    ) -> None:
        self.model = model
        self.config = config if config is not None else PlanCheckConfig()
        self._unloaded = model.pin_model
        self._unloaded_data = self._unloaded.createData()
        self._loaded = model.loaded_model()
        self._loaded_data = self._loaded.createData()
        if tables is None:
            tables = tuple(
                parameter_table(actuator or "AK80-9", self.config.firmware)
                for actuator in model.actuators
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
            logger.warning("plan rejected: %s", reject.reason)
            return PlanCheck(
                is_ok=False,
                reason=reject.reason,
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
                    f"[{low[j]:.4f}, {high[j]:.4f}] rad"
                )
        # velocity limits
        for label, dq in (("plan.dq_rad_s", plan.dq_rad_s), ("frames.dq_rad_s", frames.dq_rad_s)):
            hit = _first_excess(dq, model.max_dq_rad_s, cfg.velocity_tolerance_rad_s)
            if hit is not None:
                row, j = hit
                raise _Reject(
                    f"{label}[{row}, {j}] ({names[j]}) = {dq[row, j]:.3f} rad/s exceeds the limit "
                    f"{model.max_dq_rad_s[j]:.2f} rad/s"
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
                    f"exceeds the limit {model.max_tau_nm[j]:.2f} N m"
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
                        f"the {table.name} codec range [{lo}, {hi}] {unit}"
                    )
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
                f"frame {request.release_frames}"
            )
        if request is not None and request.start_q_rad is not None:
            start = np.asarray(request.start_q_rad, dtype=float)
            if start.shape != (n,):
                raise _Reject(f"request.start_q_rad has {start.size} entries, expected {n}")
            error = np.abs(plan.q_rad[0] - start)
            j = int(np.argmax(error))
            details["start_position_error_rad"] = float(error[j])
            if error[j] > cfg.start_position_tolerance_rad:
                raise _Reject(
                    f"start q_rad[{j}] ({names[j]}) = {plan.q_rad[0, j]:.4f} rad differs from the "
                    f"requested {start[j]:.4f} rad by more than "
                    f"{cfg.start_position_tolerance_rad} rad"
                )
        if request is not None and request.start_dq_rad_s is not None:
            start_dq = np.asarray(request.start_dq_rad_s, dtype=float)
            if start_dq.shape != (n,):
                raise _Reject(f"request.start_dq_rad_s has {start_dq.size} entries, expected {n}")
            error = np.abs(plan.dq_rad_s[0] - start_dq)
            j = int(np.argmax(error))
            details["start_velocity_error_rad_s"] = float(error[j])
            if error[j] > cfg.start_velocity_tolerance_rad_s:
                raise _Reject(
                    f"start dq_rad_s[{j}] ({names[j]}) = {plan.dq_rad_s[0, j]:.4f} rad/s differs "
                    f"from the requested {start_dq[j]:.4f} rad/s by more than "
                    f"{cfg.start_velocity_tolerance_rad_s} rad/s"
                )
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
                    f"{model.max_dq_rad_s[j]:.2f} rad/s over {frames.period_s} s)"
                )
        else:
            details["max_step_ratio"] = 0.0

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


def _check_echo(echo: PlanRequest | None, sent: PlanRequest) -> None:
    """Raise :class:`_Reject` unless ``echo`` is ``sent`` (the deadline aside: a planner
    service may fill in the budget it gave the solver)."""
    if echo is None:
        raise _Reject("the plan does not say which request it answers")
    for name in ("azimuth_deg", "elevation_deg", "speed_mps", "agility", "release_frames"):
        if getattr(echo, name) != getattr(sent, name):
            raise _Reject(
                f"the plan answers another request: its {name} is {getattr(echo, name)!r}, "
                f"the request sent had {getattr(sent, name)!r}"
            )
    for name in ("start_q_rad", "start_dq_rad_s"):
        a, b = getattr(echo, name), getattr(sent, name)
        if (a is None) != (b is None) or (
            a is not None and not np.array_equal(np.asarray(a, float), np.asarray(b, float))
        ):
            raise _Reject(
                f"the plan answers another request: its {name} is {a!r}, the request sent had {b!r}"
            )


def check_plan(
    plan: Plan,
    model: RobotModel,
    config: PlanCheckConfig | None = None,
    request: PlanRequest | None = None,
) -> PlanCheck:
    """Check ``plan`` against ``model``'s limits (see the module docstring); ``request``: the
    request sent for it, if known."""
    return PlanChecker(model, config).check(plan, request)
