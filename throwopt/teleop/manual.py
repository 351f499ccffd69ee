"""The manual command: the operator's retargeted pose as the arm's target, rate-limited.

A small state machine fed with retargeted joint angles and, once per tick, the tick's time and
the arm's measured position (:meth:`ManualCommand.step`):

* the retargeted angles pass the 1 Euro filter (``ClientConfig.manual_filter``) at the frame's
  own sample time, and become the target;
* the target stays ``limit_margin_rad`` inside the joint limits and at most
  ``manual_lead_max_rad`` from the measured arm;
* the command moves towards it by at most ``manual_velocity_share`` of the velocity limit per
  unit of time: a period's step per period, less for a tick that comes sooner than a period
  after the one before (two ticks close together after a stall of the loop each move only by
  the time between them), never more for a tick that runs late;
* its feed-forward is gravity compensation, with the ball while the arm holds it.

The command starts at ``initial_q_rad`` (or at its first target as it is). :meth:`hold` freezes
the target where the command is (no operator to follow); :meth:`resume` restarts the command
from a measured position.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from throwopt.operator.filters import OneEuroFilter
from throwopt.robot.model import RobotModel
from throwopt.teleop.blend import ManualTarget
from throwopt.teleop.config import ClientConfig

__all__ = ["ManualCommand"]


class ManualCommand:
    """The manual command of each tick (see the module docstring).

    Args:
        model: The robot model (limits, gravity with and without the ball).
        config: The client's settings (gains, rate, margins, filter, period).
        initial_q_rad: Where the command starts [rad]; ``None``: at its first target.
    """

    def __init__(
        self, model: RobotModel, config: ClientConfig, initial_q_rad: np.ndarray | None = None
    ) -> None:
        self.model = model
        self.config = config
        n = model.nv
        self.kp_nm_rad = np.asarray(config.manual_kp_nm_rad, dtype=float)
        self.kd_nm_s_rad = np.asarray(config.manual_kd_nm_s_rad, dtype=float)
        self._loaded = model.loaded_model()
        self._loaded_data = self._loaded.createData()
        self._unloaded_data = model.pin_model.createData()
        self._step_limit = config.manual_velocity_share * model.max_dq_rad_s * config.period_s
        self._q_target: np.ndarray | None = (
            None
            if initial_q_rad is None
            else np.clip(initial_q_rad, model.min_q_rad, model.max_q_rad)
        )
        self._q_manual: np.ndarray | None = (
            None if self._q_target is None else self._q_target.copy()
        )
        #: the command's velocity, and the time of the tick that made it [s]
        self._dq_manual = np.zeros(n)
        self._manual_s: float | None = None
        self._filter = None if config.manual_filter is None else OneEuroFilter(config.manual_filter)
        self.has_ball = True

    @property
    def q_rad(self) -> np.ndarray | None:
        """The position last commanded [rad]; ``None`` before the first tick without
        ``initial_q_rad``."""
        return self._q_manual

    def follow(self, q_rad: np.ndarray, t_s: float) -> None:
        """A frame's retargeted angles ``q_rad`` [rad], sampled at ``t_s`` (mocap clock) [s],
        through the filter: the new target."""
        self._q_target = q_rad if self._filter is None else self._filter(q_rad, t_s)

    def hold(self) -> None:
        """Freeze the target where the command is (the mocap stream is lost)."""
        if self._q_manual is not None:
            self._q_target = self._q_manual.copy()

    def reset_filter(self) -> None:
        """Start the filter afresh (the mocap stream restarted)."""
        if self._filter is not None:
            self._filter.reset()

    def release_ball(self) -> None:
        """The ball is gone: gravity compensation of the arm alone from now on."""
        self.has_ball = False

    def resume(self, q_rad: np.ndarray | None) -> None:
        """Restart the command from ``q_rad`` [rad] at rest (the safe state was cleared)."""
        self._q_manual = q_rad
        self._dq_manual = np.zeros(self.model.nv)

    def step(self, now_s: float, measured_q_rad: np.ndarray | None) -> ManualTarget:
        """This tick's manual command at ``now_s`` [s]: the target within the soft joint limits
        and the lead limit from ``measured_q_rad`` [rad] (the arm's measured position, if
        known), reached from the last command at ``manual_velocity_share`` of the velocity
        limit for the time since the last tick (at most ``period_s``)."""
        model = self.model
        n = model.nv
        previous = self._q_manual
        target = self._q_target
        if target is None:
            target = (
                measured_q_rad.copy()
                if measured_q_rad is not None
                else np.clip(np.zeros(n), model.min_q_rad, model.max_q_rad)
            )
            self._q_target = target
        margin = self.config.limit_margin_rad
        target = np.clip(target, model.min_q_rad + margin, model.max_q_rad - margin)
        lead = self.config.manual_lead_max_rad
        if lead is not None and measured_q_rad is not None:
            target = np.clip(target, measured_q_rad - lead, measured_q_rad + lead)
        period_s = self.config.period_s
        elapsed_s = period_s if self._manual_s is None else float(now_s) - self._manual_s
        self._manual_s = float(now_s)
        if previous is None:
            q = target
            dq = np.zeros(n)
        else:
            # a period's step per period, less for a tick sooner than that after the last one
            # (two ticks close together after a stall); snapped to 1 against rounding of now_s
            scale = 1.0 if elapsed_s >= period_s * (1.0 - 1e-6) else max(elapsed_s, 0.0) / period_s
            limit = self._step_limit * scale
            step = np.clip(target - previous, -limit, limit)
            q = previous + step
            # its velocity over the time it took; a tick at the same instant keeps the last one
            dq = step / (scale * period_s) if scale > 1e-6 else self._dq_manual.copy()
        self._q_manual = q
        self._dq_manual = dq
        return ManualTarget(q, dq, self.gravity_nm(q), self.kp_nm_rad, self.kd_nm_s_rad)

    def gravity_nm(self, q_rad: np.ndarray) -> np.ndarray:
        """Gravity compensation at ``q_rad`` [N m], with the ball while the arm holds it."""
        if self.has_ball:
            tau = pin.computeGeneralizedGravity(self._loaded, self._loaded_data, q_rad)
        else:
            tau = pin.computeGeneralizedGravity(self.model.pin_model, self._unloaded_data, q_rad)
        return np.array(tau)
