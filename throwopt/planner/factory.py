"""The planner as users get it: the agile arm with its shipped envelope table."""

from __future__ import annotations

from throwopt.model import RobotModel, load_model
from throwopt.planner.envelope import load_default_envelope
from throwopt.planner.solver import Planner, PlannerConfig

__all__ = ["default_planner"]


def default_planner(model: RobotModel | None = None, **config: object) -> Planner:
    """A :class:`Planner` on ``model`` (default: the agile arm) using the envelope shipped for
    that URDF, if any, to refuse requests beyond reach."""
    model = model or load_model()
    envelope = load_default_envelope(model.urdf_path)
    settings = PlannerConfig(envelope=envelope.as_table() if envelope else None, **config)  # type: ignore[arg-type]
    return Planner(model, settings)
