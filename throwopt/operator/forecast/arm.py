"""The swing-twist forecast, ``"arm"`` (the chain's fallback when the arm does not move as one
chain on one clock): a minimum-jerk movement of the whole arm on one clock, mapped to the hand
through the operator's own arm.

* **Samples fitted:** as for ``"chain"``.
* **Coordinates:** per sample the upper arm's direction ``u`` and hinge axis ``y = u x f``
  (from the markers), written relative to the anchor as a *swing* (log map of ``u``: angle
  times unit tangent, 3 numbers) and a *twist* (the hinge's turn about ``u``, i.e. humeral
  rotation), and the elbow flexion ``theta``: 5 numbers, no use of the frame's axes.
* **Model, parameters, prediction:** as for ``"chain"`` on these five coordinates, on an
  ``arm_grid_size`` x ``arm_grid_size`` grid without zoom; the prediction maps swing, twist and
  flexion back to the hand.
* **Cost:** about 1.5-2 ms per forecast in numpy (this module, the reference); the detector
  runs the same forecast in the compiled kernel (``arm_kernel.c``, ``call_arm``: 30-45 us,
  equal to this to rounding, ``tests/test_forecast_fallback_kernel.py``).
* **Limits (measured by ``throwopt bench detect``):** a swing-twist path is not a joint chain's:
  on the synthetic operator the first forecast keeps a bias (speed ~ -10 %, azimuth ~ +4 deg)
  and meets 15 % / 5 deg on 30-60 % of the throws. On the real pitches its errors are smaller
  than the chain's, hence the fallback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.path import at_least_seen, fast_phase_direction, min_jerk
from throwopt.operator.forecast.result import Forecast
from throwopt.operator.ring import SampleRing

__all__ = [
    "ArmGrid",
    "arm_forecast",
    "arm_segments",
    "cross3",
    "rodrigues",
    "swing_twist",
    "swing_twist_inverse",
]


@dataclass(frozen=True, slots=True)
class ArmGrid:
    """The clock fit's grid, derived from a :class:`DetectorConfig` once.

    Attributes:
        durations: ``arm_grid_size`` durations ``T`` geometric in [``arm_min_duration_s``,
            ``arm_max_duration_s``], shape (n, 1) [s].
        onsets: The onsets relative to now, ``-phase * T`` for ``arm_grid_size`` phases in
            [0.02, 0.95], shape (n, n) [s].
    """

    durations: np.ndarray
    onsets: np.ndarray

    @classmethod
    def from_config(cls, config: DetectorConfig) -> ArmGrid:
        n = config.arm_grid_size
        durations = np.geomspace(config.arm_min_duration_s, config.arm_max_duration_s, n)[:, None]
        onsets = -np.linspace(0.02, 0.95, n)[None, :] * durations
        durations.setflags(write=False)
        onsets.setflags(write=False)
        return cls(durations, onsets)


def arm_forecast(
    config: DetectorConfig,
    grid: ArmGrid,
    arm: SampleRing,
    history: SampleRing,
    t_now: float,
) -> Forecast | None:
    """The swing-twist forecast at ``t_now`` [s] (see the module docstring) from the detector's
    arm ring (``t, shoulder, elbow, hand`` rows, recording frame) and history ring (column 1:
    the causal speed); None when the arm samples cannot support it (too few, a segment without
    length, a straight elbow at the anchor)."""
    data = arm.rows_since(t_now - config.arm_search_s)
    if data.shape[0] < 6:
        return None
    segments = arm_segments(data)
    if segments is None:
        return None
    t, shoulder, hand, upper_len, fore_len, u, f, flexion = segments
    k_anchor = int(np.argmax(flexion))
    keep = t >= t[k_anchor] - config.arm_pre_s
    hinge = cross3(u, f)
    hinge_len = np.linalg.norm(hinge, axis=1)
    # the hinge axis needs a bent elbow (sin 3 deg); straight-arm rows keep the last one
    bent = hinge_len > 0.05
    if not bent[k_anchor] or int(np.count_nonzero(keep)) < 4:
        return None
    hinge = np.where(bent[:, None], hinge / np.maximum(hinge_len, 1e-12)[:, None], np.nan)
    for k in range(1, len(hinge)):
        if not bent[k]:
            hinge[k] = hinge[k - 1]
    hinge[~np.isfinite(hinge[:, 0])] = hinge[k_anchor]
    u_a, y_a = u[k_anchor], hinge[k_anchor]
    swing, twist = swing_twist(u_a, y_a, u[keep], hinge[keep])
    sigma = config.arm_angle_sigma_rad
    targets = np.column_stack([swing, twist, flexion[keep]]) / sigma
    tt = t[keep] - t_now
    durations, t0 = grid.durations, grid.onsets
    g = min_jerk((tt[None, None, :] - t0[:, :, None]) / durations[:, :, None])
    g_mean = g.mean(axis=2)
    g_c = g - g_mean[:, :, None]
    var = np.einsum("abn,abn->ab", g_c, g_c)
    y_mean = targets.mean(axis=0)
    y_c = targets - y_mean
    cov = np.einsum("abn,nk->abk", g_c, y_c)
    ok = var > 1e-9
    safe = np.where(ok, var, 1.0)
    amp = cov / safe[:, :, None]
    ssr = float(np.sum(y_c * y_c)) - np.sum(cov * cov, axis=2) / safe
    off = y_mean[None, None, :] - amp * g_mean[:, :, None]
    end_deg = np.degrees((off[:, :, 4] + amp[:, :, 4]) * sigma)
    cost = (
        ssr
        + ((end_deg - config.arm_elbow_end_deg) / config.arm_elbow_end_sigma_deg) ** 2
        + (np.log(durations / config.arm_prior_duration_s) / config.arm_log_duration_sigma) ** 2
    )
    cost = np.where(ok, cost, np.inf)
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    duration, onset = float(durations[i, 0]), float(t0[i, j])
    # the prediction: every 2.5 ms from the first fitted sample to the horizon
    dt = 0.0025
    tg = np.arange(math.floor(tt[0] / dt), round(config.horizon_s / dt) + 1) * dt
    progress = min_jerk((tg - onset) / duration)[:, None]
    pred = (off[i, j][None, :] + amp[i, j][None, :] * progress) * sigma
    u_p, hinge_p = swing_twist_inverse(u_a, y_a, pred[:, :3], pred[:, 3])
    theta = pred[:, 4]
    normal = cross3(u_p, hinge_p)
    f_p = np.cos(theta)[:, None] * u_p - np.sin(theta)[:, None] * normal
    recent = tt >= -0.03
    s_kept = shoulder[keep]
    drift = np.zeros(3)
    if int(np.count_nonzero(recent)) >= 2:
        x = tt[recent] - tt[recent].mean()
        if float(x @ x) > 0.0:
            drift = x @ (s_kept[recent] - s_kept[recent].mean(axis=0)) / float(x @ x)
    hand_p = (
        shoulder[-1][None, :]
        + tg[:, None] * drift[None, :]
        + float(np.median(upper_len)) * u_p
        + float(np.median(fore_len)) * f_p
    )
    k_now = int(np.argmin(np.abs(tg)))
    hand_p = hand_p + (hand[-1] - hand_p[k_now])[None, :]
    speed_p = np.linalg.norm(np.gradient(hand_p, tg, axis=0), axis=1)
    peak, t_peak, az, el = fast_phase_direction(tg + t_now, hand_p, speed_p, config.fast_fraction)
    peak = at_least_seen(history, peak, float(t[k_anchor]))
    return Forecast(
        t_s=t_now,
        peak_speed_mps=peak,
        t_peak_s=t_peak,
        azimuth_deg=az,
        elevation_deg=el,
        method="arm_min_jerk",
        duration_s=duration,
        n_samples=int(tt.size),
    )


def arm_segments(
    data: np.ndarray,
) -> tuple[np.ndarray, ...] | None:
    """From rows ``[t, shoulder xyz, elbow xyz, hand xyz]``: ``(t, shoulder, hand, upper_len,
    fore_len, upper_dir, fore_dir, flexion_rad)``; ``None`` if a segment has no length."""
    t = data[:, 0]
    shoulder, elbow, hand = data[:, 1:4], data[:, 4:7], data[:, 7:10]
    upper = elbow - shoulder
    fore = hand - elbow
    upper_len = np.linalg.norm(upper, axis=1)
    fore_len = np.linalg.norm(fore, axis=1)
    if np.any(upper_len < 1e-6) or np.any(fore_len < 1e-6):
        return None
    u = upper / upper_len[:, None]
    f = fore / fore_len[:, None]
    flexion = np.arccos(np.clip(np.sum(u * f, axis=1), -1.0, 1.0))
    return t, shoulder, hand, upper_len, fore_len, u, f, flexion


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (numpy's ``cross`` costs ~20 us a call)."""
    a = np.broadcast_to(a, np.broadcast_shapes(a.shape, b.shape))
    b = np.broadcast_to(b, a.shape)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def rodrigues(vectors: np.ndarray, axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Each row of ``vectors`` turned about the unit row of ``axes`` by ``angles`` [rad]
    (Rodrigues; scipy's ``Rotation.from_rotvec(...).apply`` agrees to 1e-15 but takes 1.7x as
    long on a forecast's 60 rows)."""
    c = np.cos(angles)[:, None]
    s = np.sin(angles)[:, None]
    along = np.sum(axes * vectors, axis=1)[:, None] * axes
    return vectors * c + cross3(axes, vectors) * s + along * (1.0 - c)


def swing_twist(
    u_a: np.ndarray, y_a: np.ndarray, u: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The upper arm's orientation relative to the anchor (direction ``u_a``, hinge ``y_a``) as
    a swing (log map of the directions ``u`` about ``u_a``: rotation angle times the unit
    tangent, (n, 3)) and a twist (the hinge's turn about ``u`` relative to ``y_a`` carried
    along the swing, unwrapped, (n,)) [rad]."""
    c = np.clip(u @ u_a, -1.0, 1.0)
    perp = u - c[:, None] * u_a[None, :]
    s = np.linalg.norm(perp, axis=1)
    angle = np.arctan2(s, c)
    moving = s > 1e-12
    tangent = np.where(moving[:, None], perp / np.maximum(s, 1e-12)[:, None], 0.0)
    swing = tangent * angle[:, None]
    axes = cross3(np.broadcast_to(u_a, u.shape), tangent)
    carried = np.where(
        moving[:, None], rodrigues(np.broadcast_to(y_a, u.shape), axes, angle), y_a[None, :]
    )
    twist = np.arctan2(np.sum(cross3(carried, y) * u, axis=1), np.sum(carried * y, axis=1))
    return swing, np.unwrap(twist)


def swing_twist_inverse(
    u_a: np.ndarray, y_a: np.ndarray, swing: np.ndarray, twist: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Directions and hinge axes (n, 3) from :func:`swing_twist`'s swing and twist."""
    swing = swing - (swing @ u_a)[:, None] * u_a[None, :]
    angle = np.linalg.norm(swing, axis=1)
    moving = angle > 1e-12
    tangent = np.where(moving[:, None], swing / np.maximum(angle, 1e-12)[:, None], 0.0)
    u = np.cos(angle)[:, None] * u_a[None, :] + np.sin(angle)[:, None] * tangent
    axes = cross3(np.broadcast_to(u_a, swing.shape), tangent)
    carried = np.where(
        moving[:, None],
        rodrigues(np.broadcast_to(y_a, swing.shape), axes, angle),
        y_a[None, :],
    )
    return u, rodrigues(carried, u, twist)
