"""Where the planner service gets its planners: the protocol a planner meets, the default
factory (one shared model, the shipped envelope table) and ``--planner-factory MODULE:CALLABLE``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Protocol

from throwopt.errors import ConfigError
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan

__all__ = ["PlannerLike", "default_planner_factory", "load_factory"]


class PlannerLike(Protocol):
    """What the service needs of a planner (``throwopt.planner.Planner``)."""

    def solve(self, request: PlanRequest) -> Plan: ...


def default_planner_factory(
    budget_clock: str = "wall", robot: str | None = None
) -> Callable[[], PlannerLike]:
    """``throwopt.planner.Planner`` on one shared, loaded model, with the shipped envelope table
    (requests beyond reach are answered ``infeasible`` at once), its deadlines counted by
    ``budget_clock`` (``PlannerConfig.budget_clock``: ``"wall"`` beside a robot). The model is
    the robot file ``robot``'s (its URDF, motor models and joint limits; ``None``: the embedded
    default), read here, before the service starts."""
    from throwopt.motors.bringup import check_motor_ranges
    from throwopt.planner.factory import default_planner
    from throwopt.robot.robotfile import robot_from_options

    model = check_motor_ranges(robot_from_options(robot)).model
    return lambda: default_planner(model, budget_clock=budget_clock)


def load_factory(spec: str) -> Callable[[], PlannerLike]:
    """``"package.module:callable"`` -> that callable (a planner factory)."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ConfigError(f"--planner-factory {spec!r} must look like package.module:callable")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(
            f"--planner-factory {spec!r}: cannot import {module_name}: {exc}"
        ) from exc
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ConfigError(f"--planner-factory {spec!r}: {attr} is not a callable of {module_name}")
    return factory  # type: ignore[no-any-return]
