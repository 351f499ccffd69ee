"""The arm's state a few ticks ahead under held MIT commands: where a requested plan starts."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from throwopt.errors import ConfigError
from throwopt.motors.command import MotorCommand
from throwopt.robot.model import RobotModel

__all__ = ["MAX_PREDICTION_S", "StartStatePredictor"]

#: The longest start-state prediction [s]: the deadline, a late tick and a period on top.
MAX_PREDICTION_S = 2.0


class StartStatePredictor:
    """Predicts the arm's state a few ticks ahead under held MIT commands.

    The firmware law ``tau = kp (p* - q) + kd (v* - dq) + tau_ff`` (saturated at the peak
    torque) drives Pinocchio's forward dynamics of the arm carrying the ball, integrated with
    semi-implicit Euler at ``step_s``.
    """

    def __init__(self, model: RobotModel, *, step_s: float = 5e-4, with_ball: bool = True) -> None:
        if not (math.isfinite(step_s) and 0.0 < step_s <= 1e-3):
            raise ConfigError(f"step_s={step_s} must be in (0, 0.001] s")
        self.model = model
        self.step_s = float(step_s)
        self._pin = model.loaded_model() if with_ball else model.pin_model
        self._data = self._pin.createData()

    def predict(
        self,
        q_rad: np.ndarray,
        dq_rad_s: np.ndarray,
        commands: Sequence[MotorCommand],
        duration_s: float,
        *,
        period_s: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """State after ``duration_s`` [s] from ``(q, dq)`` with ``commands`` held.

        With ``period_s``, a horizon of several periods extrapolates the later ticks'
        commands: each period's ``p*`` is the previous one moved on at its ``v*`` (a manual
        target following the operator), instead of holding the first ``p*`` for all of them.
        """
        if not (math.isfinite(duration_s) and 0.0 <= duration_s <= MAX_PREDICTION_S):
            raise ConfigError(f"duration_s={duration_s} must be in [0, {MAX_PREDICTION_S:g}] s")
        q = np.array(q_rad, dtype=float)
        dq = np.array(dq_rad_s, dtype=float)
        p = np.array([c.p_rad for c in commands])
        v = np.array([c.v_rad_s for c in commands])
        kp = np.array([c.kp for c in commands])
        kd = np.array([c.kd for c in commands])
        ff = np.array([c.tau_ff_nm for c in commands])
        peak = self.model.max_tau_nm
        steps = max(round(duration_s / self.step_s), 0)
        per_tick = None if period_s is None else max(round(period_s / self.step_s), 1)
        for i in range(steps):
            if per_tick is not None and i > 0 and i % per_tick == 0:
                p = p + v * (per_tick * self.step_s)
            tau = np.clip(kp * (p - q) + kd * (v - dq) + ff, -peak, peak)
            ddq = pin.aba(self._pin, self._data, q, dq, tau)
            dq = dq + self.step_s * ddq
            q = q + self.step_s * dq
        return q, dq
