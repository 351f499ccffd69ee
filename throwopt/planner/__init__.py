"""The throw planner: a torque-limited optimal throw, executable as 100 Hz MIT frames.

Problem -> solve -> solution: :class:`PlanRequest`, :meth:`Planner.solve`, :class:`Plan` with a
:class:`PlanStatus`. Building the optimisation problem is separate
(:func:`throwopt.planner.ocp.build_ocp`) so that tests can inspect it.

Why the release condition is "ball velocity along the pocket normal, head braking along it": the
lacrosse head's net holds the ball against the pocket and can pull it back only weakly
(:mod:`throwopt.sim.head`). The ball therefore leaves at the first instant the head decelerates
along the pocket normal harder than the net's retention, with the velocity the pocket had then,
and it leaves through the head's open face (its normal). A ball velocity not along the normal
would need the head's side walls to push it, so the release direction would depend on the walls.
The original system's "fingertip pointing along the throw" is the same idea for its head.
"""

from __future__ import annotations

from throwopt.planner.config import READY_POSE_RAD, PlannerConfig
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Frames, Plan, PlanStatus, Release
from throwopt.planner.samples import check_samples
from throwopt.planner.solver import Planner

__all__ = [
    "READY_POSE_RAD",
    "Frames",
    "Plan",
    "PlanRequest",
    "PlanStatus",
    "Planner",
    "PlannerConfig",
    "Release",
    "check_samples",
]
