"""The motors' exchange of each tick, and the safe state a motor fault puts the client in.

Each tick the command is sent and the replies are collected (:meth:`SafeState.exchange`); they
are the arm's measured state. A reply missing in time is counted and the last measured state
kept, up to ``ClientConfig.max_missed_replies`` ticks in a row; one more, an error code or a
refused frame is a motor fault.

A motor fault puts the client in a defined safe state (``ClientConfig.fault_policy``): hold the
last measured position with damping (``FaultPolicy.HOLD``, gravity feed-forward, sent every
tick), or exit motor mode (``FaultPolicy.EXIT``; nothing more is sent). It stays there until
:meth:`SafeState.clear` (given the arm's position measured then: required after EXIT, where
the arm fell limp). A HOLD command the motors do not acknowledge is counted
(``ClientCounters.holds_unacknowledged``) and logged the first time, then as a count at most
every ``ClientConfig.fault_log_interval_s``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import pinocchio as pin

from throwopt.errors import ConfigError, MotorError, StateError
from throwopt.motors.ak80 import MotorReply
from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import MotorTimeoutError
from throwopt.robot.model import RobotModel
from throwopt.teleop.blend import BlendOutput
from throwopt.teleop.clock import Clock
from throwopt.teleop.config import ClientConfig, FaultPolicy
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.repeatlog import RepeatLog
from throwopt.teleop.stepbound import StepBound

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["MotorSink", "SafeState"]


class MotorSink(Protocol):
    """The motors, as :class:`throwopt.motors.driver.AK80Driver` offers them."""

    def send_commands(self, commands: Sequence[MotorCommand]) -> None: ...

    def collect_replies(self, *, timeout_s: float | None = None) -> tuple[MotorReply, ...]: ...

    def safe_stop(self) -> tuple[int, ...]: ...


class SafeState:
    """The motors' exchange, their faults and the safe state (see the module docstring).

    Args:
        model: The robot model (joints, gravity of the arm alone for the hold).
        config: The client's settings (reply timeout, missed replies, fault policy, gains).
        counters: Where missed replies, faults and unacknowledged holds are counted.
        motors: The motors.
        clock: Stamps when each tick's frames were sent.
        bound: The final step bound, told the position each hold sends.
    """

    def __init__(
        self,
        model: RobotModel,
        config: ClientConfig,
        counters: ClientCounters,
        *,
        motors: MotorSink,
        clock: Clock,
        bound: StepBound,
    ) -> None:
        self.model = model
        self.config = config
        self.counters = counters
        self.motors = motors
        self.clock = clock
        self.bound = bound
        #: the arm's state the motors' replies last measured [rad, rad/s]
        self.measured: tuple[np.ndarray, np.ndarray] | None = None
        #: the fault that put the client in its safe state (None outside it)
        self.fault: MotorError | None = None
        self._unloaded_data = model.pin_model.createData()
        self._is_active = False
        self._missed_in_a_row = 0
        self._hold_q: np.ndarray | None = None
        self._is_hold_measured = False  # a reply acknowledged a hold since the fault
        self._hold_log = RepeatLog(
            "safe state: hold command not acknowledged",
            config.fault_log_interval_s,
            logging.ERROR,
            logger,
        )

    @property
    def is_active(self) -> bool:
        """Whether the client is in its safe state."""
        return self._is_active

    @property
    def hold_q_rad(self) -> np.ndarray | None:
        """The HOLD position commanded (read-only copy) [rad], ``None`` under EXIT or outside
        the safe state."""
        if self.config.fault_policy is not FaultPolicy.HOLD or self._hold_q is None:
            return None
        q = self._hold_q.copy()
        q.setflags(write=False)
        return q

    def exchange(
        self, now_s: float, commands: Sequence[MotorCommand]
    ) -> tuple[float | None, MotorError | None]:
        """Send the tick's ``commands`` and collect the replies (they become :attr:`measured`):
        when the frames were sent (client clock) [s], ``None`` if they were not, and the motor
        fault, if this tick has one (then :meth:`enter`)."""
        sent_s: float | None = None
        try:
            self.motors.send_commands(commands)
            sent_s = self.clock.now_s()
            replies = self.motors.collect_replies(timeout_s=self.config.reply_timeout_s)
        except MotorTimeoutError as exc:
            self._missed_in_a_row += 1
            self.counters.missed_replies += 1
            if self._missed_in_a_row >= self.config.max_missed_replies:
                return sent_s, exc
            logger.warning(
                "tick %.3f s: %s (%d in a row of %d allowed): keeping the last measured state",
                now_s,
                exc,
                self._missed_in_a_row,
                self.config.max_missed_replies,
            )
            return sent_s, None
        except MotorError as exc:
            return sent_s, exc
        self._missed_in_a_row = 0
        self.measured = (
            np.array([r.position_rad for r in replies]),
            np.array([r.velocity_rad_s for r in replies]),
        )
        return sent_s, None

    def enter(self, now_s: float, exc: MotorError, output: BlendOutput) -> str:
        """Enter the safe state at the tick at ``now_s`` [s] on the fault ``exc`` (the tick's
        command was ``output``): hold the last measured position (else the command's), or
        exit motor mode. Returns the fault's message."""
        self.counters.motor_faults += 1
        self._is_active = True
        self.fault = exc
        message = f"{type(exc).__name__}: {exc}"
        logger.error(
            "motor fault at %.3f s (%s); safe state %s",
            now_s,
            message,
            self.config.fault_policy.value,
        )
        if self.measured is not None:
            self._hold_q = self.measured[0].copy()
        else:
            self._hold_q = np.array(output.q_cmd_rad)
        self._is_hold_measured = False
        if self.config.fault_policy is FaultPolicy.EXIT:
            self.bound.note_sent(None)  # nothing is commanded any more
            self.motors.safe_stop()
        else:
            self._send_hold(now_s)
        return message

    def hold(self, now_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """A tick in the safe state at ``now_s`` [s]: under HOLD, send the hold again; the
        arm's state its replies measured [rad, rad/s], ``None`` without (or under EXIT)."""
        if self.config.fault_policy is FaultPolicy.HOLD:
            return self._send_hold(now_s)
        return None

    def clear(
        self, measured_q_rad: np.ndarray | Sequence[float] | None = None
    ) -> tuple[bool, np.ndarray | None]:
        """Leave the safe state: whether it was left, and the position manual control resumes
        from [rad] (the final step bound and the measured state start there too).

        Args:
            measured_q_rad: The arm's measured position now [rad] (see
                :meth:`~throwopt.teleop.client.TeleopClient.clear_fault`). Checked also
                outside the safe state, where nothing is done.

        Raises:
            ConfigError: ``measured_q_rad`` is missing after the EXIT policy.
            StateError: ``measured_q_rad`` has the wrong length or is not finite.
        """
        given = None if measured_q_rad is None else self._checked_position(measured_q_rad)
        if not self._is_active:
            return False, None
        n = self.model.nv
        q: np.ndarray | None
        if given is not None:
            q, dq = given, np.zeros(n)  # its velocity: the first tick's replies tell
        elif self.config.fault_policy is FaultPolicy.EXIT:
            raise ConfigError(
                "clear_fault after the EXIT fault policy needs measured_q_rad: the arm fell limp "
                "and is no longer where it was at the fault; enter motor mode again and give "
                "the positions of its replies [rad]"
            )
        elif self.measured is not None:
            if not self._is_hold_measured:
                logger.warning(
                    "clear_fault: no reply acknowledged the hold since the fault; manual "
                    "control resumes from the position measured at the fault (give "
                    "measured_q_rad to resume from the arm's position now)"
                )
            q, dq = self.measured[0].copy(), self.measured[1].copy()
        else:
            q, dq = (None if self._hold_q is None else self._hold_q.copy()), np.zeros(n)
        self._is_active = False
        self.fault = None
        if q is not None:
            self.bound.note_sent(q.copy())
            self.measured = (q.copy(), dq)
        self._hold_q = None
        self._missed_in_a_row = 0
        return True, q

    def flush_log(self) -> None:
        """Log the count of the HOLD commands not acknowledged in all."""
        self._hold_log.flush()

    def _checked_position(self, q_rad: np.ndarray | Sequence[float]) -> np.ndarray:
        """``q_rad`` [rad] as a float array of the model's joints; a wrong length or a value
        that is not finite raises :class:`~throwopt.errors.StateError`."""
        n = self.model.nv
        q = np.array(q_rad, dtype=float).reshape(-1)
        if q.size != n:
            raise StateError(
                f"measured_q_rad has {q.size} entries, expected {n} "
                f"({', '.join(self.model.joint_names)})"
            )
        bad = np.flatnonzero(~np.isfinite(q))
        if bad.size:
            j = int(bad[0])
            raise StateError(
                f"measured_q_rad[{j}] ({self.model.joint_names[j]}) = {q[j]} rad is not finite"
            )
        return q

    def _hold_commands(self) -> tuple[MotorCommand, ...]:
        q = self._hold_q if self._hold_q is not None else np.zeros(self.model.nv)
        tau = pin.computeGeneralizedGravity(self.model.pin_model, self._unloaded_data, q)
        return tuple(
            MotorCommand(
                p_rad=float(q[i]),
                v_rad_s=0.0,
                kp=self.config.hold_kp_nm_rad,
                kd=self.config.hold_kd_nm_s_rad,
                tau_ff_nm=float(tau[i]),
            )
            for i in range(self.model.nv)
        )

    def _send_hold(self, now_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Send the HOLD command: the arm's state its replies measured [rad, rad/s] (kept as
        the measured state, from which :meth:`clear` resumes), or ``None`` when the motors did
        not acknowledge it: counted, and logged now and then
        (``ClientConfig.fault_log_interval_s``), not every tick."""
        commands = self._hold_commands()
        self.bound.note_sent(np.array([c.p_rad for c in commands]))
        try:
            self.motors.send_commands(commands)
            replies = self.motors.collect_replies(timeout_s=self.config.reply_timeout_s)
        except MotorError as exc:
            self.counters.holds_unacknowledged += 1
            self._hold_log.hit(now_s, f"{type(exc).__name__}: {exc}")
            return None
        self.measured = (
            np.array([r.position_rad for r in replies]),
            np.array([r.velocity_rad_s for r in replies]),
        )
        self._is_hold_measured = True
        return self.measured
