"""The hand-path forecast, ``"line_min_jerk"``: the hand moving along a straight or bowed line on
one minimum-jerk clock (the Cartesian-path throws of operators who aim the hand rather than
swing the joints), ``p(t) = a + b m + c m^2`` with ``m = m((t - onset) / T)`` the minimum-jerk
progress (``c = 0``: a straight line from ``a`` to ``a + b``; ``c`` bows it).

* **Samples:** the causal hand positions of the detector's history since the hand was last
  slower than ``line_start_fraction`` of its current speed (nearly still: the start of this
  movement), at most ``arm_search_s`` back. Where the path since then is not one smooth line
  (RMS residual above ``line_max_rms_m``: the trunk carried the hand, or a wind-up flowed
  into the throw), the fit is made again from where the hand was last slower than
  ``line_restart_fraction`` of its speed, and that one is returned.
* **Fit:** ``T`` and the phase ``-onset / T`` on the chain's grid and zooms
  (:class:`~throwopt.operator.forecast.chain.ChainGrid`); per grid point ``a``, ``b``, ``c``
  by linear least squares (closed form) with a ridge prior ``c ~ N(0, line_bow_sigma_m)``.
  The cost: the squared residuals over ``line_position_sigma_m`` squared, the chain's prior on
  ``ln T`` (``arm_prior_duration_s``, ``arm_log_duration_sigma``) and, with the arm's markers,
  a prior on the path's end: its distance from the shoulder is that of the arm with the elbow
  flexed ``arm_elbow_end_deg`` (+- the distance at ``arm_elbow_end_sigma_deg`` more flexion),
  the chain's elbow-end prior in Cartesian form. Early in the movement the observed stretch
  fits a bell that peaks now as well as one that peaks later; the end prior says how far the
  hand can still go. Its RMS residual [m] says how well a smooth line describes the path.
* **Prediction:** the path every 2.5 ms from the first sample to the end of the movement:
  the peak speed (at least the fastest speed already seen), its time and the direction of the
  displacement over the fast phase (speed >= ``fast_fraction`` of the peak; the truth's
  definition). On a straight line that is ``1.875 |b| / T`` at ``onset + T / 2`` along ``b``.

The chain's fallback (where the chain's fit fails, is missing or puts the peak behind a hand
still at its fastest and speeding up) chooses it when its residual is below ``line_max_rms_m``
(:mod:`throwopt.operator.forecast.forecaster`). This module is the reference (about 1-2 ms:
two grid fits when the bow is asked for); the detector runs the same fit in the compiled kernel
(:mod:`throwopt.operator.forecast.kernel`, ``call_line``: 10-25 us, equal to this to rounding,
``tests/test_forecast_fallback_kernel.py``).
"""

from __future__ import annotations

import math

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.chain import ChainGrid
from throwopt.operator.forecast.path import at_least_seen, fast_phase_direction, min_jerk
from throwopt.operator.forecast.result import Forecast
from throwopt.operator.ring import SampleRing

__all__ = ["PathFit", "fit_path", "line_forecast", "reach_prior_m"]

#: Time step of the predicted path [s].
_STEP_S = 0.0025
#: The fewest samples of a movement the path is fitted to (the bow's F test needs 4).
_MIN_SAMPLES = 4


class PathFit:
    """A fitted hand path: ``p(t) = start + move m + bow m^2`` on the clock (``duration`` [s],
    ``onset`` [s] relative to the last sample), and the fit's RMS residual ``rms_m`` [m]."""

    __slots__ = ("bow", "duration", "move", "onset", "rms_m", "start")

    def __init__(
        self,
        duration: float,
        onset: float,
        start: np.ndarray,
        move: np.ndarray,
        bow: np.ndarray,
        rms_m: float,
    ) -> None:
        self.duration = duration
        self.onset = onset
        self.start = start
        self.move = move
        self.bow = bow
        self.rms_m = rms_m


