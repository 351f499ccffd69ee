"""The baseline forecast: the hand's current causal position, velocity and acceleration
extrapolated at constant acceleration over the forecast horizon (2.5 ms samples, vectorised),
and the same figures read off that path as off every forecast's."""

from __future__ import annotations

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.path import fast_phase_direction
from throwopt.operator.forecast.result import Forecast
from throwopt.operator.ring import SampleRing

__all__ = ["baseline_forecast", "constant_acceleration_forecast"]


def baseline_forecast(config: DetectorConfig, history: SampleRing, t_now: float) -> Forecast:
    """:func:`constant_acceleration_forecast` from the newest entry of the detector's history
    ring (``t, speed, v xyz, a xyz, p xyz``, recording frame) at ``t_now`` [s], with the
    entries of the last ``horizon_s`` as the observed past."""
    cols = history.columns
    last = history.index(0)
    rows = history.slots_since(t_now - config.horizon_s)
    observed = [[cols[k][i] for i in rows] if k in (0, 1, 8, 9, 10) else [] for k in range(11)]
    return constant_acceleration_forecast(
        t_now,
        (cols[8][last], cols[9][last], cols[10][last]),
        (cols[2][last], cols[3][last], cols[4][last]),
        (cols[5][last], cols[6][last], cols[7][last]),
        observed,
        config,
    )


def constant_acceleration_forecast(
    t_now: float,
    position_m: tuple[float, float, float],
    velocity_mps: tuple[float, float, float],
    acceleration_mps2: tuple[float, float, float],
    observed: list[list[float]],
    config: DetectorConfig,
) -> Forecast:
    """The baseline: extrapolate at constant acceleration for ``config.horizon_s``.

    Args:
        t_now: Forecast time [s].
        position_m, velocity_mps, acceleration_mps2: The hand's current causal state
            (recording frame).
        observed: The detector's history columns (t, speed, v, a, p) for the observed past,
            oldest first.
        config: Horizon and fast-phase fraction.

    The predicted peak speed is the largest extrapolated speed within the horizon (for an
    accelerating hand, the speed at the horizon), the direction is that of the displacement over
    the predicted fast phase (observed and extrapolated samples, 2.5 ms apart).
    """
    dt = 0.0025
    h = np.arange(1, round(config.horizon_s / dt) + 1) * dt
    p0 = np.asarray(position_m, dtype=float)
    v0 = np.asarray(velocity_mps, dtype=float)
    a0 = np.asarray(acceleration_mps2, dtype=float)
    vel = v0[None, :] + h[:, None] * a0[None, :]
    times = np.concatenate((np.asarray(observed[0], dtype=float), t_now + h))
    speed = np.concatenate(
        (np.asarray(observed[1], dtype=float), np.sqrt(np.einsum("ij,ij->i", vel, vel)))
    )
    pos = np.concatenate(
        (
            np.column_stack([np.asarray(observed[k], dtype=float) for k in (8, 9, 10)]),
            p0[None, :] + h[:, None] * v0[None, :] + (0.5 * h * h)[:, None] * a0[None, :],
        )
    )
    peak, t_peak, azimuth, elevation = fast_phase_direction(times, pos, speed, config.fast_fraction)
    return Forecast(t_now, peak, t_peak, azimuth, elevation, method="constant_acceleration")
