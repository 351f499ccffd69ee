"""Two ways to meet a real arm gently: a reduced torque, and a dry run.

Both wrap what the client commands (the :class:`~throwopt.motors.driver.AK80Driver`, or the
simulated arm's connection) and are chosen on ``throwopt teleop`` (``--torque-scale``,
``--dry-run``).

* :class:`ScaledMotors` (``--torque-scale S``, 0 < S <= 1): every command's gains are scaled
  by S and its feed-forward torque clipped to S times the joint's peak torque. The arm is
  weaker and softer everywhere: it follows with S times the stiffness, and carries its own
  weight only up to S times the peak (below about 0.3 the AK80s may no longer hold a raised
  arm). A joint's torque is at most S times the feedback the full-scale gains would give for
  the same error, plus S times its peak torque.
* :class:`DryRunMotors` (``--dry-run``): no motor ever enters motor mode, and no command frame
  is sent. Each tick the commands are computed, checked for being finite and counted, and the
  motors are asked for their state with the exit-motor-mode frame (which keeps them limp), so
  the client runs on the arm's measured state: move the limp arm by hand and watch the
  telemetry. Everything is computed and logged; nothing is enabled.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from throwopt.errors import ConfigError
from throwopt.motors.ak80 import SpecialFrame
from throwopt.motors.command import MotorCommand

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["DryRunMotors", "ScaledMotors"]


class ScaledMotors:
    """``motors`` with every command's torque reduced to ``scale`` (module docstring).

    Args:
        motors: What the client would command.
        scale: The torque scale, in (0, 1].
        max_tau_nm: Each joint's peak torque [N m].
    """

    def __init__(self, motors: Any, scale: float, max_tau_nm: Sequence[float]) -> None:
        if not (math.isfinite(scale) and 0.0 < scale <= 1.0):
            raise ConfigError(f"a torque scale of {scale!r}: expected a number in (0, 1]")
        self.inner = motors
        self.scale = float(scale)
        self._limit = np.asarray(max_tau_nm, dtype=float) * self.scale

    def send_commands(self, commands: Sequence[MotorCommand]) -> None:
        s = self.scale
        scaled = [
            replace(
                c,
                kp=c.kp * s,
                kd=c.kd * s,
                tau_ff_nm=float(np.clip(c.tau_ff_nm, -self._limit[j], self._limit[j])),
            )
            for j, c in enumerate(commands)
        ]
        self.inner.send_commands(scaled)

    def __getattr__(self, name: str) -> Any:  # replies, motor mode, stop: as the motors'
        return getattr(self.inner, name)


class DryRunMotors:
    """``motors`` never enabled: commands computed and counted, the state read with
    exit-motor-mode frames (module docstring).

    Attributes:
        commands_computed: Ticks whose commands were computed (none was sent).
        commands_not_finite: Of those, ticks with a non-finite value (each logged).
        last_commands: The last tick's commands.
    """

    def __init__(self, motors: Any) -> None:
        self.inner = motors
        self.commands_computed = 0
        self.commands_not_finite = 0
        self.last_commands: tuple[MotorCommand, ...] = ()

    def enter_motor_mode(self, *, timeout_s: float | None = None) -> tuple[Any, ...]:
        """Not: the motors are asked for their state and stay limp."""
        self.inner.send_special(SpecialFrame.EXIT_MOTOR_MODE)
        return tuple(self.inner.collect_replies(timeout_s=timeout_s, check_faults=False))

    def send_commands(self, commands: Sequence[MotorCommand]) -> None:
        values = [v for c in commands for v in (c.p_rad, c.v_rad_s, c.kp, c.kd, c.tau_ff_nm)]
        if not all(math.isfinite(v) for v in values):
            self.commands_not_finite += 1
            logger.error("dry run: a non-finite command was computed: %s", list(commands))
        self.commands_computed += 1
        self.last_commands = tuple(commands)
        self.inner.send_special(SpecialFrame.EXIT_MOTOR_MODE)

    def collect_replies(
        self, *, timeout_s: float | None = None, check_faults: bool = True
    ) -> tuple[Any, ...]:
        return tuple(self.inner.collect_replies(timeout_s=timeout_s, check_faults=check_faults))

    def safe_stop(self) -> tuple[int, ...]:
        return tuple(self.inner.safe_stop())