def reach_prior_m(config: DetectorConfig, upper_m: float, fore_m: float) -> tuple[float, float]:
    """The hand's distance from the shoulder at the end of a throw [m] and its spread [m]: the
    arm of segments ``upper_m``, ``fore_m`` with the elbow flexed ``arm_elbow_end_deg``; the
    spread is the distance lost by ``arm_elbow_end_sigma_deg`` more flexion."""

    def reach(flexion_deg: float) -> float:
        c = math.cos(math.radians(flexion_deg))
        return math.sqrt(upper_m * upper_m + fore_m * fore_m + 2.0 * upper_m * fore_m * c)

    mean = reach(config.arm_elbow_end_deg)
    spread = mean - reach(config.arm_elbow_end_deg + config.arm_elbow_end_sigma_deg)
    return mean, max(spread, 1e-3)


def fit_path(
    config: DetectorConfig,
    grid: ChainGrid,
    tt: np.ndarray,
    position: np.ndarray,
    end_prior: tuple[np.ndarray, float, float] | None,
) -> PathFit:
    """The hand path of the module docstring fitted to ``position`` (n, 3) [m] sampled at
    ``tt`` [s] (relative to now); ``end_prior``: ``(shoulder xyz [m], distance [m], spread
    [m])`` of the path's end, or None. A straight line first; the bowed path when, at the
    straight line's clock, its bow explains the residual: the F statistic of the three bow
    coefficients is at least ``line_bow_min_f`` (a straight path's bow fits noise, and an
    unneeded bow turns the forecast direction)."""
    straight = _fit_path(config, grid, tt, position, end_prior, math.inf)
    if not config.line_bow_sigma_m > 0.0:
        return straight
    n = tt.size
    if 3 * n <= 9:
        return straight
    m = min_jerk((tt - straight.onset) / straight.duration)
    basis = np.stack([np.ones(n), m, m * m], axis=1)
    coef, *_ = np.linalg.lstsq(basis, position, rcond=None)
    ssr_bowed = float(np.sum((position - basis @ coef) ** 2))
    ssr_straight = straight.rms_m**2 * position.size
    if not ssr_bowed > 0.0:
        return straight
    f_stat = ((ssr_straight - ssr_bowed) / 3.0) / (ssr_bowed / (3 * n - 9))
    if f_stat < config.line_bow_min_f:
        return straight
    ridge = (config.line_position_sigma_m / config.line_bow_sigma_m) ** 2
    return _fit_path(config, grid, tt, position, end_prior, ridge)


