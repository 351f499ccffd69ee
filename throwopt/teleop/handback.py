"""The hand-back trajectory: the automatic command after a plan's last frame.

Once a plan has run out, ``q_auto`` no longer comes from its frames: it follows an online Ruckig
trajectory from the plan's last commanded state to the *live* manual target, within the
hand-back's velocity, acceleration and jerk limits, while the blender lowers alpha to 0. The
trajectory's feed-forward torque comes from a torque model of the arm (``(q, dq, ddq) -> tau``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import ruckig

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["Feedforward", "HandbackTrajectory"]

#: A feed-forward model: (q [rad], dq [rad/s], ddq [rad/s^2]) -> joint torques [N m].
Feedforward = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class HandbackTrajectory:
    """An online Ruckig trajectory to a moving target (state kept between ticks).

    Args:
        max_velocity_rad_s: Velocity limit per joint [rad/s].
        max_accel_rad_s2: Acceleration limit of every joint [rad/s^2].
        max_jerk_rad_s3: Jerk limit of every joint [rad/s^3].
        period_s: The control period [s]: one :meth:`step` per tick.
        feedforward: Torque model of the arm, ``(q, dq, ddq) -> tau`` [N m]; ``None``: zero.
    """

    def __init__(
        self,
        max_velocity_rad_s: np.ndarray,
        *,
        max_accel_rad_s2: float,
        max_jerk_rad_s3: float,
        period_s: float,
        feedforward: Feedforward | None = None,
    ) -> None:
        self.max_velocity_rad_s = np.asarray(max_velocity_rad_s, dtype=float).reshape(-1)
        self.dof = int(self.max_velocity_rad_s.size)
        self.max_accel_rad_s2 = float(max_accel_rad_s2)
        self.max_jerk_rad_s3 = float(max_jerk_rad_s3)
        self._feedforward = feedforward
        self._otg = ruckig.Ruckig(self.dof, period_s)
        self._inp = ruckig.InputParameter(self.dof)
        self._out = ruckig.OutputParameter(self.dof)
        self._state: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def start(self, q_rad: np.ndarray, dq_rad_s: np.ndarray) -> None:
        """Start from the state ``(q_rad, dq_rad_s)`` [rad, rad/s], at zero acceleration."""
        inp = self._inp
        self._otg.reset()
        inp.current_position = q_rad.tolist()
        inp.current_velocity = dq_rad_s.tolist()
        inp.current_acceleration = [0.0] * self.dof
        inp.max_velocity = self.max_velocity_rad_s.tolist()
        inp.max_acceleration = [self.max_accel_rad_s2] * self.dof
        inp.max_jerk = [self.max_jerk_rad_s3] * self.dof
        self._state = (q_rad, dq_rad_s, np.zeros(self.dof))

    def reset(self) -> None:
        """Forget the trajectory (the blender is manual again)."""
        self._state = None

    def step(
        self, target_q_rad: np.ndarray, target_dq_rad_s: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One tick towards the target ``(target_q_rad, target_dq_rad_s)`` [rad, rad/s] (its
        velocity held to 0.9 of the limit): the position, velocity and feed-forward torque
        [rad, rad/s, N m]. Should Ruckig fail, the last position is held at rest (logged)."""
        inp = self._inp
        max_v = np.asarray(inp.max_velocity)
        inp.target_position = target_q_rad.tolist()
        inp.target_velocity = np.clip(target_dq_rad_s, -0.9 * max_v, 0.9 * max_v).tolist()
        inp.target_acceleration = [0.0] * self.dof
        result = self._otg.update(inp, self._out)
        if result in (ruckig.Result.Working, ruckig.Result.Finished):
            q = np.array(self._out.new_position)
            dq = np.array(self._out.new_velocity)
            ddq = np.array(self._out.new_acceleration)
            self._out.pass_to_input(inp)
        else:  # keep the last state rather than jump; alpha still falls
            logger.warning("Ruckig hand-back failed (%s); holding the auto command", result)
            q = self._state[0] if self._state is not None else target_q_rad
            dq = np.zeros(self.dof)
            ddq = np.zeros(self.dof)
        self._state = (q, dq, ddq)
        tau = (
            np.asarray(self._feedforward(q, dq, ddq), dtype=float)
            if self._feedforward is not None
            else np.zeros(self.dof)
        )
        return q, dq, tau
