"""The blender: manual and automatic commands mixed as ``q = (1 - alpha) q_manual + alpha q_auto``.

A pure state machine, fed with values and ``now_s`` once per control period:

``MANUAL``
    alpha = 0; the command is the manual target itself.
``AUTO``
    An accepted plan runs from ``start_s``: ``q_auto`` is its MIT frame for the current tick.
    alpha rises from 0 towards ``alpha_max`` (1 = fully automatic) along a jerk-limited Ruckig
    trajectory that starts at rest at the last manual tick (or, with
    ``BlendConfig.first_tick_manual``, at the plan's first tick), so the command leaves the
    manual one without a jump beyond the velocity limit.
``HANDBACK``
    After the plan's last frame (the throw is over, the arm at rest) ``q_auto`` follows an online
    Ruckig trajectory from the plan's last commanded state to the *live* manual target, while
    alpha falls to 0 along another, gentler Ruckig trajectory that ends at rest. When it reaches
    0 the blender is back in ``MANUAL`` and the command is exactly the manual one.

Velocities and gains are blended like positions, ``v = (1 - alpha) v_manual + alpha v_auto``.
The feed-forward torque is chosen so that the torque the firmware applies,
``kp (p* - q) + kd (v* - dq) + tau_ff``, is at any arm state the blend of the two control laws'
torques (``BlendConfig.blend_torques``, default):
``tau_ff = (1 - a) tau_m + a tau_a + a (1 - a) [(kp_m - kp_a)(q_m - q_a) + (kd_m - kd_a)(v_m - v_a)]``.
(With ``blend_torques=False``: plain blends, and ``v`` the derivative of the blended position,
``+ alpha_dot (q_auto - q_manual)``.)

**The velocity limit holds per tick by construction.** One tick's step of the blend is
``(1 - a1) dq_m + a1 dq_a + (a1 - a0)(q_a0 - q_m0)``; with both the manual and the automatic
command within the limit, keeping ``a1 = a0`` is always within it, and the set of admissible
``a1`` is an interval around ``a0``. The alpha proposed by Ruckig is clipped to that interval
(``BlendOutput.is_alpha_limited`` says when), so alpha may rise more slowly than its profile but
the command never steps faster than ``velocity_margin * max_dq_rad_s``.

Alpha's rise and its fall each follow an :class:`~throwopt.teleop.ramp.AlphaRamp`; the
hand-back's ``q_auto`` is a :class:`~throwopt.teleop.handback.HandbackTrajectory`. The
"seamless" figure is the peak commanded jerk during the two hand-overs, from the third difference
of the commanded positions [rad/s^3] (:meth:`Blender.seamless_report`, kept by a
:class:`~throwopt.teleop.seamless.SeamlessMeter`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from throwopt.arrays import readonly
from throwopt.errors import ConfigError, StateError
from throwopt.motors.command import MotorCommand
from throwopt.planner.result import Frames, Plan
from throwopt.teleop.handback import Feedforward, HandbackTrajectory
from throwopt.teleop.ramp import AlphaRamp
from throwopt.teleop.seamless import SeamlessMeter, SeamlessReport

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "BlendConfig",
    "BlendOutput",
    "BlendPhase",
    "Blender",
    "ManualTarget",
]


class BlendPhase(StrEnum):
    """Where the blender is."""

    MANUAL = "manual"
    AUTO = "auto"
    HANDBACK = "handback"


@dataclass(frozen=True, slots=True)
class BlendConfig:
    """Tuning of the blender.

    Attributes:
        alpha_max: alpha while a plan runs (0..1; 1 = fully automatic).
        period_s: Control period [s]; :meth:`Blender.step` is called once per period.
        rise_max_rate_per_s, rise_max_accel_per_s2, rise_max_jerk_per_s3: Ruckig limits of
            alpha's rise [1/s, 1/s^2, 1/s^3]. The default is a 12 ms S-curve: alpha 0 on the
            last manual tick, 0.976 on the plan's first tick, 1 from the second. Until alpha is 1
            the arm gets the manual law's torque in part, which the plan did not count on.
            Measured on 8 synthetic operators (assisted vs plan, median/worst direction, with
            ``first_tick_manual``): a 50 ms rise 3.0/11 deg, 20 ms 2.5/3.5 deg, a jump in one
            tick 1.3/2.3 deg. Without it (the rise from the last manual tick), over 11 seeds of
            8 operators (``docs/handover.md``): the 20 ms rise (alpha 0.5 on the plan's first
            tick) worst 1.9-4.3 deg, the 12 ms one 0.8-1.4 deg; the price is the seamless
            figure (peak entry jerk on the fast joint about 4x, 0.2 against 0.055 Mrad/s^3, on
            the case looked at).
        fall_max_rate_per_s, fall_max_accel_per_s2, fall_max_jerk_per_s3: Ruckig limits of
            alpha's fall back to 0. The default takes about 0.9 s from 1.
        handback_velocity_share: Velocity limit of the hand-back trajectory, as a share of the
            joint velocity limits.
        handback_max_accel_rad_s2, handback_max_jerk_rad_s3: Hand-back acceleration [rad/s^2]
            and jerk [rad/s^3] limits (every joint).
        velocity_margin: Share of the joint velocity limit one tick of the blended command may
            use (<= 1).
        first_tick_manual: Keep alpha at 0 on the plan's first tick (its first frame then runs
            on the manual command, and the command equals the manual one there). Off by default:
            alpha's rise starts at the tick before the plan (the last manual one), so the plan's
            frame 0 already runs at alpha 0.976 with the default rise. Measured
            (``throwopt evaluate``, 8 synthetic operators, assisted vs plan, median/worst):
            on, 2.3/3.5 deg and 1.7/4.0 %; off, 0.6/1.3 deg and 0.8/1.6 %.
        blend_torques: Make the applied torque the blend of the two control laws' torques,
            ``(1 - alpha) tau_manual_law + alpha tau_auto_law``, with a feed-forward term (see
            the module docstring). Without it the firmware multiplies blended errors by blended
            gains, and ``alpha_dot (q_auto - q_manual)`` in ``v*`` acts through the manual
            ``kd``: 7 N m against the throw during a 50 ms rise, -35 deg in a 20 ms one.
    """

    alpha_max: float = 1.0
    period_s: float = 0.01
    rise_max_rate_per_s: float = 167.0
    rise_max_accel_per_s2: float = 5.6e4
    rise_max_jerk_per_s3: float = 1.86e7
    fall_max_rate_per_s: float = 1.5
    fall_max_accel_per_s2: float = 15.0
    fall_max_jerk_per_s3: float = 150.0
    handback_velocity_share: float = 0.5
    handback_max_accel_rad_s2: float = 60.0
    handback_max_jerk_rad_s3: float = 1500.0
    velocity_margin: float = 1.0
    blend_torques: bool = True
    first_tick_manual: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.alpha_max) and 0.0 <= self.alpha_max <= 1.0):
            raise ConfigError(f"alpha_max={self.alpha_max} must be in [0, 1]")
        positive = (
            "period_s",
            "rise_max_rate_per_s",
            "rise_max_accel_per_s2",
            "rise_max_jerk_per_s3",
            "fall_max_rate_per_s",
            "fall_max_accel_per_s2",
            "fall_max_jerk_per_s3",
            "handback_max_accel_rad_s2",
            "handback_max_jerk_rad_s3",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name}={value} must be a finite number > 0")
        for name in ("handback_velocity_share", "velocity_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value <= 1.0):
                raise ConfigError(f"{name}={value} must be in (0, 1]")


@dataclass(frozen=True, slots=True)
class ManualTarget:
    """The manual command of one tick (retargeted, rate-limited), joint order of the model.

    Attributes:
        q_rad: Position target [rad].
        dq_rad_s: Its velocity [rad/s].
        tau_ff_nm: Feed-forward torque of manual control [N m] (e.g. gravity compensation).
        kp_nm_rad, kd_nm_s_rad: Manual PD gains per joint [N m/rad], [N m s/rad].
    """

    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    tau_ff_nm: np.ndarray
    kp_nm_rad: np.ndarray
    kd_nm_s_rad: np.ndarray

    def __post_init__(self) -> None:
        size = None
        for name in ("q_rad", "dq_rad_s", "tau_ff_nm", "kp_nm_rad", "kd_nm_s_rad"):
            array = np.array(getattr(self, name), dtype=float).reshape(-1)
            if size is None:
                size = array.size
            if array.size != size:
                raise StateError(f"ManualTarget.{name} has {array.size} entries, expected {size}")
            bad = np.flatnonzero(~np.isfinite(array))
            if bad.size:
                raise StateError(f"ManualTarget.{name}[{bad[0]}] = {array[bad[0]]} is not finite")
            array.setflags(write=False)
            object.__setattr__(self, name, array)


@dataclass(frozen=True, slots=True)
class BlendOutput:
    """The blended command of one tick.

    Attributes:
        t_s: The tick's time [s].
        phase: Blender phase during this tick.
        alpha: Blend ratio (0 = manual).
        alpha_rate_per_s: d alpha / dt [1/s].
        q_manual_rad, q_auto_rad: The two inputs of the blend [rad]; while no plan runs
            ``q_auto_rad`` is the manual target (so the blend identity always holds).
        q_cmd_rad, dq_cmd_rad_s, tau_ff_nm, kp_nm_rad, kd_nm_s_rad: The command [rad, rad/s,
            N m, N m/rad, N m s/rad].
        plan_index: Index of the plan frame used (-1 when none).
        is_alpha_limited: Whether alpha was held back to keep the step within the velocity limit.
    """

    t_s: float
    phase: BlendPhase
    alpha: float
    alpha_rate_per_s: float
    q_manual_rad: np.ndarray
    q_auto_rad: np.ndarray
    q_cmd_rad: np.ndarray
    dq_cmd_rad_s: np.ndarray
    tau_ff_nm: np.ndarray
    kp_nm_rad: np.ndarray
    kd_nm_s_rad: np.ndarray
    plan_index: int
    is_alpha_limited: bool

    def motor_commands(self) -> tuple[MotorCommand, ...]:
        """One MIT command per joint, in joint order."""
        return tuple(
            MotorCommand(
                p_rad=float(self.q_cmd_rad[i]),
                v_rad_s=float(self.dq_cmd_rad_s[i]),
                kp=float(self.kp_nm_rad[i]),
                kd=float(self.kd_nm_s_rad[i]),
                tau_ff_nm=float(self.tau_ff_nm[i]),
            )
            for i in range(self.q_cmd_rad.size)
        )


class Blender:
    """Blends manual and planned commands; see the module docstring.

    Args:
        max_dq_rad_s: Joint velocity limits [rad/s] (the model's ``max_dq_rad_s``).
        config: Tuning.
        feedforward: Torque model for the hand-back trajectory, ``(q, dq, ddq) -> tau`` [N m]
            (e.g. ``pinocchio.rnea`` on the unloaded arm); ``None`` uses zero.
    """

    def __init__(
        self,
        max_dq_rad_s: np.ndarray,
        config: BlendConfig | None = None,
        *,
        feedforward: Feedforward | None = None,
    ) -> None:
        self.config = config if config is not None else BlendConfig()
        self.max_dq_rad_s = readonly(np.asarray(max_dq_rad_s, dtype=float).reshape(-1))
        if not np.all(np.isfinite(self.max_dq_rad_s) & (self.max_dq_rad_s > 0)):
            raise ConfigError(f"max_dq_rad_s={self.max_dq_rad_s} must be finite and > 0 rad/s")
        self.dof = int(self.max_dq_rad_s.size)
        self._step_limit_rad = (
            self.config.velocity_margin * self.max_dq_rad_s * self.config.period_s
        )
        self._phase = BlendPhase.MANUAL
        self._plan: Plan | None = None
        self._start_s = 0.0
        self._alpha = AlphaRamp(self.config.period_s)
        self._handback = HandbackTrajectory(
            self.config.handback_velocity_share * self.max_dq_rad_s,
            max_accel_rad_s2=self.config.handback_max_accel_rad_s2,
            max_jerk_rad_s3=self.config.handback_max_jerk_rad_s3,
            period_s=self.config.period_s,
            feedforward=feedforward,
        )
        self._last: BlendOutput | None = None
        self._engage_pending = False
        self._seamless = SeamlessMeter(self.dof, self.config.period_s)

    # ------------------------------------------------------------------ state
    @property
    def phase(self) -> BlendPhase:
        return self._phase

    @property
    def is_idle(self) -> bool:
        """Whether a plan may be engaged (manual, no hand-back running)."""
        return self._phase is BlendPhase.MANUAL

    @property
    def plan(self) -> Plan | None:
        return self._plan

    @property
    def start_s(self) -> float:
        """When the running plan's frame 0 was (or will be) sent [s]."""
        return self._start_s

    @property
    def last_output(self) -> BlendOutput | None:
        return self._last

    def engage(self, plan: Plan, start_s: float) -> None:
        """Start executing ``plan`` with its frame 0 at ``start_s`` [s] (the next step's time).

        Raises:
            StateError: the blender is not idle, or the plan carries no frames.
        """
        if not self.is_idle:
            raise StateError(f"cannot engage a plan while the blender is {self._phase.value}")
        frames = self._checked_frames(plan)
        self._plan = plan
        self._start_s = float(start_s)
        self._phase = BlendPhase.AUTO
        c = self.config
        self._alpha.start(
            0.0,
            0.0,
            c.alpha_max,
            c.rise_max_rate_per_s,
            c.rise_max_accel_per_s2,
            c.rise_max_jerk_per_s3,
        )
        self._engage_pending = c.first_tick_manual
        self._seamless.begin_entry()
        logger.info(
            "plan engaged at %.3f s: %d frames, alpha_max %.2f", start_s, frames.count, c.alpha_max
        )

    def switch(self, plan: Plan, start_s: float) -> None:
        """Continue with ``plan`` instead of the running one, its frame 0 at ``start_s`` [s]
        (the next step's time): a re-plan (:meth:`~throwopt.planner.result.Plan.continuation`)
        that starts from the running plan's state at that instant. Alpha goes on as it was.

        Raises:
            StateError: no plan is running (the blender is not auto), or ``plan`` carries no
                frames that fit.
        """
        if self._phase is not BlendPhase.AUTO:
            raise StateError(f"cannot switch plans while the blender is {self._phase.value}")
        frames = self._checked_frames(plan)
        self._plan = plan
        self._start_s = float(start_s)
        logger.info("switched to a re-plan at %.3f s: %d frames", start_s, frames.count)

    def _checked_frames(self, plan: Plan) -> Frames:
        """``plan``'s frames, if this blender can execute them; else :class:`StateError`."""
        frames = plan.frames
        if frames is None or frames.count == 0:
            raise StateError("the plan carries no frames to execute")
        if frames.q_rad.shape[1] != self.dof:
            raise StateError(
                f"the plan's frames have {frames.q_rad.shape[1]} joints, not {self.dof}"
            )
        if abs(frames.period_s - self.config.period_s) > 1e-9:
            raise StateError(
                f"the plan's frame period {frames.period_s} s is not the control period "
                f"{self.config.period_s} s"
            )
        return frames

    def abort(self) -> None:
        """Stop following the plan now and hand back to manual from the current auto command."""
        if self._phase is BlendPhase.AUTO:
            logger.warning("plan aborted; handing back to manual")
            self._begin_handback()

    def reset(self) -> None:
        """Back to manual at once (alpha = 0), forgetting any plan (e.g. after a motor fault)."""
        self._phase = BlendPhase.MANUAL
        self._plan = None
        self._alpha.value = 0.0
        self._alpha.rate = 0.0
        self._handback.reset()
        self._engage_pending = False
        self._seamless.close()

    # ------------------------------------------------------------------ the tick
    def step(self, now_s: float, manual: ManualTarget) -> BlendOutput:
        """The command for the tick at ``now_s`` [s] given this tick's manual target."""
        if manual.q_rad.size != self.dof:
            raise StateError(f"manual target has {manual.q_rad.size} joints, not {self.dof}")
        plan_index = -1
        if self._phase is BlendPhase.AUTO:
            frames = self._frames()
            plan_index = round((now_s - self._start_s) / frames.period_s)
            if plan_index >= frames.count:
                self._begin_handback()
                plan_index = -1
            else:
                plan_index = max(plan_index, 0)

        if self._phase is BlendPhase.MANUAL:
            out = self._manual_output(now_s, manual)
        else:
            q_auto, dq_auto, tau_auto, kp_auto, kd_auto = self._auto_command(plan_index, manual)
            out = self._blend(
                now_s, manual, q_auto, dq_auto, tau_auto, kp_auto, kd_auto, plan_index
            )
        self._record(out)
        self._last = out
        return out

    # ------------------------------------------------------------------ internals
    def _frames(self) -> Frames:
        if self._plan is None or self._plan.frames is None:
            raise StateError(f"the blender is {self._phase.value} without a plan")
        return self._plan.frames

    def _manual_output(self, now_s: float, manual: ManualTarget) -> BlendOutput:
        return BlendOutput(
            t_s=float(now_s),
            phase=BlendPhase.MANUAL,
            alpha=0.0,
            alpha_rate_per_s=0.0,
            q_manual_rad=manual.q_rad,
            q_auto_rad=manual.q_rad,
            q_cmd_rad=manual.q_rad,
            dq_cmd_rad_s=manual.dq_rad_s,
            tau_ff_nm=manual.tau_ff_nm,
            kp_nm_rad=manual.kp_nm_rad,
            kd_nm_s_rad=manual.kd_nm_s_rad,
            plan_index=-1,
            is_alpha_limited=False,
        )

    def _begin_handback(self) -> None:
        frames = self._frames()
        last = self._last
        if last is not None and last.plan_index >= 0:
            q0 = np.array(frames.q_rad[last.plan_index])
            dq0 = np.array(frames.dq_rad_s[last.plan_index])
        else:
            q0 = np.array(frames.q_rad[-1])
            dq0 = np.array(frames.dq_rad_s[-1])
        c = self.config
        self._handback.start(q0, dq0)
        self._alpha.start(
            self._alpha.value,
            self._alpha.rate,
            0.0,
            c.fall_max_rate_per_s,
            c.fall_max_accel_per_s2,
            c.fall_max_jerk_per_s3,
        )
        self._phase = BlendPhase.HANDBACK
        self._seamless.begin_handback()
        logger.info("plan finished; handing back to manual")

    def _auto_command(
        self, plan_index: int, manual: ManualTarget
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        frames = self._frames()
        if self._phase is BlendPhase.AUTO:
            return (
                np.array(frames.q_rad[plan_index]),
                np.array(frames.dq_rad_s[plan_index]),
                np.array(frames.tau_ff_nm[plan_index]),
                np.array(frames.kp_nm_rad),
                np.array(frames.kd_nm_s_rad),
            )
        # hand-back: online Ruckig towards the live manual target
        q, dq, tau = self._handback.step(manual.q_rad, manual.dq_rad_s)
        return q, dq, tau, np.array(frames.kp_nm_rad), np.array(frames.kd_nm_s_rad)

    def _admissible_alpha(self, manual: ManualTarget, q_auto: np.ndarray) -> tuple[float, float]:
        """The interval of next-tick alpha that keeps every joint's step within the limit."""
        low, high = 0.0, self.config.alpha_max
        last = self._last
        if last is None:
            return low, high
        a0 = last.alpha
        d0 = last.q_auto_rad - last.q_manual_rad
        step_manual = manual.q_rad - last.q_manual_rad
        step_auto = q_auto - last.q_auto_rad
        offset = step_manual - a0 * d0
        slope = step_auto - step_manual + d0
        for j in range(self.dof):
            limit = self._step_limit_rad[j]
            if abs(slope[j]) < 1e-15:
                continue
            bound_a = (-limit - offset[j]) / slope[j]
            bound_b = (limit - offset[j]) / slope[j]
            low = max(low, min(bound_a, bound_b))
            high = min(high, max(bound_a, bound_b))
        if low > high:  # the inputs themselves step too far: stay where alpha is
            return a0, a0
        return low, high

    def _blend(
        self,
        now_s: float,
        manual: ManualTarget,
        q_auto: np.ndarray,
        dq_auto: np.ndarray,
        tau_auto: np.ndarray,
        kp_auto: np.ndarray,
        kd_auto: np.ndarray,
        plan_index: int,
    ) -> BlendOutput:
        period = self.config.period_s
        previous_alpha = self._alpha.value
        if self._engage_pending:
            # the plan's first tick: alpha = 0 and at rest, so the command is still the manual one
            self._engage_pending = False
            alpha, rate, is_limited = 0.0, 0.0, False
        else:
            proposed, proposed_rate, finished = self._alpha.propose()
            low, high = self._admissible_alpha(manual, q_auto)
            alpha = min(max(proposed, low), high)
            is_limited = abs(alpha - proposed) > 1e-12
            rate = proposed_rate if not is_limited else (alpha - previous_alpha) / period
            self._alpha.commit(alpha, rate, finished, is_exact=not is_limited)
            if is_limited:
                self._seamless.count_alpha_limited()
        phase = self._phase
        if phase is BlendPhase.HANDBACK and self._alpha.is_finished and alpha <= 1e-12:
            self._finish_handback()
            out = self._manual_output(now_s, manual)
            return out
        offset = q_auto - manual.q_rad
        one_minus = 1.0 - alpha
        q_cmd = manual.q_rad + alpha * offset
        dq_cmd = one_minus * manual.dq_rad_s + alpha * dq_auto
        if not self.config.blend_torques:
            dq_cmd = dq_cmd + rate * offset  # the derivative of the blended position
        kp_cmd = one_minus * manual.kp_nm_rad + alpha * kp_auto
        kd_cmd = one_minus * manual.kd_nm_s_rad + alpha * kd_auto
        tau_cmd = one_minus * manual.tau_ff_nm + alpha * tau_auto
        if self.config.blend_torques:
            # The firmware applies kp (p* - q) + kd (v* - dq) + tau_ff. With blended p*, v* and
            # gains that is not the blend of the two laws' torques: the gains multiply the
            # blended errors. This term makes the applied torque exactly
            # (1 - alpha) tau_manual_law + alpha tau_auto_law at any arm state. v* is the blend
            # of the velocities, without alpha_dot (q_auto - q_manual): through kd that term
            # braked the throw (7 N m in a 50 ms rise), and in a 20 ms rise it is a 20 rad/s
            # spike of the setpoint.
            tau_cmd = (
                tau_cmd
                + alpha * one_minus * (manual.kp_nm_rad - kp_auto) * (manual.q_rad - q_auto)
                + alpha * one_minus * (manual.kd_nm_s_rad - kd_auto) * (manual.dq_rad_s - dq_auto)
            )
        return BlendOutput(
            t_s=float(now_s),
            phase=phase,
            alpha=float(alpha),
            alpha_rate_per_s=float(rate),
            q_manual_rad=manual.q_rad,
            q_auto_rad=readonly(q_auto),
            q_cmd_rad=readonly(q_cmd),
            dq_cmd_rad_s=readonly(dq_cmd),
            tau_ff_nm=readonly(tau_cmd),
            kp_nm_rad=readonly(kp_cmd),
            kd_nm_s_rad=readonly(kd_cmd),
            plan_index=plan_index,
            is_alpha_limited=is_limited,
        )

    def _finish_handback(self) -> None:
        self._phase = BlendPhase.MANUAL
        self._plan = None
        self._alpha.value = 0.0
        self._alpha.rate = 0.0
        self._handback.reset()
        self._seamless.end_handback()
        logger.info("handed back to manual")

    def _record(self, out: BlendOutput) -> None:
        self._seamless.record(
            out.q_cmd_rad,
            is_auto=out.phase is BlendPhase.AUTO,
            is_handback=out.phase is BlendPhase.HANDBACK,
            is_alpha_full=(out.alpha >= self.config.alpha_max - 1e-9 and not self._engage_pending),
        )

    def seamless_report(self) -> SeamlessReport:
        """The peak commanded jerk during hand-overs so far (see :class:`SeamlessReport`)."""
        return self._seamless.report()