def _fit_path(
    config: DetectorConfig,
    grid: ChainGrid,
    tt: np.ndarray,
    position: np.ndarray,
    end_prior: tuple[np.ndarray, float, float] | None,
    ridge: float,
) -> PathFit:
    """:func:`fit_path` with the bow's ridge weight ``ridge`` (in the scaled positions'
    units; inf: a straight line)."""
    sigma = config.line_position_sigma_m
    y = position / sigma
    n = tt.size
    inv_n = 1.0 / n
    y_mean = y.sum(axis=0) * inv_n
    y_c = y - y_mean
    sst = float(np.einsum("ij,ij->", y_c, y_c))
    log_prior = math.log(config.arm_prior_duration_s)
    log_sigma = config.arm_log_duration_sigma

    def costs(lt: np.ndarray, ph: np.ndarray) -> tuple[np.ndarray, ...]:
        x = np.exp(-lt)[:, None] * tt[None, :] + ph[:, None]
        np.clip(x, 0.0, 1.0, out=x)
        g = x * x * x * (10.0 + x * (6.0 * x - 15.0))
        h = g * g
        g_mean = g.sum(axis=1) * inv_n
        h_mean = h.sum(axis=1) * inv_n
        g -= g_mean[:, None]
        h -= h_mean[:, None]
        s_gg = np.einsum("ij,ij->i", g, g)
        s_gh = np.einsum("ij,ij->i", g, h)
        s_hh = np.einsum("ij,ij->i", h, h) + (ridge if math.isfinite(ridge) else 0.0)
        r_g = g @ y_c  # (k, 3)
        r_h = h @ y_c
        if math.isfinite(ridge):
            det = s_gg * s_hh - s_gh * s_gh
            ok = (s_gg > 1e-9) & (det > 1e-12 * np.maximum(s_gg * s_hh, 1e-300))
            inv = 1.0 / np.where(ok, det, 1.0)
            b = (s_hh[:, None] * r_g - s_gh[:, None] * r_h) * inv[:, None]
            c = (s_gg[:, None] * r_h - s_gh[:, None] * r_g) * inv[:, None]
        else:
            ok = s_gg > 1e-9
            b = r_g / np.where(ok, s_gg, 1.0)[:, None]
            c = np.zeros_like(b)
        # residual: sst - 2 beta.r + beta' S beta (the ridge term excluded)
        s_hh_data = s_hh - (ridge if math.isfinite(ridge) else 0.0)
        fitted = (
            np.einsum("ij,ij->i", b, b) * s_gg
            + 2.0 * np.einsum("ij,ij->i", b, c) * s_gh
            + np.einsum("ij,ij->i", c, c) * s_hh_data
        )
        ssr = sst - 2.0 * (np.einsum("ij,ij->i", b, r_g) + np.einsum("ij,ij->i", c, r_h)) + fitted
        start = y_mean[None, :] - b * g_mean[:, None] - c * h_mean[:, None]
        cost = ssr + ((lt - log_prior) / log_sigma) ** 2
        if math.isfinite(ridge):
            cost = cost + ridge * np.einsum("ij,ij->i", c, c)
        if end_prior is not None:
            shoulder, distance, spread = end_prior
            end = (start + b + c) * sigma - shoulder[None, :]
            reach = np.sqrt(np.einsum("ij,ij->i", end, end))
            cost = cost + ((reach - distance) / spread) ** 2
        cost[~ok | (ph < 0.0) | (ph > 1.0)] = np.inf
        return cost, ssr, start, b, c

    best = (math.inf, 0.0, 0.0, y_mean, np.zeros(3), np.zeros(3), sst)
    spread = np.linspace(-1.0, 1.0, 7)
    log_step, phase_step = grid.log_step, grid.phase_step
    for level in range(config.chain_zoom_steps + 1):
        if level == 0:
            lt, ph = grid.grid_log_durations, grid.grid_phases
        else:
            lt = (best[1] + log_step * spread)[:, None].repeat(7, axis=1).ravel()
            ph = np.clip(best[2] + phase_step * spread, 0.0, 1.0)[None, :].repeat(7, axis=0)
            ph = ph.ravel()
            log_step /= 3.0
            phase_step /= 3.0
        cost, ssr, start, b, c = costs(lt, ph)
        k = int(np.argmin(cost))
        if cost[k] < best[0]:
            best = (float(cost[k]), float(lt[k]), float(ph[k]), start[k], b[k], c[k], float(ssr[k]))
    _, log_duration, phase, start, move, bow, ssr_best = best
    duration = math.exp(log_duration)
    rms_m = sigma * math.sqrt(max(ssr_best, 0.0) / position.size)
    return PathFit(duration, -phase * duration, start * sigma, move * sigma, bow * sigma, rms_m)


def _end_prior(
    arm: SampleRing | None, config: DetectorConfig, since_s: float
) -> tuple[np.ndarray, float, float] | None:
    """The path-end prior from the arm ring's rows since ``since_s`` (the segment lengths'
    means, the latest shoulder), or None without arm rows."""
    if arm is None or arm.count == 0:
        return None
    rows = arm.rows_since(since_s)
    if rows.shape[0] == 0:
        return None
    upper = rows[:, 4:7] - rows[:, 1:4]
    fore = rows[:, 7:10] - rows[:, 4:7]
    upper_m = float(np.mean(np.sqrt(np.einsum("ij,ij->i", upper, upper))))
    fore_m = float(np.mean(np.sqrt(np.einsum("ij,ij->i", fore, fore))))
    if not (upper_m > 1e-3 and fore_m > 1e-3):
        return None
    distance, spread = reach_prior_m(config, upper_m, fore_m)
    return rows[-1, 1:4].copy(), distance, spread


