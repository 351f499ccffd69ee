"""What the client's plan check recomputes from a plan's own samples, trusting nothing else.

A plan's echo of its request, its ``release`` record and its frames are claims; its 1 ms samples
are the motion the check verifies against the limits. These checks tie the claims to the
samples on the client's own model (:class:`PlanDynamics`):

* :func:`check_gains`: the frames' PD gains within the client's band;
* :func:`check_release_target`: the ball's velocity at the release, by forward kinematics on
  the sample at the release instant, against the request's target speed and direction;
* :func:`check_frames_reproduce_samples`: each frame's setpoints against its midpoint sample,
  and the torque the firmware law applies there against inverse dynamics on that sample.

Each raises :class:`_Reject` with the reason and its kind (:data:`REJECTION_KINDS`);
:class:`~throwopt.teleop.plancheck.PlanChecker` runs them in its order.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.robot.config import GRAVITY_MPS2
from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "REJECTION_KINDS",
    "PlanDynamics",
    "check_ball_leaves",
    "check_frames_reproduce_samples",
    "check_gains",
    "check_release_target",
    "check_sample_integration",
]

#: The kinds of rejection, each counted in ``ClientCounters.rejected_<kind>``: a malformed plan
#: (status, shapes, non-finite numbers, timing), a broken limit, gains outside the client's band,
#: a plan for another request, a release off the request's target, frames that do not reproduce
#: the plan's own samples.
REJECTION_KINDS = (
    "malformed",
    "limits",
    "samples",
    "gains",
    "request",
    "target",
    "release",
    "frames",
    "motor_range",
)


class _Reject(Exception):  # noqa: N818 (internal control flow, never escapes the check)
    def __init__(self, reason: str, kind: str = "malformed") -> None:
        super().__init__(reason)
        self.reason = reason
        self.kind = kind


class PlanDynamics:
    """The client's model with and without the ball, and a workspace for each (built once)."""

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.unloaded = model.pin_model
        self.unloaded_data = self.unloaded.createData()
        self.loaded = model.loaded_model()
        self.loaded_data = self.loaded.createData()

    def rnea(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, *, loaded: bool) -> np.ndarray:
        """Inverse dynamics at one state [N m], with the ball if ``loaded``."""
        if loaded:
            return np.array(pin.rnea(self.loaded, self.loaded_data, q, dq, ddq))
        return np.array(pin.rnea(self.unloaded, self.unloaded_data, q, dq, ddq))

    def ball_velocity_mps(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The ball frame's linear velocity in the base frame [m/s]."""
        model, data = self.unloaded, self.unloaded_data
        pin.forwardKinematics(model, data, q, dq)
        velocity = pin.getFrameVelocity(
            model, data, self.model.ball_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.array(velocity.linear)


def check_gains(
    kp: np.ndarray,
    kd: np.ndarray,
    max_kp: np.ndarray,
    max_kd: np.ndarray,
    names: tuple[str, ...],
) -> None:
    """Reject frames whose gains [N m/rad], [N m s/rad] exceed the client's band per joint."""
    for label, values, bound, unit in (
        ("kp", kp, max_kp, "N m/rad"),
        ("kd", kd, max_kd, "N m s/rad"),
    ):
        over = np.flatnonzero(values > bound)
        if over.size:
            j = int(over[0])
            raise _Reject(
                f"frames.{label} of {names[j]} = {values[j]:g} {unit} exceeds the client's "
                f"{bound[j]:g} {unit}",
                "gains",
            )


def _release_sample(plan: Plan) -> int:
    """Index of the sample at the release instant: the first without the ball."""
    carried = plan.ball_carried()
    index = int(np.count_nonzero(carried))
    if index >= plan.t_s.size or np.any(carried[index:]) or not np.all(carried[:index]):
        raise _Reject(
            f"no 1 ms sample at the release t={plan.release.t_s if plan.release else None} s"
        )
    return index


def check_release_target(
    dynamics: PlanDynamics,
    plan: Plan,
    request: PlanRequest,
    speed_tolerance: float | None,
    direction_tolerance_deg: float | None,
    details: dict[str, float],
) -> None:
    """Reject a plan whose ball, at the release on its own samples, misses ``request``'s target
    speed by more than ``speed_tolerance`` (relative) or its direction by more than
    ``direction_tolerance_deg`` [deg] (``None``: not checked). The release instant is the
    frames' (``frames.t_s[release_index]``): a plan that claims another is rejected."""
    if speed_tolerance is None and direction_tolerance_deg is None:
        return
    frames = plan.frames
    if frames is None or plan.release is None or frames.release_index >= frames.count:
        raise _Reject("the plan has no release frame")
    release_s = float(frames.t_s[frames.release_index])
    if abs(plan.release.t_s - release_s) > 0.5e-3:
        raise _Reject(
            f"release.t_s={plan.release.t_s:.4f} s is not the release frame's "
            f"{frames.release_index} start, {release_s:.4f} s",
            "target",
        )
    i = _release_sample(plan)
    velocity = dynamics.ball_velocity_mps(plan.q_rad[i], plan.dq_rad_s[i])
    target = request.target_velocity_mps()
    speed, target_speed = float(np.linalg.norm(velocity)), float(np.linalg.norm(target))
    speed_error = abs(speed - target_speed) / max(target_speed, 1e-9)
    cosine = float(velocity @ target) / max(speed * target_speed, 1e-12)
    angle_deg = math.degrees(math.acos(min(1.0, max(-1.0, cosine))))
    details["release_speed_error"] = speed_error
    details["release_direction_error_deg"] = angle_deg
    if speed_tolerance is not None and speed_error > speed_tolerance:
        raise _Reject(
            f"the ball leaves at {speed:.3f} m/s on the plan's own samples (t={plan.t_s[i]:.3f} s);"
            f" the request's target is {target_speed:.3f} m/s (tolerance "
            f"{100 * speed_tolerance:g} %)",
            "target",
        )
    if direction_tolerance_deg is not None and angle_deg > direction_tolerance_deg:
        raise _Reject(
            f"the ball leaves {angle_deg:.2f} deg away from the request's direction (azimuth "
            f"{request.azimuth_deg:g} deg, elevation {request.elevation_deg:g} deg) on the "
            f"plan's own samples (tolerance {direction_tolerance_deg:g} deg)",
            "target",
        )


def check_frames_reproduce_samples(
    dynamics: PlanDynamics,
    plan: Plan,
    tau_samples: np.ndarray,
    setpoint_tolerance_rad: np.ndarray,
    velocity_share: float,
    torque_share: float,
    details: dict[str, float],
) -> None:
    """Reject frames that do not reproduce the plan's samples.

    Every frame but the last is held over samples of its own: its start, its midpoint
    (``t_s[k] + period / 2``) and its end. There ``p*`` and ``v*`` must be within the tolerances
    of the midpoint sample's ``q`` and ``dq``, and the torque the firmware law applies,
    ``kp (p* - q) + kd (v* - dq) + tau_ff``, must match on average over the frame (Simpson's rule
    on the three samples) the torque the samples need, ``rnea(q, dq, ddq)`` (with the ball
    before the release; at the frame's end with the frame's own last acceleration), within
    ``torque_share`` of the torque limit. The last frame, held once the plan is over, is
    compared at the last sample.

    Args:
        tau_samples: ``rnea`` on every sample [N m], (N, n) (:meth:`PlanChecker.recompute_torque`).
        setpoint_tolerance_rad: Allowed |p* - q| per joint [rad].
        velocity_share: Allowed |v* - dq|, a share of the velocity limit.
        torque_share: Allowed torque error, a share of the torque limit.
    """
    frames = plan.frames
    if frames is None:
        raise _Reject("the plan has no frames")
    model = dynamics.model
    names = model.joint_names
    count, last = frames.count, plan.t_s.size - 1
    step = float(plan.t_s[1] - plan.t_s[0])
    held = count - 1  # frames with samples of their own
    start_s = frames.t_s[:held]
    # sample indices of each held frame's start, middle and end; the last frame: the last sample
    instants = np.stack([start_s, start_s + 0.5 * frames.period_s, start_s + frames.period_s])
    index = np.rint(instants / step).astype(int)
    outside = np.flatnonzero(
        (index.max(axis=0, initial=0) > last)
        | np.any(np.abs(plan.t_s[np.minimum(index, last)] - instants) > 0.25 * step, axis=0)
    )
    if outside.size:
        k = int(outside[0])
        raise _Reject(
            f"frame {k} ({start_s[k]:.3f}-{start_s[k] + frames.period_s:.3f} s) is not covered "
            f"by 1 ms samples at its start, middle and end",
            "frames",
        )
    if frames.t_s[-1] < plan.t_s[-1] - 0.25 * step:
        raise _Reject(
            f"the last frame starts at {frames.t_s[-1]:.3f} s, before the last sample "
            f"({plan.t_s[-1]:.3f} s): the samples go on without frames",
            "frames",
        )
    carried = plan.ball_carried()
    q, dq = plan.q_rad, plan.dq_rad_s
    i0, i1, i2 = index
    # the frame's end with its own last acceleration (the sample there starts the next frame)
    tau_end = np.array(
        [
            dynamics.rnea(q[i], dq[i], plan.ddq_rad_s2[i - 1], loaded=bool(carried[i - 1]))
            for i in i2
        ]
    ).reshape(held, -1)
    kp, kd = frames.kp_nm_rad[np.newaxis, :], frames.kd_nm_s_rad[np.newaxis, :]
    p_set, v_set, tau_ff = frames.q_rad[:held], frames.dq_rad_s[:held], frames.tau_ff_nm[:held]

    def applied(i: np.ndarray) -> np.ndarray:
        return kp * (p_set - q[i]) + kd * (v_set - dq[i]) + tau_ff

    mean_error = (
        (applied(i0) - tau_samples[i0])
        + 4.0 * (applied(i1) - tau_samples[i1])
        + (applied(i2) - tau_end)
    ) / 6.0
    # the last frame, held at the end: at the last sample
    end_error = (
        frames.kp_nm_rad * (frames.q_rad[-1] - q[last])
        + frames.kd_nm_s_rad * (frames.dq_rad_s[-1] - dq[last])
        + frames.tau_ff_nm[-1]
        - tau_samples[last]
    )
    torque_error = np.vstack([mean_error, end_error])
    mid = np.append(i1, last)
    position_error = frames.q_rad - q[mid]
    velocity_error = frames.dq_rad_s - dq[mid]
    velocity_tol = velocity_share * model.max_dq_rad_s
    torque_tol = torque_share * model.max_tau_nm
    details["max_setpoint_error_ratio"] = float(
        np.max(np.abs(position_error) / setpoint_tolerance_rad)
    )
    details["max_feedforward_error_ratio"] = float(np.max(np.abs(torque_error) / torque_tol))
    for label, errors, bound, unit in (
        ("p*", position_error, setpoint_tolerance_rad, "rad"),
        ("v*", velocity_error, velocity_tol, "rad/s"),
        ("torque", torque_error, torque_tol, "N m"),
    ):
        over = np.argwhere(np.abs(errors) > bound[np.newaxis, :])
        if over.size:
            k, j = (int(x) for x in over[0])
            what = (
                f"the firmware law kp (p* - q) + kd (v* - dq) + tau_ff applies "
                f"{errors[k, j]:+.3f} N m more than rnea on the samples, over the frame"
                if label == "torque"
                else f"{label} is {errors[k, j]:+.4f} {unit} from the sample at "
                f"t={plan.t_s[mid[k]]:.3f} s"
            )
            raise _Reject(
                f"frame {k} does not reproduce the plan's samples: ({names[j]}) {what} "
                f"(tolerance {bound[j]:.3f} {unit})",
                "frames",
            )


def _outside(rate: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """How far each step's mean ``rate`` lies outside the range of the rates at its ends."""
    low, high = np.minimum(start, end), np.maximum(start, end)
    return np.maximum(np.maximum(low - rate, rate - high), 0.0)


def check_sample_integration(
    plan: Plan,
    details: dict[str, float],
    names: Sequence[str],
    *,
    velocity_tolerance: float,
    acceleration_tolerance: float,
    max_step_s: float,
) -> None:
    """The samples move as they say: on a uniform grid of steps up to ``max_step_s``, each
    step's mean velocity and mean acceleration lie within the range of the rates at its two
    ends (every integrator keeps them there: the planner's exact quadratics at the midpoint,
    semi-implicit Euler at the end's), to ``velocity_tolerance`` [rad/s] and
    ``acceleration_tolerance`` [rad/s^2]; the largest misses go into ``details``."""
    dt = np.diff(plan.t_s)
    step = float(dt[0])
    if np.max(np.abs(dt - step)) > 1e-6 or not 0.0 < step <= max_step_s:
        raise _Reject(
            f"plan.t_s is not a uniform grid of samples (steps {dt.min():.2e} to {dt.max():.2e} s)"
        )
    q, dq, ddq = plan.q_rad, plan.dq_rad_s, plan.ddq_rad_s2
    velocity = _outside((q[1:] - q[:-1]) / step, dq[:-1], dq[1:])
    acceleration = _outside((dq[1:] - dq[:-1]) / step, ddq[:-1], ddq[1:])
    details["max_sample_velocity_mismatch_rad_s"] = float(velocity.max())
    details["max_sample_acceleration_mismatch_rad_s2"] = float(acceleration.max())
    for what, mismatch, tolerance, unit in (
        ("position", velocity, velocity_tolerance, "rad/s"),
        ("velocity", acceleration, acceleration_tolerance, "rad/s^2"),
    ):
        if mismatch.max() > tolerance:
            k, j = (int(i) for i in np.unravel_index(np.argmax(mismatch), mismatch.shape))
            rate = "velocity" if what == "position" else "acceleration"
            raise _Reject(
                f"the samples' {what} from {plan.t_s[k]:.4f} s to {plan.t_s[k + 1]:.4f} s "
                f"({names[j]}) does not follow from their {rate}: off by "
                f"{mismatch[k, j]:.3g} {unit}",
                "samples",
            )


def check_ball_leaves(
    model: RobotModel,
    plan: Plan,
    rim_depth_m: float,
    details: dict[str, float],
) -> None:
    """Reject a plan whose pocket catches the ball again after its release: from the release
    sample on, the ball flies free (its position and velocity there, under gravity) and the
    pocket follows the plan's samples; the ball is out of the head once it is ``rim_depth_m``
    off the pocket along the pocket's normal, and caught again if that distance comes back to
    0 first (a pull-away too short: the net lets the ball go only after tens of milliseconds
    of it, the planner asks for it at the release alone). ``details`` gets how long the ball
    took to clear the rim (``ball_clear_ms``)."""
    if plan.release is None:
        raise _Reject("the plan has no release")
    i = _release_sample(plan)
    data = model.pin_model.createData()
    frame = model.ball_frame_id
    normal_local = np.asarray(model.arm.pocket_normal_local, dtype=float)
    p0, v0, _ = model.ball_state(plan.q_rad[i], plan.dq_rad_s[i])
    gravity = np.array([0.0, 0.0, -GRAVITY_MPS2])
    t0 = float(plan.t_s[i])
    lifted = False
    for k in range(i + 1, plan.t_s.size):
        pin.framesForwardKinematics(model.pin_model, data, plan.q_rad[k])
        placement = data.oMf[frame]
        tau = float(plan.t_s[k]) - t0
        ball = p0 + v0 * tau + 0.5 * gravity * tau * tau
        s = float((ball - placement.translation) @ (placement.rotation @ normal_local))
        if s >= rim_depth_m:
            details["ball_clear_ms"] = 1e3 * tau
            return
        if s > 0.0:
            lifted = True
        elif lifted:
            raise _Reject(
                f"the pocket catches the ball again {1e3 * tau:.0f} ms after the release "
                f"(t={plan.t_s[k]:.3f} s) before it clears the rim ({1e3 * rim_depth_m:.0f} mm): "
                "the pull-away is too short, the ball would leave late and anywhere",
                "release",
            )
    raise _Reject(
        f"the ball does not clear the rim ({1e3 * rim_depth_m:.0f} mm) by the plan's end",
        "release",
    )
