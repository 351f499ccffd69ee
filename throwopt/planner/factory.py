"""The planner as users get it: the agile arm with its shipped envelope and warm-start tables."""

from __future__ import annotations

import dataclasses
import logging

from throwopt.planner.config import PlannerConfig
from throwopt.planner.envelope import load_default_envelope, model_digest
from throwopt.planner.nearstart import load_near_starts
from throwopt.planner.solver import Planner
from throwopt.planner.warmstart import (
    DEFAULT_MOVING_WARMSTART_PATH,
    load_default_warmstart,
    settings_digest,
)
from throwopt.robot.model import RobotModel, load_model

logger = logging.getLogger(__name__)

__all__ = ["default_planner", "default_warmstart_settings"]


def default_warmstart_settings(config: PlannerConfig, agility: float = 0.5) -> str:
    """The digest of the OCP settings the default warm-start table is made for (the default
    agility's discretisation)."""
    slow, fast = config.n_throw_by_agility
    n_throw = int(round(slow + (fast - slow) * agility))
    return settings_digest(
        dataclasses.replace(config.settings, n_throw=n_throw, n_brake=config.n_brake)
    )


def default_planner(model: RobotModel | None = None, **config: object) -> Planner:
    """A :class:`Planner` on ``model`` (default: the agile arm) using the tables shipped for that
    URDF and the model's limits, if any: the envelope (to refuse requests beyond reach) and the
    warm starts (for the fast path: the rest and mid-throw tables, and the throws from starts
    further into the swing). Keyword arguments override :class:`PlannerConfig` fields
    (``envelope=None``: no envelope)."""
    model = model or load_model()
    envelope = load_default_envelope(model.urdf_path, model=model)
    shipped = {"envelope": envelope.as_table() if envelope else None}
    settings = PlannerConfig(**{**shipped, **config})  # type: ignore[arg-type]
    if settings.warmstart is None and settings.use_sqp:
        table = load_default_warmstart(model_digest(model), default_warmstart_settings(settings))
        if table is None:
            logger.warning("no warm-start table for this arm: the first plans take the slow path")
        settings = dataclasses.replace(settings, warmstart=table)
    if settings.warmstart_moving is None and settings.use_sqp:
        moving = load_default_warmstart(
            model_digest(model),
            settings_digest(
                dataclasses.replace(
                    settings.settings, n_throw=settings.n_throw_moving, n_brake=settings.n_brake
                )
            ),
            DEFAULT_MOVING_WARMSTART_PATH,
        )
        settings = dataclasses.replace(settings, warmstart_moving=moving)
    far = settings.n_throw_moving_far
    if settings.warmstart_near is None and settings.use_sqp and far is not None:
        near = load_near_starts(
            model_digest(model),
            settings_digest(
                dataclasses.replace(settings.settings, n_throw=far, n_brake=settings.n_brake)
            ),
        )
        settings = dataclasses.replace(settings, warmstart_near=near)
    return Planner(model, settings)
