"""The planner's answer to the actuator and torque-limit questions of offline tuning
(``notebooks/torque_limits.ipynb``): the AK80-6/AK80-9 assignments ranked by the fastest throw
the planner makes with each.

The reach of an assignment is found as the envelope is
(:mod:`throwopt.planner.envelope_search`: the full-space SQP, bracket and bisection) in a few
directions; assignments are ranked by their slowest direction (the speed the arm can promise
everywhere, what the client's speed map clips at), then by the mean. Each distinct assignment
is a model with its own rotor inertia, so its dynamics are compiled once on a machine (about
10 s, then cached): :func:`~throwopt.experiment.tuning.sweep_actuators` (TOPP-RA, all 16 in a
few seconds) picks the few the planner is asked about.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

from throwopt.errors import ConfigError
from throwopt.planner.envelope import load_default_envelope
from throwopt.planner.envelope_search import (
    SearchSettings,
    search_direction,
    search_envelope,
    search_planner,
)
from throwopt.planner.reach import envelope_from_table
from throwopt.planner.solver import Planner
from throwopt.robot.model import RobotModel

__all__ = ["AssignmentReach", "envelope_table", "rank_assignments"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


def envelope_table(
    model: RobotModel,
    azimuth_deg: Sequence[float],
    elevation_deg: Sequence[float],
    *,
    settings: SearchSettings | None = None,
) -> tuple[tuple[tuple[float, ...], ...], str]:
    """The envelope of ``model`` on a grid, ``[azimuth][elevation]`` [m/s], and where it came
    from: ``"shipped"``, the cells of ``throwopt/data/envelope.json`` where that table holds
    for this model's limits (its digest, :func:`~throwopt.planner.envelope.model_digest`) and
    has every direction of the grid (the tests keep it equal to a search on the model); else
    ``"searched"`` (:func:`~throwopt.planner.envelope_search.search_envelope` with
    ``settings``)."""
    shipped = load_default_envelope(model.urdf_path, model=model)
    if shipped is not None:
        rows = [_index(shipped.azimuth_deg, a) for a in azimuth_deg]
        cols = [_index(shipped.elevation_deg, e) for e in elevation_deg]
        if None not in rows and None not in cols:
            table = shipped.max_speed_mps
            return tuple(tuple(table[i][j] for j in cols) for i in rows), "shipped"  # type: ignore[index]
    searched = search_envelope(model, list(azimuth_deg), list(elevation_deg), settings=settings)
    return searched.max_speed_mps, "searched"


def _index(grid: Sequence[float], value: float) -> int | None:
    for i, g in enumerate(grid):
        if abs(g - float(value)) < 1e-9:
            return i
    return None


@dataclass(frozen=True, slots=True)
class AssignmentReach:
    """The planner's fastest throws with one actuator per joint.

    Attributes:
        actuators: The actuator per joint, URDF order.
        model: The arm with these actuators (their peak torque, speed and rotor inertia).
        directions: ``(azimuth_deg, elevation_deg)`` pairs asked [deg].
        max_speed_mps: The fastest speed with a plan per direction [m/s].
    """

    actuators: tuple[str, ...]
    model: RobotModel
    directions: tuple[tuple[float, float], ...]
    max_speed_mps: tuple[float, ...]

    @property
    def min_speed_mps(self) -> float:
        """The slowest direction's reach [m/s]."""
        return min(self.max_speed_mps)

    @property
    def mean_speed_mps(self) -> float:
        """The mean reach over the directions [m/s]."""
        return sum(self.max_speed_mps) / len(self.max_speed_mps)

    @property
    def label(self) -> str:
        """The gear ratio per joint, e.g. ``"9/9/9/6"``."""
        return "/".join(name.rsplit("-", 1)[-1] for name in self.actuators)


def rank_assignments(
    model: RobotModel,
    choices: Sequence[Sequence[str]],
    directions: Sequence[tuple[float, float]],
    *,
    settings: SearchSettings | None = None,
    planners: dict[tuple[str, ...], Planner] | None = None,
) -> list[AssignmentReach]:
    """The planner's reach in ``directions`` for each actuator assignment in ``choices``, best
    first (by the slowest direction, then the mean).

    Args:
        model: The arm whose actuators are replaced.
        choices: Actuator names per joint for each assignment, e.g.
            ``[("AK80-9", "AK80-9", "AK80-9", "AK80-6")]``.
        directions: ``(azimuth_deg, elevation_deg)`` pairs [deg].
        settings: How each direction is searched (default :class:`SearchSettings`).
        planners: Filled with each assignment's planner (the envelope's,
            :func:`~throwopt.planner.envelope_search.search_planner`) for plans after the ranking.

    Raises:
        ConfigError: no choice or no direction.
        ModelError: an unknown actuator or a wrong count (:meth:`RobotModel.with_limits`).
    """
    if not choices or not directions:
        raise ConfigError("rank_assignments needs at least one choice and one direction")
    settings = settings or SearchSettings()
    shipped = load_default_envelope(model.urdf_path)
    # where each search starts: the URDF's reach there (a few probes from it), else [0, 14] m/s
    guess = None if shipped is None else envelope_from_table(*shipped.as_table())
    reaches = []
    for choice in choices:
        actuators = tuple(str(name) for name in choice)
        limited = model.with_limits(actuators=actuators)
        planner = search_planner(limited)
        if planners is not None:
            planners[actuators] = planner
        speeds = []
        for az, el in directions:
            start = None if guess is None else guess(float(az), float(el))
            speed, _ = search_direction(planner, float(az), float(el), start, settings)
            logger.info("%s az=%.0f el=%.0f: %.2f m/s", actuators, az, el, speed)
            speeds.append(speed)
        reaches.append(
            AssignmentReach(
                actuators=actuators,
                model=limited,
                directions=tuple((float(a), float(e)) for a, e in directions),
                max_speed_mps=tuple(speeds),
            )
        )
    return sorted(reaches, key=lambda r: (-r.min_speed_mps, -r.mean_speed_mps))
