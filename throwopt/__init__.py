"""throwopt: assisted teleoperated throwing with a 4-DoF AK80 arm.

The library: robot model, symbolic dynamics, planner, intent, retargeting, blending, AK80 codec,
simulation, evaluation and the CLI. See the README for the data flow and the contracts.
"""

from __future__ import annotations

import logging

from throwopt.errors import ThrowoptError
from throwopt.robot.model import RobotModel, load_model

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["RobotModel", "ThrowoptError", "load_model"]
__version__ = "0.1.0"
