"""The reachable release speed as a function of direction, from a table of the envelope.

:func:`envelope_from_table` turns a grid of the fastest reachable speed (the planner's envelope,
:mod:`throwopt.planner.envelope`) into a function ``(azimuth_deg, elevation_deg) -> speed [m/s]``
that the planner uses to refuse throws beyond reach and the client's speed map to clip its
requests.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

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
    az_axis, el_axis = az.tolist(), el.tolist()
    rows = table.tolist()

    def envelope(azimuth: float, elevation: float) -> float:
        # bilinear on the clamped direction, in plain floats: it runs once per plan request
        # (SciPy's RegularGridInterpolator took 0.08 ms a call)
        i, wa = _cell(az_axis, float(azimuth))
        j, we = _cell(el_axis, float(elevation))
        low, high = rows[i], rows[i + 1]
        return (1.0 - wa) * ((1.0 - we) * low[j] + we * low[j + 1]) + wa * (
            (1.0 - we) * high[j] + we * high[j + 1]
        )

    # bilinear and clamped: no direction is slower than the slowest node (SpeedMap's uniform
    # ceiling reads this instead of searching the directions)
    envelope.node_speeds_mps = tuple(float(v) for v in table.reshape(-1))  # type: ignore[attr-defined]
    return envelope


def _cell(axis: list[float], value: float) -> tuple[int, float]:
    """The grid cell ``[axis[i], axis[i + 1]]`` holding ``value`` clamped to the axis, and the
    weight of its upper end."""
    value = min(max(value, axis[0]), axis[-1])
    i = min(max(bisect_right(axis, value) - 1, 0), len(axis) - 2)
    return i, (value - axis[i]) / (axis[i + 1] - axis[i])
