"""A plan's motion for drawing and checking: the arm's points in 3D, the ball's flight, and each
1 ms sample's torque by Pinocchio's RNEA, independently of the planner.

Used by ``notebooks/plan_explorer.ipynb`` and ``notebooks/torque_limits.ipynb``; every function
is numeric and deterministic, the notebooks only call them and plot.
"""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin

from throwopt.errors import StateError
from throwopt.planner.result import Plan, Release
from throwopt.robot.config import GRAVITY_MPS2
from throwopt.robot.model import RobotModel

__all__ = ["arm_points", "ball_flight", "rnea_torques", "usable_plan"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


def usable_plan(plan: Plan) -> Plan:
    """``plan`` if a robot may execute it, else a :class:`StateError` with its status and
    message (a notebook stops there with the planner's reason)."""
    if not plan.status.is_usable or plan.release is None or plan.frames is None:
        raise StateError(f"the plan is {plan.status.value}: {plan.message}")
    return plan


def rnea_torques(model: RobotModel, plan: Plan) -> np.ndarray:
    """Each 1 ms sample's joint torque [N m] ``(N, n)``: Pinocchio's RNEA of the sample's
    ``q, dq, ddq`` on ``model`` (with the ball in the pocket until the release, without after).
    Independent of the planner's own torques (``Plan.tau_nm``)."""
    loaded = model.loaded_model()
    data_loaded, data_free = loaded.createData(), model.create_data()
    carried = plan.ball_carried()
    torques = np.empty_like(plan.q_rad)
    for i in range(plan.t_s.size):
        pm, data = (loaded, data_loaded) if carried[i] else (model.pin_model, data_free)
        torques[i] = pin.rnea(pm, data, plan.q_rad[i], plan.dq_rad_s[i], plan.ddq_rad_s2[i])
    return torques


def arm_points(model: RobotModel, q_rad: np.ndarray) -> np.ndarray:
    """The arm as a polyline per configuration: ``(N, J + 1, 3)`` positions [m, base frame] of
    each joint's origin (URDF order) and then the ball frame, for ``q_rad`` ``(N, nq)``."""
    q_all = np.atleast_2d(np.asarray(q_rad, dtype=float))
    if q_all.shape[1] != model.nq:
        raise StateError(f"q_rad has {q_all.shape[1]} columns; the arm has {model.nq} joints")
    data = model.create_data()
    points = np.empty((q_all.shape[0], model.pin_model.njoints, 3))
    for k, q in enumerate(q_all):
        pin.forwardKinematics(model.pin_model, data, q)
        pin.updateFramePlacements(model.pin_model, data)
        for j in range(1, model.pin_model.njoints):
            points[k, j - 1] = data.oMi[j].translation
        points[k, -1] = data.oMf[model.ball_frame_id].translation
    return points


def ball_flight(
    release: Release,
    *,
    floor_z_m: float,
    step_s: float = 0.005,
    max_duration_s: float = 3.0,
) -> np.ndarray:
    """The ball's ballistic flight from the release [m, base frame], ``(M, 3)``, every
    ``step_s`` until it falls below ``floor_z_m`` (the floor's height in the base frame, e.g.
    ``-model.arm.shoulder_height_m``) or ``max_duration_s`` has passed. No drag."""
    if not (np.isfinite(step_s) and step_s > 0 and np.isfinite(max_duration_s)):
        raise StateError(f"step_s={step_s} s and max_duration_s={max_duration_s} s must be > 0")
    t = np.arange(0.0, max_duration_s + step_s / 2, step_s)
    gravity = np.array([0.0, 0.0, -GRAVITY_MPS2])
    points = (
        release.ball_position_m[None, :]
        + t[:, None] * release.ball_velocity_mps[None, :]
        + 0.5 * t[:, None] ** 2 * gravity[None, :]
    )
    below = np.nonzero(points[:, 2] < floor_z_m)[0]
    return points if below.size == 0 else points[: below[0] + 1]
