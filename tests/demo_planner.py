"""A planner factory for the demo's planner service in tests: the plan double, no optimiser.

``throwopt serve planner --planner-factory demo_planner:DoublePlanner`` (with ``tests/`` on the
PYTHONPATH) serves :func:`plan_double.make_double_plan` plans: valid, checkable, physics-executed
swings that do not aim anywhere in particular. Tests only, never shipped.
"""

from __future__ import annotations

from plan_double import make_double_plan

from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan
from throwopt.robot.model import load_model


class DoublePlanner:
    """``solve(request)`` -> a :func:`make_double_plan` plan for ``request``."""

    def __init__(self) -> None:
        self.model = load_model()

    def solve(self, request: PlanRequest) -> Plan:
        return make_double_plan(self.model, request)
