"""The reachable release speed as a function of direction, from a table of the envelope.

:func:`envelope_from_table` turns a grid of the fastest reachable speed (the planner's envelope,
:mod:`throwopt.planner.envelope`) into a function ``(azimuth_deg, elevation_deg) -> speed [m/s]``
that the planner uses to refuse throws beyond reach and the client's speed map to clip its
requests.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import RegularGridInterpolator

from throwopt.errors import ConfigError

__all__ = ["ReachableSpeed", "envelope_from_table"]

#: Reachable ball speed [m/s] for a direction (azimuth_deg, elevation_deg).
ReachableSpeed = Callable[[float, float], float]


def envelope_from_table(
    azimuth_deg: ArrayLike, elevation_deg: ArrayLike, max_speed_mps: ArrayLike
) -> ReachableSpeed:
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

    # bilinear and clamped: no direction is slower than the slowest node (SpeedMap's uniform
    # ceiling reads this instead of searching the directions)
    envelope.node_speeds_mps = tuple(float(v) for v in table.reshape(-1))  # type: ignore[attr-defined]
    return envelope
