"""From the operator's hand speed to the robot's ball speed (the "agility" setting).

A human overhand throw moves the hand at 10-25 m/s at its peak; the arm's reachable release speed
is a fraction of that and depends on the direction. :class:`SpeedMap` converts the intent's
``peak_speed_mps`` (human hand) into the ball speed the robot plans for, in one of two documented
modes, then limits it to what the envelope says is reachable in that direction:

``faithful``
    ``speed = ratio * hand_speed`` (default ratio 0.35: a 20 m/s hand asks for a 7 m/s ball).
    Keeps the operator's proportions: twice as fast a hand asks for twice as fast a ball.
``enhanced``
    The operator's usual range ``[human_min_mps, human_max_mps]`` is stretched onto
    ``[enhanced_min_share, 1] * reachable``: the operator's fastest throws use the arm's full
    reach in that direction, the slowest still a useful share of it. Linear in hand speed.
    :meth:`SpeedMapping.for_profile` takes that range from an operator's profile: their slowest
    practice throw asks for ``enhanced_min_share`` of the reach, their fastest for all of it.

Then the **clip** against a ceiling (the envelope is injected: a callable or
:func:`throwopt.planner.reach.envelope_from_table`). With ``clip="soft"`` (the default) speeds
above ``knee * ceiling`` bend smoothly (value and slope continuous) towards the ceiling and never
reach it;
``clip="hard"`` is ``min(speed, ceiling)``. Finally the speed is at least ``min_speed_mps``.

The ceiling is ``margin`` times the envelope's **lowest** speed over all directions
(``ceiling="uniform"``, the default) or in the intent's own direction (``ceiling="direction"``).
Uniform keeps the order of the operators' speeds whatever they aim at: the robot's ball speed is
then one increasing function of the hand's speed. With a ceiling per direction a fast hand aimed
where the arm is weak (with a table of 7.0-8.5 m/s) is planned slower than a slower hand
aimed where it is strong; on the synthetic operators that alone turned the rank correlation of
hand and planned speeds down to 0.83 (seed 23) before any forecast error. The uniform ceiling
gives up the last few per cent of speed in the arm's strong directions for that (the shipped
table: 7.31-7.66 m/s).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from throwopt.errors import ConfigError, RequestError
from throwopt.operator.profile import OperatorProfile
from throwopt.planner.reach import ReachableSpeed

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["SpeedMap", "SpeedMapping"]

_MODES = ("faithful", "enhanced")
_CLIPS = ("soft", "hard")
_CEILINGS = ("uniform", "direction")

#: The directions (azimuth, elevation) [deg] the envelope's lowest speed is searched over; a table
#: envelope holds its edge values beyond its grid, and every grid node of the shipped table
#: (azimuth step 30, elevation step 15) lies on this 5-degree grid.
_DIRECTION_GRID_DEG = (np.arange(-90.0, 90.1, 5.0), np.arange(-90.0, 90.1, 5.0))


@dataclass(frozen=True, slots=True)
class SpeedMapping:
    """The tunable conversion; see the module docstring.

    Attributes:
        mode: ``"faithful"`` or ``"enhanced"``.
        ratio: Faithful mode's robot/human speed ratio.
        human_min_mps, human_max_mps: Enhanced mode's range of hand peak speeds [m/s].
        enhanced_min_share: Enhanced mode's share of the reachable speed at ``human_min_mps``.
        margin: Share of the envelope used as the ceiling (<= 1; the planner needs headroom).
        clip: ``"soft"`` or ``"hard"``.
        ceiling: ``"uniform"`` (the envelope's lowest speed, for every direction: keeps the order
            of the operators' speeds) or ``"direction"`` (the envelope in the intent's direction).
        knee: Soft clip: share of the ceiling where the bend starts (0 < knee < 1).
        min_speed_mps: The slowest throw planned [m/s].
    """

    mode: str = "faithful"
    ratio: float = 0.35
    human_min_mps: float = 4.0
    human_max_mps: float = 20.0
    enhanced_min_share: float = 0.4
    margin: float = 0.95
    clip: str = "soft"
    ceiling: str = "uniform"
    knee: float = 0.8
    min_speed_mps: float = 1.0

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ConfigError(f"mode={self.mode!r} must be one of {_MODES}")
        if self.clip not in _CLIPS:
            raise ConfigError(f"clip={self.clip!r} must be one of {_CLIPS}")
        if self.ceiling not in _CEILINGS:
            raise ConfigError(f"ceiling={self.ceiling!r} must be one of {_CEILINGS}")
        for name in ("ratio", "human_min_mps", "human_max_mps", "min_speed_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name}={value} must be a finite number > 0")
        if self.human_max_mps <= self.human_min_mps:
            raise ConfigError(
                f"human_max_mps={self.human_max_mps} must exceed human_min_mps={self.human_min_mps}"
            )
        for name, low, high in (
            ("enhanced_min_share", 0.0, 1.0),
            ("margin", 0.0, 1.0),
            ("knee", 0.0, 1.0),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and low < value <= high):
                raise ConfigError(f"{name}={value} must be in ({low}, {high}]")
        if self.knee >= 1.0:
            raise ConfigError(f"knee={self.knee} must be < 1")

    def for_profile(self, profile: OperatorProfile, *, min_span_mps: float = 1.0) -> SpeedMapping:
        """This mapping with the enhanced mode's range set to the operator's: from their
        slowest to their fastest practice throw's peak hand speed [m/s]. A range narrower than
        ``min_span_mps`` [m/s] (throws all alike) is widened about its centre to that, so that
        a slightly faster or slower throw does not jump across the whole reach."""
        low, high = profile.min_hand_speed_mps, profile.max_hand_speed_mps
        if high - low < min_span_mps:
            centre = 0.5 * (low + high)
            low, high = centre - 0.5 * min_span_mps, centre + 0.5 * min_span_mps
        low = max(low, 1e-3)
        return dataclasses.replace(self, human_min_mps=low, human_max_mps=high)


class SpeedMap:
    """Maps intent speeds to robot ball speeds for one envelope.

    Args:
        envelope: Reachable ball speed [m/s] per direction ``(azimuth_deg, elevation_deg)``.
        mapping: The conversion.

    Raises:
        ConfigError: with ``ceiling="uniform"``, an envelope that gives a non-finite or negative
            speed somewhere on the direction grid.
    """

    def __init__(self, envelope: ReachableSpeed, mapping: SpeedMapping | None = None) -> None:
        self.envelope = envelope
        self.mapping = mapping if mapping is not None else SpeedMapping()
        #: The envelope's lowest speed over the direction grid [m/s] (``ceiling="uniform"``;
        #: searched once here, not in the control loop), else None.
        self.lowest_mps: float | None = None
        if self.mapping.ceiling == "uniform":
            # a table's lowest value is its lowest node; any other callable is searched
            speeds = getattr(envelope, "node_speeds_mps", None) or [
                float(envelope(float(az), float(el)))
                for az in _DIRECTION_GRID_DEG[0]
                for el in _DIRECTION_GRID_DEG[1]
            ]
            if not all(math.isfinite(v) and v >= 0.0 for v in speeds):
                raise ConfigError(
                    "the envelope must give a finite speed >= 0 m/s in every direction"
                )
            self.lowest_mps = min(speeds)

    def raw_speed_mps(self, hand_speed_mps: float, reachable_mps: float) -> float:
        """The mode's speed before the clip [m/s]."""
        m = self.mapping
        if m.mode == "faithful":
            return m.ratio * hand_speed_mps
        share = (hand_speed_mps - m.human_min_mps) / (m.human_max_mps - m.human_min_mps)
        return reachable_mps * (m.enhanced_min_share + (1.0 - m.enhanced_min_share) * share)

    def ceiling_mps(self, azimuth_deg: float, elevation_deg: float) -> float:
        """The clip's ceiling for a direction [m/s]: ``margin`` times the envelope's lowest
        speed (``ceiling="uniform"``, never above the direction's own) or the direction's."""
        reachable = float(self.envelope(azimuth_deg, elevation_deg))
        if not (math.isfinite(reachable) and reachable >= 0.0):
            raise RequestError(
                f"the envelope gives {reachable} m/s for azimuth {azimuth_deg} deg, elevation "
                f"{elevation_deg} deg; a reachable speed must be finite and >= 0"
            )
        if self.lowest_mps is not None:
            reachable = min(reachable, self.lowest_mps)
        return self.mapping.margin * reachable

    def robot_speed_mps(
        self, hand_speed_mps: float, azimuth_deg: float, elevation_deg: float
    ) -> float:
        """The ball speed the robot plans for [m/s].

        Args:
            hand_speed_mps: The intent's peak hand speed (human scale) [m/s].
            azimuth_deg, elevation_deg: The intent's direction (base frame) [deg].

        Raises:
            RequestError: a non-finite or negative hand speed or direction.
        """
        for name, value in (
            ("hand_speed_mps", hand_speed_mps),
            ("azimuth_deg", azimuth_deg),
            ("elevation_deg", elevation_deg),
        ):
            if not math.isfinite(value):
                raise RequestError(f"{name}={value} must be finite")
        if hand_speed_mps < 0.0:
            raise RequestError(f"hand_speed_mps={hand_speed_mps} must be >= 0 m/s")
        m = self.mapping
        ceiling = self.ceiling_mps(azimuth_deg, elevation_deg)
        raw = self.raw_speed_mps(hand_speed_mps, ceiling / m.margin if m.margin > 0 else ceiling)
        clipped = self.clip(raw, ceiling)
        speed = max(clipped, min(m.min_speed_mps, ceiling))
        logger.debug(
            "hand %.2f m/s -> %s %.2f m/s -> clipped %.2f m/s (ceiling %.2f)",
            hand_speed_mps,
            m.mode,
            raw,
            speed,
            ceiling,
        )
        return speed

    def clip(self, speed_mps: float, ceiling_mps: float) -> float:
        """Limit ``speed_mps`` to ``ceiling_mps`` (soft or hard, see the module docstring)."""
        if ceiling_mps <= 0.0:
            return 0.0
        if self.mapping.clip == "hard":
            return min(speed_mps, ceiling_mps)
        knee_mps = self.mapping.knee * ceiling_mps
        if speed_mps <= knee_mps:
            return speed_mps
        room = ceiling_mps - knee_mps
        return knee_mps + room * (1.0 - math.exp(-(speed_mps - knee_mps) / room))