def line_forecast(
    config: DetectorConfig,
    grid: ChainGrid,
    history: SampleRing,
    t_now: float,
    arm: SampleRing | None = None,
) -> tuple[Forecast, float] | None:
    """The hand-path forecast at ``t_now`` [s] and its fit's RMS residual [m], from the
    detector's history ring (``t, speed, v xyz, a xyz, p xyz`` rows, recording frame) and, for
    the path-end prior, its arm ring (``t, shoulder, elbow, hand`` rows; None: no end prior);
    None with fewer than ``line_min_samples`` samples of the movement, unless at least 4 span
    ``line_min_span_s``. Fitted from ``line_start_fraction``'s start, and again from
    ``line_restart_fraction``'s (a later one) when that fit's residual is above
    ``line_max_rms_m``: the second when it can be made."""
    rows = history.rows_since(t_now - config.arm_search_s)
    if rows.shape[0] < _MIN_SAMPLES:
        return None
    end_prior = _end_prior(arm, config, t_now - config.arm_search_s)
    first = _movement_start(rows, config.line_start_fraction)
    found = _attempt(config, grid, history, rows, t_now, end_prior, first)
    if found is None or not found[1] > config.line_max_rms_m:
        return found
    later = _movement_start(rows, config.line_restart_fraction)
    if later <= first:
        return found  # the same movement: nothing new to fit
    again = _attempt(config, grid, history, rows, t_now, end_prior, later)
    return again if again is not None else found


def _movement_start(rows: np.ndarray, fraction: float) -> int:
    """The row the movement starts at: the last slower than ``fraction`` of the newest speed
    (0 when none is)."""
    slow = np.flatnonzero(rows[:, 1] < fraction * rows[-1, 1])
    return int(slow[-1]) if slow.size else 0


def _attempt(
    config: DetectorConfig,
    grid: ChainGrid,
    history: SampleRing,
    rows: np.ndarray,
    t_now: float,
    end_prior: tuple[np.ndarray, float, float] | None,
    first: int,
) -> tuple[Forecast, float] | None:
    """:func:`line_forecast` fitted to ``rows`` from row ``first`` on (the movement's start,
    :func:`_movement_start`)."""
    n = rows.shape[0] - first
    if n < _MIN_SAMPLES or (
        n < config.line_min_samples and rows[-1, 0] - rows[first, 0] < config.line_min_span_s
    ):
        return None
    tt = rows[first:, 0] - t_now
    fit = fit_path(config, grid, tt, rows[first:, 8:11], end_prior)
    if not (float(fit.move @ fit.move) > 0.0 and math.isfinite(fit.rms_m)):
        return None
    k_first = math.floor(tt[0] / _STEP_S)
    k_end = min(
        round(config.horizon_s / _STEP_S), math.ceil((fit.onset + fit.duration) / _STEP_S) + 2
    )
    k_end = max(k_end, max(k_first, 0) + 3)
    tg = np.arange(k_first, k_end + 1) * _STEP_S
    m = min_jerk((tg - fit.onset) / fit.duration)
    path = fit.start[None, :] + m[:, None] * fit.move[None, :] + (m * m)[:, None] * fit.bow[None, :]
    step = np.diff(path, axis=0)
    path_speed = np.sqrt(np.einsum("ij,ij->i", step, step)) / _STEP_S
    if not path_speed.max() > 0.0:
        return None
    peak, t_peak, azimuth, elevation = fast_phase_direction(
        tg[:-1] + 0.5 * _STEP_S + t_now, path[1:] - 0.5 * step, path_speed, config.fast_fraction
    )
    peak = at_least_seen(history, peak, float(rows[first, 0]))
    forecast = Forecast(
        t_s=t_now,
        peak_speed_mps=peak,
        t_peak_s=t_peak,
        azimuth_deg=azimuth,
        elevation_deg=elevation,
        method="line_min_jerk",
        duration_s=fit.duration,
        n_samples=int(tt.size),
    )
    return forecast, fit.rms_m
