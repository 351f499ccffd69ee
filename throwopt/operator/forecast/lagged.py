"""The chain's joint angles on two coupled minimum-jerk clocks: the shoulder's pitch and roll
on one, the yaw and elbow on a second that starts ``lag`` later and runs ``ratio`` times as
long (proximal-to-distal sequencing, as real throws are).

* **Model:** ``q_k(t) = start_k + move_k * m((t - onset_k) / T_k)`` with ``onset, T`` for pitch
  and roll, ``onset + lag, ratio * T`` for yaw and elbow.
* **Fit, jointly:** each group's squared residuals (over ``arm_angle_sigma_rad`` squared, the
  linear ``start`` and ``move`` in closed form) on the chain's coarse (``ln T``, phase) grid,
  then every pair of a proximal and a distal grid point with the priors: ``ln T`` of the
  proximal clock near ``ln arm_prior_duration_s`` (+- ``arm_log_duration_sigma``), the elbow's
  end flexion near ``arm_elbow_end_deg`` (+- ``arm_elbow_end_sigma_deg``), the lag near
  :data:`LAG_PRIOR_S` (+- :data:`LAG_SIGMA_S`) and ``ln ratio`` near ``ln`` :data:`RATIO_PRIOR`
  (+- :data:`LOG_RATIO_SIGMA`). Early in a throw the distal clock has barely begun: alone its
  duration and amplitude trade off along a flat valley (an independent two-clock fit forecasts
  20-50 % too slow); the coupling carries it on the proximal clock, which has run longer.
  Then ``chain_zoom_steps`` alternating 7 x 7 zooms: the proximal clock with the distal one
  held, the distal with the proximal held.
* **Choice against one clock** (:func:`prefers_lagged`): the lagged fit is taken when it
  explains the angles better by more than its two extra parameters cost (Bayesian information
  criterion, the noise level unknown: ``n ln(SSR_one / SSR_lag) > 2 ln n`` over the ``n``
  fitted angle values) and its RMS residual is below the one clock's over
  ``chain_two_clock_ratio`` (both fits stop at a grid's resolution: on one-clock angles the
  criterion alone takes the two clocks now and then).
"""

from __future__ import annotations

import math

import numpy as np

from throwopt.operator.config import DetectorConfig

__all__ = [
    "LAG_PRIOR_S",
    "LAG_SIGMA_S",
    "LOG_RATIO_SIGMA",
    "RATIO_PRIOR",
    "LaggedFit",
    "fit_lagged_clocks",
    "prefers_lagged",
]

#: Prior on the distal clock's lag behind the proximal one [s] (mean, sd).
LAG_PRIOR_S = 0.02
LAG_SIGMA_S = 0.03
#: Prior on the distal clock's duration over the proximal one's (median, sd of its log).
RATIO_PRIOR = 0.85
LOG_RATIO_SIGMA = 0.25

LaggedFit = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]


