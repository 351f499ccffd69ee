"""Parking: the arm lowered to its hanging pose under control before the motors let go.

Out of motor mode an AK80 applies no torque: an arm left anywhere but hanging falls. So a run
ends (its ``--duration``, SIGINT or SIGTERM, the end of a recording) by **parking** first
(:func:`park`; ``throwopt teleop`` does, :mod:`throwopt.services.teleop`): from the state the
motors last measured, a joint faster than 1 rad/s (a stop in the middle of a throw) is braked
to rest first, within :class:`ParkConfig`'s brake limits; then a Ruckig trajectory takes the
arm to the rest pose at rest, within the lowering's velocity, acceleration and jerk (far below
the arm's limits: about 1 rad/s), sent tick by tick as MIT commands with the manual gains and the
arm's inverse dynamics as feed-forward (``pin.rnea``), then held at the rest pose for
``hold_s``. Only then does the program take the motors out of motor mode.

The rest pose is the hanging arm (:func:`rest_pose`: the equilibrium of gravity nearest to
every joint at 0): there the motors letting go leave it where it is.

What parking will not do, and says (:attr:`ParkReport.outcome`):

* **A motor that faulted before** (the client's safe state, ``faulted_ids``): the others
  lower the arm; the faulted one gets no torque (its joint hangs as gravity takes it; an AK80
  with an error code is limp anyway), its replies are not waited for and it is left out of
  "at rest".
* ``"fault"``: a motor reported an error code or stopped answering (``max_missed_ticks`` ticks
  in a row) during parking. It stops there and the program leaves motor mode: an arm that is
  not hanging may then fall, which is why it is logged as an error, and why a first test runs
  with a reduced torque on a supported arm.
* ``"no_state"``: no reply ever measured the arm, so there is nothing to start from.
* ``"timeout"``: the arm did not come within ``tolerance_rad`` of the rest pose in
  ``max_duration_s`` (held back, or a joint blocked): the rest pose is commanded ``hold_s``
  more, then parking ends.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from throwopt.errors import ConfigError
from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import MotorError, MotorFaultError, MotorTimeoutError
from throwopt.robot.model import RobotModel
from throwopt.teleop.clock import Clock
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.handback import HandbackTrajectory

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["ParkConfig", "ParkReport", "ParkableMotors", "park", "rest_pose"]

#: The manual control's gains: parking's default.
_MANUAL = ClientConfig()


class ParkableMotors(Protocol):
    """What parking needs of the motors: one command per joint out, one reply per joint back
    (:class:`throwopt.motors.driver.AK80Driver` and the simulated arm's connection)."""

    def send_commands(self, commands: Sequence[MotorCommand]) -> None: ...

    def collect_replies(
        self, *, timeout_s: float | None = None, check_faults: bool = True
    ) -> tuple[Any, ...]: ...


@dataclass(frozen=True, slots=True)
class ParkConfig:
    """How the arm is parked.

    Attributes:
        max_velocity_rad_s: Every joint's speed limit on the way down [rad/s].
        max_accel_rad_s2: Acceleration limit [rad/s^2].
        max_jerk_rad_s3: Jerk limit [rad/s^3].
        brake_accel_rad_s2, brake_jerk_rad_s3: The limits of the first phase, when a joint
            moves faster than ``max_velocity_rad_s`` (a stop in the middle of a throw): the
            arm brakes to rest first, at up to these [rad/s^2, rad/s^3] (50 rad/s^2 brakes the
            arm's 25 rad/s in 0.5 s over 6 rad; 4 would take 6 s), then is lowered.
        kp_nm_rad, kd_nm_s_rad: The gains per joint (default: the manual control's).
        tolerance_rad: Parked when every joint is this close to the rest pose [rad] ...
        max_speed_rad_s: ... and moves slower than this [rad/s].
        hold_s: The rest pose held this long once reached [s].
        max_duration_s: The longest parking takes before it gives up [s].
        max_missed_ticks: Ticks in a row without every reply before it stops (``"fault"``).
        reply_timeout_s: How long each tick waits for the replies [s].
    """

    max_velocity_rad_s: float = 1.0
    max_accel_rad_s2: float = 4.0
    max_jerk_rad_s3: float = 40.0
    brake_accel_rad_s2: float = 50.0
    brake_jerk_rad_s3: float = 2000.0
    kp_nm_rad: tuple[float, ...] = _MANUAL.manual_kp_nm_rad
    kd_nm_s_rad: tuple[float, ...] = _MANUAL.manual_kd_nm_s_rad
    tolerance_rad: float = 0.05
    max_speed_rad_s: float = 0.1
    hold_s: float = 0.3
    max_duration_s: float = 10.0
    max_missed_ticks: int = 5
    reply_timeout_s: float = 0.004

    def __post_init__(self) -> None:
        for name in (
            "max_velocity_rad_s",
            "max_accel_rad_s2",
            "max_jerk_rad_s3",
            "brake_accel_rad_s2",
            "brake_jerk_rad_s3",
            "tolerance_rad",
            "max_speed_rad_s",
            "max_duration_s",
            "reply_timeout_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"ParkConfig.{name}={value!r}: expected a positive number")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ConfigError(f"ParkConfig.hold_s={self.hold_s!r}: expected >= 0 s")
        if self.max_missed_ticks < 1:
            raise ConfigError(f"ParkConfig.max_missed_ticks={self.max_missed_ticks}: expected >= 1")
        if len(self.kp_nm_rad) != len(self.kd_nm_s_rad):
            raise ConfigError("ParkConfig.kp_nm_rad and kd_nm_s_rad need one gain per joint each")


@dataclass(frozen=True, slots=True)
class ParkReport:
    """What parking did.

    Attributes:
        outcome: ``"parked"``, ``"timeout"``, ``"fault"`` or ``"no_state"`` (module docstring).
        duration_s: From the first command to the last [s].
        ticks: Commands sent.
        start_q_rad: Where it started [rad] (the last measured position).
        final_q_rad: The last measured position [rad].
        max_tracking_error_rad: The largest distance between a command and the next measurement.
        max_torque_ratio: The largest feed-forward torque against the joint's limit.
        reason: Why it stopped early (empty when parked).
    """

    outcome: str
    duration_s: float
    ticks: int
    start_q_rad: tuple[float, ...] = ()
    final_q_rad: tuple[float, ...] = ()
    max_tracking_error_rad: float = 0.0
    max_torque_ratio: float = 0.0
    reason: str = ""

    def to_json(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "duration_s": self.duration_s,
            "ticks": self.ticks,
            "start_q_rad": list(self.start_q_rad),
            "final_q_rad": list(self.final_q_rad),
            "max_tracking_error_rad": self.max_tracking_error_rad,
            "max_torque_ratio": self.max_torque_ratio,
            "reason": self.reason,
        }


def rest_pose(model: RobotModel) -> np.ndarray:
    """The hanging arm [rad]: where gravity holds it still without the motors, the stable
    equilibrium nearest to every joint at 0, inside the joint limits. Newton's method on the
    gravity torque (its Jacobian is the potential's Hessian) over the joints gravity turns and
    no stop holds: a joint at a limit that gravity pushes into stays on its stop (the elbow
    straight), a joint that gravity does not turn stays at 0."""
    lo, hi = model.min_q_rad, model.max_q_rad
    q = np.clip(np.zeros(model.nv), lo, hi)
    h = 1e-6
    for _ in range(50):
        g = model.gravity_torque(q)
        # -g is the way gravity turns each joint: into a stop, the stop holds it
        held = ((q <= lo + 1e-12) & (g > 0.0)) | ((q >= hi - 1e-12) & (g < 0.0))
        free = ~held
        if float(np.max(np.abs(g[free]), initial=0.0)) < 1e-9:
            break
        hessian = np.empty((model.nv, model.nv))
        for j in range(model.nv):
            dq = np.zeros(model.nv)
            dq[j] = h
            hessian[:, j] = (model.gravity_torque(q + dq) - model.gravity_torque(q - dq)) / (2 * h)
        step = np.zeros(model.nv)
        step[free] = np.linalg.lstsq(hessian[np.ix_(free, free)], g[free], rcond=1e-9)[0]
        q = np.clip(q - step, lo, hi)
    return q


def park(
    motors: ParkableMotors,
    clock: Clock,
    model: RobotModel,
    measured: tuple[np.ndarray, np.ndarray] | None,
    *,
    config: ParkConfig | None = None,
    period_s: float = 0.01,
    faulted_ids: Sequence[int] = (),
) -> ParkReport:
    """Lower the arm from ``measured`` (position [rad], velocity [rad/s]: the last the motors
    said) to :func:`rest_pose` and hold it there (the module docstring says how, and what it
    will not do); ``faulted_ids``: the CAN ids of motors that faulted before, lowered by the
    others. Never raises for the motors: a fault ends it with ``outcome="fault"``."""
    cfg = config if config is not None else ParkConfig()
    if len(cfg.kp_nm_rad) != model.nv:
        raise ConfigError(
            f"ParkConfig gains for {len(cfg.kp_nm_rad)} joints; the arm has {model.nv}"
        )
    can_ids = tuple(model.arm.can_ids)
    healthy = np.array([i not in set(faulted_ids) for i in can_ids])
    if measured is None or not all(np.all(np.isfinite(x[healthy])) for x in measured):
        logger.error("park: no measured state of the arm; leaving motor mode where it is")
        return ParkReport("no_state", 0.0, 0, reason="no reply measured the arm")
    target = rest_pose(model)
    q0 = np.where(np.isfinite(measured[0]), measured[0], target)
    q0 = np.clip(q0, model.min_q_rad, model.max_q_rad)
    dq0 = np.where(np.isfinite(measured[1]), measured[1], 0.0)
    dq0 = np.clip(dq0, -model.max_dq_rad_s, model.max_dq_rad_s)
    data = model.pin_model.createData()

    def inverse_dynamics(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        return np.array(pin.rnea(model.pin_model, data, q, dq, ddq))

    gentle = np.minimum(np.full(model.nv, cfg.max_velocity_rad_s), model.max_dq_rad_s)
    trajectory = HandbackTrajectory(
        gentle,
        max_accel_rad_s2=cfg.max_accel_rad_s2,
        max_jerk_rad_s3=cfg.max_jerk_rad_s3,
        period_s=period_s,
        feedforward=inverse_dynamics,
    )
    lo, hi = model.min_q_rad, model.max_q_rad
    # a joint faster than the lowering's speed: brake to rest first, as hard as the brake
    # limits allow, towards where that stops it (inside the joint limits)
    braking: HandbackTrajectory | None = None
    stop_q = q0
    if np.any(np.abs(dq0) > gentle + 1e-9):
        braking = HandbackTrajectory(
            np.maximum(np.abs(dq0), gentle),
            max_accel_rad_s2=cfg.brake_accel_rad_s2,
            max_jerk_rad_s3=cfg.brake_jerk_rad_s3,
            period_s=period_s,
            feedforward=inverse_dynamics,
        )
        braking.start(q0, dq0)
        stop_q = np.clip(q0 + dq0 * np.abs(dq0) / (2.0 * cfg.brake_accel_rad_s2), lo, hi)
    else:
        trajectory.start(q0, dq0)
    zero = np.zeros(model.nv)
    limit = np.asarray(model.max_tau_nm, dtype=float)
    start_s = clock.now_s()
    next_s = start_s
    ticks = missed = 0
    q_meas, dq_meas = q0.copy(), dq0.copy()
    max_error = max_ratio = 0.0
    reached_s: float | None = None
    last_command: np.ndarray = q0
    timed_out_s: float | None = None
    while True:
        now_s = clock.now_s()
        if now_s - start_s > cfg.max_duration_s:
            if timed_out_s is None:  # the last command is held hold_s more, then it ends
                timed_out_s = now_s
                logger.error(
                    "park: the arm is not at rest after %.1f s (joints at %s rad); holding "
                    "for %.1f s more",
                    cfg.max_duration_s,
                    np.round(q_meas, 3).tolist(),
                    cfg.hold_s,
                )
            elif now_s - timed_out_s >= cfg.hold_s:
                return _report(
                    "timeout",
                    start_s,
                    now_s,
                    ticks,
                    q0,
                    q_meas,
                    max_error,
                    max_ratio,
                    reason=f"not at rest within {cfg.max_duration_s:g} s",
                )
        if braking is not None:
            q_cmd, dq_cmd, tau = braking.step(stop_q, zero)
            if np.max(np.abs(dq_cmd)) <= 1e-6 and np.max(np.abs(q_cmd - stop_q)) <= 1e-6:
                braking = None  # at rest: from here on lowered gently
                trajectory.start(q_cmd, dq_cmd)
        else:
            q_cmd, dq_cmd, tau = trajectory.step(target, zero)
        q_cmd = np.clip(q_cmd, lo, hi)  # a brake that overshoots never commands past a stop
        tau = np.where(healthy, np.clip(tau, -limit, limit), 0.0)
        max_ratio = max(max_ratio, float(np.max(np.abs(tau) / limit)))
        commands = [
            MotorCommand(
                float(q_cmd[j]),
                float(dq_cmd[j]),
                cfg.kp_nm_rad[j],
                cfg.kd_nm_s_rad[j],
                float(tau[j]),
            )
            if healthy[j]
            else MotorCommand(float(q_meas[j]), 0.0, 0.0, 0.0, 0.0)  # no torque
            for j in range(model.nv)
        ]
        try:
            motors.send_commands(commands)
            replies = _replies(motors, cfg.reply_timeout_s, can_ids, healthy)
        except MotorError as exc:  # a fault or a silent motor: the module docstring says why
            missed += 1
            logger.warning("park: tick %d without every reply: %s", ticks, exc)
            if missed >= cfg.max_missed_ticks or isinstance(exc, MotorFaultError):
                logger.error("park: stopped (%s); leaving motor mode where the arm is", exc)
                return _report(
                    "fault",
                    start_s,
                    clock.now_s(),
                    ticks + 1,
                    q0,
                    q_meas,
                    max_error,
                    max_ratio,
                    reason=str(exc),
                )
            replies = {}
        ticks += 1
        if replies:
            missed = 0
            for j, can_id in enumerate(can_ids):
                reply = replies.get(can_id)
                if reply is not None:
                    q_meas[j] = float(reply.position_rad)
                    dq_meas[j] = float(reply.velocity_rad_s)
            error = np.abs(q_meas - last_command)[healthy]
            max_error = max(max_error, float(np.max(error)))
        last_command = q_cmd
        at_rest = (
            float(np.max(np.abs(q_meas - target)[healthy])) <= cfg.tolerance_rad
            and float(np.max(np.abs(dq_meas)[healthy])) <= cfg.max_speed_rad_s
            and float(np.max(np.abs(q_cmd - target))) <= 1e-6  # Ruckig's end, to rounding
        )
        if at_rest and reached_s is None:
            reached_s = now_s
        if reached_s is not None and now_s - reached_s >= cfg.hold_s:
            logger.info("park: the arm hangs at rest after %.2f s", now_s - start_s)
            return _report("parked", start_s, now_s, ticks, q0, q_meas, max_error, max_ratio)
        next_s += period_s
        if clock.now_s() > next_s + period_s:  # a late loop skips the missed ticks
            next_s = clock.now_s()
        clock.sleep_until(next_s)


def _replies(
    motors: ParkableMotors, timeout_s: float, can_ids: tuple[int, ...], healthy: np.ndarray
) -> dict[int, Any]:
    """One tick's replies by CAN id: every healthy motor's, error free (else the error
    raised); a faulted motor's if it sent one."""
    try:
        replies = motors.collect_replies(timeout_s=timeout_s, check_faults=False)
        by_id = {r.motor_id: r for r in replies}
    except MotorTimeoutError as exc:
        by_id = dict(exc.replies)
        if any(healthy[can_ids.index(i)] for i in exc.missing_ids if i in can_ids):
            raise
    for j, can_id in enumerate(can_ids):
        reply = by_id.get(can_id)
        if healthy[j] and reply is not None and reply.has_error:
            raise MotorFaultError(reply, replies=by_id)
    return by_id


def _report(
    outcome: str,
    start_s: float,
    end_s: float,
    ticks: int,
    q0: np.ndarray,
    q: np.ndarray,
    max_error: float,
    max_ratio: float,
    *,
    reason: str = "",
) -> ParkReport:
    return ParkReport(
        outcome,
        float(end_s - start_s),
        ticks,
        tuple(float(x) for x in q0),
        tuple(float(x) for x in q),
        max_error,
        max_ratio,
        reason,
    )
