"""throwopt: assisted teleoperated throwing with a 4-DoF AK80 arm.

Its parts, one subpackage each, from the bottom layer up: ``robot`` (the URDF model and its
symbolic dynamics); ``motors`` (the AK80 codec and driver), ``operator`` (recordings,
retargeting, throw detection and forecasts) and ``planner`` (the torque-limited throw); ``net``
(the Zenoh wire schema and plan client); ``teleop`` (the client core: blending, plan check, safe
state); ``sim`` (the simulated robot and the lock-step simulator); ``experiment``; ``services``
(the programs); ``benchmarks`` and ``cli``. See the README for the data flow and the contracts.
"""

from __future__ import annotations

import logging

from throwopt.errors import ThrowoptError
from throwopt.robot.model import RobotModel, load_model

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["RobotModel", "ThrowoptError", "load_model"]
__version__ = "0.1.0"
