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

Then the **clip**: ``margin * envelope(azimuth, elevation)`` is the ceiling (the envelope is
injected: a callable or :func:`envelope_from_table`). With ``clip="soft"`` (the default) speeds
above ``knee * ceiling`` bend smoothly (value and slope continuous) towards the ceiling and never
reach it, so the order of the operators' speeds survives the clip; ``clip="hard"`` is
``min(speed, ceiling)``. Finally the speed is at least ``min_speed_mps``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import RegularGridInterpolator

from throwopt.errors import ConfigError, RequestError

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["Envelope", "SpeedMap", "SpeedMapping", "envelope_from_table"]

#: Reachable ball speed [m/s] for a direction (azimuth_deg, elevation_deg).
Envelope = Callable[[float, float], float]

_MODES = ("faithful", "enhanced")
_CLIPS = ("soft", "hard")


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
    knee: float = 0.8
    min_speed_mps: float = 1.0

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ConfigError(f"mode={self.mode!r} must be one of {_MODES}")
        if self.clip not in _CLIPS:
            raise ConfigError(f"clip={self.clip!r} must be one of {_CLIPS}")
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


class SpeedMap:
    """Maps intent speeds to robot ball speeds for one envelope.

    Args:
        envelope: Reachable ball speed [m/s] per direction ``(azimuth_deg, elevation_deg)``.
        mapping: The conversion.
    """

    def __init__(self, envelope: Envelope, mapping: SpeedMapping | None = None) -> None:
        self.envelope = envelope
        self.mapping = mapping if mapping is not None else SpeedMapping()

    def raw_speed_mps(self, hand_speed_mps: float, reachable_mps: float) -> float:
        """The mode's speed before the clip [m/s]."""
        m = self.mapping
        if m.mode == "faithful":
            return m.ratio * hand_speed_mps
        share = (hand_speed_mps - m.human_min_mps) / (m.human_max_mps - m.human_min_mps)
        return reachable_mps * (m.enhanced_min_share + (1.0 - m.enhanced_min_share) * share)

    def ceiling_mps(self, azimuth_deg: float, elevation_deg: float) -> float:
        """``margin * envelope`` for a direction [m/s]."""
        reachable = float(self.envelope(azimuth_deg, elevation_deg))
        if not (math.isfinite(reachable) and reachable >= 0.0):
            raise RequestError(
                f"the envelope gives {reachable} m/s for azimuth {azimuth_deg} deg, elevation "
                f"{elevation_deg} deg; a reachable speed must be finite and >= 0"
            )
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


def envelope_from_table(
    azimuth_deg: ArrayLike, elevation_deg: ArrayLike, max_speed_mps: ArrayLike
) -> Envelope:
    """A bilinear envelope from a grid: ``max_speed_mps[i, j]`` at ``(azimuth[i], elevation[j])``.

    Directions outside the grid take the nearest edge value.

    Raises:
        ConfigError: axes not increasing, wrong table shape, or a non-finite/negative speed.
    """
    az = np.asarray(azimuth_deg, dtype=float).reshape(-1)
    el = np.asarray(elevation_deg, dtype=float).reshape(-1)
    table = np.asarray(max_speed_mps, dtype=float)
    if table.shape != (az.size, el.size):
        raise ConfigError(f"max_speed_mps has shape {table.shape}, expected ({az.size}, {el.size})")
    for name, axis in (("azimuth_deg", az), ("elevation_deg", el)):
        if axis.size < 2 or np.any(np.diff(axis) <= 0.0):
            raise ConfigError(f"{name} must have at least 2 strictly increasing values")
    if not np.all(np.isfinite(table) & (table >= 0.0)):
        raise ConfigError("max_speed_mps must be finite and >= 0 m/s everywhere")
    interpolator = RegularGridInterpolator((az, el), table, method="linear")

    def envelope(azimuth: float, elevation: float) -> float:
        point = (
            float(np.clip(azimuth, az[0], az[-1])),
            float(np.clip(elevation, el[0], el[-1])),
        )
        return float(np.asarray(interpolator([point])).reshape(-1)[0])

    return envelope