def _group_costs(
    tt: np.ndarray, y: np.ndarray, lt: np.ndarray, ph: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per (``ln T``, phase) point: the squared residuals of the columns ``y`` (n, k) on one
    clock, the ``move`` amplitudes (points, k), the mean progress and whether it is valid."""
    inv_n = 1.0 / tt.size
    y_mean = y.sum(axis=0) * inv_n
    y_c = y - y_mean
    sst = float(np.einsum("ij,ij->", y_c, y_c))
    x = np.exp(-lt)[:, None] * tt[None, :] + ph[:, None]
    np.clip(x, 0.0, 1.0, out=x)
    g = x * x * x * (10.0 + x * (6.0 * x - 15.0))
    g_mean = g.sum(axis=1) * inv_n
    g -= g_mean[:, None]
    var = np.einsum("ij,ij->i", g, g)
    cov = g @ y_c
    ok = (var > 1e-9) & (ph >= 0.0) & (ph <= 1.0)
    amp = cov / np.where(ok, var, 1.0)[:, None]
    ssr = sst - np.einsum("ij,ij->i", cov, amp)
    ssr[~ok] = np.inf
    return ssr, amp, g_mean, y_mean


def fit_lagged_clocks(
    config: DetectorConfig,
    grid: tuple[np.ndarray, np.ndarray, float, float],
    tt: np.ndarray,
    q: np.ndarray,
) -> LaggedFit:
    """The two coupled clocks (module docstring) for the chain angles ``q`` (n, 4) [rad] at
    ``tt`` [s] (relative to now); ``grid``: the chain's coarse grid, ``(ln T, phase)`` of
    every point and the two spacings (``ChainGrid``). Returns ``(durations, onsets, start, move, rms_rad,
    ssr_rad2)``: per joint the clock's duration and onset [s], the fitted start and move
    [rad], the RMS residual and the sum of squared residuals (priors excluded) [rad, rad^2]."""
    sigma = config.arm_angle_sigma_rad
    y = q / sigma
    yp, yd = y[:, :2], y[:, 2:]
    elbow_end = math.radians(config.arm_elbow_end_deg) / sigma
    elbow_sigma = math.radians(config.arm_elbow_end_sigma_deg) / sigma
    log_prior = math.log(config.arm_prior_duration_s)
    log_sigma = config.arm_log_duration_sigma
    log_ratio = math.log(RATIO_PRIOR)

    def proximal(lt: np.ndarray, ph: np.ndarray) -> tuple[np.ndarray, ...]:
        ssr, amp, g_mean, y_mean = _group_costs(tt, yp, lt, ph)
        cost = ssr + ((lt - log_prior) / log_sigma) ** 2
        start = y_mean[None, :] - amp * g_mean[:, None]
        return cost, start, amp, ssr

    def distal(lt: np.ndarray, ph: np.ndarray) -> tuple[np.ndarray, ...]:
        ssr, amp, g_mean, y_mean = _group_costs(tt, yd, lt, ph)
        end = y_mean[1] + amp[:, 1] * (1.0 - g_mean)
        cost = ssr + ((end - elbow_end) / elbow_sigma) ** 2
        start = y_mean[None, :] - amp * g_mean[:, None]
        return cost, start, amp, ssr

    def coupling(
        lt_p: np.ndarray | float,
        ph_p: np.ndarray | float,
        lt_d: np.ndarray | float,
        ph_d: np.ndarray | float,
    ) -> np.ndarray:
        onset_p = -np.asarray(ph_p) * np.exp(lt_p)
        onset_d = -np.asarray(ph_d) * np.exp(lt_d)
        lag = ((onset_d - onset_p) - LAG_PRIOR_S) / LAG_SIGMA_S
        ratio = ((np.asarray(lt_d) - lt_p) - log_ratio) / LOG_RATIO_SIGMA
        return np.asarray(lag * lag + ratio * ratio)

    lt0, ph0, log_step, phase_step = grid
    cost_p, start_p, amp_p, ssr_p = proximal(lt0, ph0)
    cost_d, start_d, amp_d, ssr_d = distal(lt0, ph0)
    pair = (cost_p[:, None] + cost_d[None, :]) + coupling(
        lt0[:, None], ph0[:, None], lt0[None, :], ph0[None, :]
    )
    k = int(np.argmin(pair))
    i, j = divmod(k, lt0.size)
    best_cost = float(pair[i, j])
    # per clock: ln T, phase, start, move, cost (priors included), squared residuals
    p = (float(lt0[i]), float(ph0[i]), start_p[i], amp_p[i], float(cost_p[i]), float(ssr_p[i]))
    d = (float(lt0[j]), float(ph0[j]), start_d[j], amp_d[j], float(cost_d[j]), float(ssr_d[j]))
    spread = np.linspace(-1.0, 1.0, 7)
    for _ in range(config.chain_zoom_steps):
        for group in (0, 1):
            base = p if group == 0 else d
            lt = (base[0] + log_step * spread)[:, None].repeat(7, axis=1).ravel()
            ph = np.clip(base[1] + phase_step * spread, 0.0, 1.0)[None, :].repeat(7, axis=0)
            ph = ph.ravel()
            if group == 0:
                cost, start, amp, ssr = proximal(lt, ph)
                total = (cost + d[4]) + coupling(lt, ph, d[0], d[1])
            else:
                cost, start, amp, ssr = distal(lt, ph)
                total = (p[4] + cost) + coupling(p[0], p[1], lt, ph)
            k = int(np.argmin(total))
            if float(total[k]) < best_cost:
                best_cost = float(total[k])
                new = (float(lt[k]), float(ph[k]), start[k], amp[k], float(cost[k]), float(ssr[k]))
                if group == 0:
                    p = new
                else:
                    d = new
        log_step /= 3.0
        phase_step /= 3.0
    duration_p, duration_d = math.exp(p[0]), math.exp(d[0])
    durations = np.array([duration_p, duration_p, duration_d, duration_d])
    onsets = np.array([-p[1] * duration_p] * 2 + [-d[1] * duration_d] * 2)
    start = np.concatenate((p[2], d[2])) * sigma
    move = np.concatenate((p[3], d[3])) * sigma
    ssr_rad2 = sigma * sigma * max(p[5] + d[5], 0.0)
    return durations, onsets, start, move, math.sqrt(ssr_rad2 / q.size), ssr_rad2


def prefers_lagged(
    ssr_one_rad2: float, ssr_lagged_rad2: float, n_values: int, rms_ratio: float = 1.0
) -> bool:
    """Whether the lagged fit explains ``n_values`` angle values better than one clock by more
    than its two extra parameters cost (module docstring), and its RMS residual is below the
    one clock's over ``rms_ratio`` (``DetectorConfig.chain_two_clock_ratio``: both fits stop
    at a grid's resolution, which the information criterion does not know)."""
    if not (ssr_lagged_rad2 > 0.0 and ssr_one_rad2 > 0.0 and n_values > 1):
        return False
    if not math.sqrt(ssr_one_rad2 / n_values) > rms_ratio * math.sqrt(ssr_lagged_rad2 / n_values):
        return False
    return n_values * math.log(ssr_one_rad2 / ssr_lagged_rad2) > 2.0 * math.log(n_values)
