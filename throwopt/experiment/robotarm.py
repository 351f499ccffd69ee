"""The arm of a robot configuration file as the lock-step experiment runs it.

``throwopt evaluate --robot``, ``throwopt simulate`` and the demo's experiment integrate the
file's arm (its URDF, joint limits and motor models) and run the client with the file's gains.
Their simulated motors are ideal ones, mounted +1 at zero on the codec's default table, so the
model they run takes the motors as mounted so
(:func:`throwopt.robot.robotfile.simulated_arm_model`): a real arm's directions and offsets
belong to its driver, not to the physics.
"""

from __future__ import annotations

import dataclasses

from throwopt.robot.model import RobotModel
from throwopt.robot.robotfile import RobotFile, simulated_arm_model
from throwopt.teleop.config import ClientConfig

__all__ = ["experiment_arm"]


def experiment_arm(
    robot: RobotFile, config: ClientConfig | None = None
) -> tuple[RobotModel, ClientConfig]:
    """The simulated arm's model of ``robot`` and ``config`` (default: the client's defaults)
    with ``robot``'s gains (module docstring)."""
    gains = robot.gains
    client = dataclasses.replace(
        config if config is not None else ClientConfig(),
        manual_kp_nm_rad=gains.manual_kp_nm_rad,
        manual_kd_nm_s_rad=gains.manual_kd_nm_s_rad,
        hold_kp_nm_rad=gains.hold_kp_nm_rad,
        hold_kd_nm_s_rad=gains.hold_kd_nm_s_rad,
    )
    return simulated_arm_model(robot.model), client
