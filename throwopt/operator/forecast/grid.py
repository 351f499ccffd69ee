"""The speed-bell forecast, ``"grid"`` (the fallback when the arm samples cannot support the
``"chain"`` or ``"arm"`` forecast, e.g. only the hand is seen): the hand's speed profile as a
minimum-jerk bell, along a circular path.

* **Samples fitted:** the causal speed estimates of the frames in the last ``fit_window_s``
  before the forecast time, from the last speed minimum in that window (the onset of the rise).
* **Model:** minimum jerk (Flash & Hogan) along the hand's path on top of the wind-up's speed:
  ``v(t) = base + (V - base) * 16 tau^2 (1 - tau)^2`` with ``tau = (t - t0) / T`` in [0, 1].
* **Parameters fitted:** ``t0`` and ``T`` by a grid search (``T`` geometric in ``[min_duration_s,
  max_duration_s]``, 20 values; the current phase in [0.05, 0.75], 18 values), ``base`` and
  ``V`` by linear least squares per grid point (``V`` at least the fastest speed seen), a weak
  log-normal prior on ``T`` (``prior_duration_s``, ``grid_prior_weight``).
* **Path:** from the current hand position, the current direction of motion turning at the
  current curvature (``|v x a| / |v|^3``): a circular arc, capped at ``max_turn_deg``.
* **Limits:** its speed samples lag (a 30 ms causal window over a 40-100 ms rise) and a
  constant-curvature path turns too little (real throws turn faster and faster): speed errors
  up to +250 % on the synthetic set, real-pitch azimuths 9-105 deg off.
"""

from __future__ import annotations

import math

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.path import fast_phase_direction
from throwopt.operator.forecast.result import Forecast
from throwopt.operator.ring import SampleRing

__all__ = ["arc_path", "grid_forecast"]


def grid_forecast(config: DetectorConfig, history: SampleRing, t_now: float) -> Forecast:
    """The speed-bell forecast at ``t_now`` [s] (see the module docstring) from the detector's
    history ring (``t, speed, v xyz, a xyz, p xyz``, recording frame): the bell
    ``base + rise * 16 tau^2 (1 - tau)^2`` fitted over a 20 x 18 grid of (T, current phase)
    with (base, rise) by linear least squares and a log-normal prior on T (numpy, 0.4-0.7 ms;
    the reference of the kernel's ``call_grid``, which the detector runs: 20-40 us)."""
    hist = history.arrays(t_now - config.horizon_s)
    t_obs, s_obs = hist[0], hist[1]
    fit_mask = t_obs >= t_now - config.fit_window_s
    tf, sf = t_obs[fit_mask], s_obs[fit_mask]
    v_now = np.array([hist[2][-1], hist[3][-1], hist[4][-1]])
    a_now = np.array([hist[5][-1], hist[6][-1], hist[7][-1]])
    p_now = np.array([hist[8][-1], hist[9][-1], hist[10][-1]])
    speed_now = float(np.linalg.norm(v_now))
    k0 = int(np.argmin(sf)) if sf.size else 0
    tf, sf = tf[k0:], sf[k0:]
    durations = np.geomspace(config.min_duration_s, config.max_duration_s, 20)[:, None]
    phases = np.linspace(0.05, 0.75, 18)[None, :]
    t0_grid = t_now - phases * durations
    tau = (tf[None, None, :] - t0_grid[:, :, None]) / durations[:, :, None]
    inside = (tau > 0.0) & (tau < 1.0)
    g = np.where(inside, 16.0 * tau**2 * (1.0 - tau) ** 2, 0.0)
    n = float(max(tf.size, 1))
    sg = g.sum(axis=2)
    sgg = (g * g).sum(axis=2)
    ss = float(sf.sum())
    sgs = (g * sf[None, None, :]).sum(axis=2)
    det = n * sgg - sg * sg
    ok = det > 1e-12
    safe = np.where(ok, det, 1.0)
    rise = np.where(ok, (n * sgs - sg * ss) / safe, 0.0)
    base = np.clip(np.where(ok, (ss - rise * sg) / n, 0.0), 0.0, None)
    rise = np.maximum(rise, (float(sf.max()) if sf.size else 0.0) - base)
    resid = np.mean((sf[None, None, :] - base[:, :, None] - rise[:, :, None] * g) ** 2, axis=2)
    norm = max(speed_now, 1.0) ** 2
    prior = config.grid_prior_weight * np.log(durations / config.prior_duration_s) ** 2
    i, j = np.unravel_index(int(np.argmin(resid / norm + prior)), resid.shape)
    duration = float(durations[i, 0])
    t0_fit = float(t0_grid[i, j])
    peak = float(base[i, j] + rise[i, j])
    base_fit = float(base[i, j])
    dt = 1.0 / 400.0
    t_pred = t_now + np.arange(1, round(config.horizon_s / dt) + 1) * dt
    tau_p = np.clip((t_pred - t0_fit) / duration, 0.0, 1.0)
    tau_n = min(max((t_now - t0_fit) / duration, 0.0), 1.0)

    def arc(x: np.ndarray) -> np.ndarray:
        return 16.0 * (x**3 / 3.0 - x**4 / 2.0 + x**5 / 5.0)

    s_pred = (peak - base_fit) * duration * (arc(tau_p) - float(arc(np.array(tau_n))))
    s_pred = s_pred + base_fit * (t_pred - t_now)
    speed_pred = base_fit + (peak - base_fit) * 16.0 * tau_p**2 * (1.0 - tau_p) ** 2
    pos_pred = arc_path(p_now, v_now, a_now, s_pred, math.radians(config.max_turn_deg))
    t_all = np.concatenate([t_obs, t_pred])
    speed_all = np.concatenate([s_obs, speed_pred])
    pos_all = np.concatenate([np.column_stack(hist[8:11]), pos_pred])
    _, _, az, el = fast_phase_direction(t_all, pos_all, speed_all, config.fast_fraction)
    return Forecast(
        t_s=t_now,
        peak_speed_mps=peak,
        t_peak_s=t0_fit + 0.5 * duration,
        azimuth_deg=az,
        elevation_deg=el,
        method="min_jerk_grid",
        duration_s=duration,
        n_samples=int(tf.size),
    )


def arc_path(
    p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, s: np.ndarray, max_turn_rad: float
) -> np.ndarray:
    """The points at the arc lengths ``s`` [m] along the circle through ``p0`` tangent to ``v0``
    with the curvature of (``v0``, ``a0``) (the osculating circle); the curvature is capped so
    that the turn over ``s[-1]`` stays below ``max_turn_rad``."""
    total = float(s[-1]) if s.size else 0.0
    speed = float(np.linalg.norm(v0))
    if speed < 1e-9 or not s.size:
        return np.repeat(p0[None, :], len(s), axis=0)
    e = v0 / speed
    a_perp = a0 - float(np.dot(a0, e)) * e
    kappa = float(np.linalg.norm(a_perp)) / speed**2
    if not (kappa > 1e-9 and math.isfinite(kappa)):
        return p0[None, :] + s[:, None] * e[None, :]
    if kappa * abs(total) > max_turn_rad:
        kappa = max_turn_rad / abs(total)
    n = a_perp / np.linalg.norm(a_perp)
    phi = kappa * s
    return (
        p0[None, :]
        + (np.sin(phi) / kappa)[:, None] * e[None, :]
        + ((1.0 - np.cos(phi)) / kappa)[:, None] * n[None, :]
    )
