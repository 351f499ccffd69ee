"""The default forecast, ``"chain"``: the operator's arm as the robot's joint chain, every joint
on one minimum-jerk clock (``docs/forecast.md`` has the measurements).

* **Samples fitted:** the shoulder, elbow and hand markers (recording frame, rows with all
  three visible) from ``arm_pre_s`` before the elbow's largest flexion in the last
  ``arm_search_s`` (the cocked pose, the anchor) up to the forecast time.
* **Frame:** the vertical plane the upper arm swings in: its azimuth ``phi`` is that of the
  swing axis ``u_anchor x u_now`` (a forward swing turns about the frame's +y, as a falling
  shoulder pitch does); below ``chain_min_swing_deg`` of swing, the forward axis. Gravity fixes
  z; nothing else depends on the recording frame's axes (the rotation check in the benchmark).
* **Coordinates:** per sample the four joint angles of the robot's chain in that frame (pitch
  about -y, roll about -x, yaw about -z along the upper arm, elbow about -y; zero = hanging;
  :func:`chain_angles`), from the upper-arm and forearm directions.
* **Model:** each angle ``q_k(t) = start_k + move_k * m((t - onset) / T)``, ``m`` the
  minimum-jerk progress ``10 x^3 - 15 x^4 + 6 x^5`` (0 before the onset, 1 after ``T``).
* **Parameters fitted:** ``T`` and the phase ``-onset / T`` on a ``chain_grid_size`` squared
  grid (``T`` geometric in [``arm_min_duration_s``, ``arm_max_duration_s``], the phase in
  [0.02, 0.95]), then ``chain_zoom_steps`` 7 x 7 grids of a third of the spacing around the
  best point; for each point the four ``start_k`` and ``move_k`` by linear least squares (closed
  form). The cost: squared residuals over ``arm_angle_sigma_rad`` squared plus two priors, the
  elbow's end flexion near ``arm_elbow_end_deg`` (+- ``arm_elbow_end_sigma_deg``) and ``ln T``
  near ``ln arm_prior_duration_s`` (+- ``arm_log_duration_sigma``). Early in the movement the
  duration/amplitude trade-off is a long flat valley: the priors carry it, and they bias the
  synthetic speed by about -9 % (the generator's elbow ends at 8.6 deg, the prior says 20).
* **Reliability:** the fit's RMS residual must stay below ``chain_max_rms_deg`` (the synthetic
  operators fit to 0.3-0.6 deg; the real pitches, whose trunk, shoulder and elbow peak in
  turn, 1.6-50 deg). Above it the arm is not moving as one chain on one clock and the forecast
  is the swing-twist ``"arm"`` one (``Forecast.method`` says which).
* **Two clocks** (``chain_clocks`` 0, the default, or 2): the shoulder's pitch and roll on one
  clock, the yaw and elbow on a second, lagging one, fitted jointly
  (:mod:`throwopt.operator.forecast.lagged`). Real throws are sequenced proximal to distal, and
  a 10 ms later elbow already turns the one-clock forecast by ~26 deg while its fit stays good.
  With 0 the two clocks give the direction when they explain the angles better
  (:func:`~throwopt.operator.forecast.lagged.prefers_lagged`), and then, where both models
  put the peak ahead, its time too, with the peak speed blended geometrically between the two
  (``chain_two_clock_speed_weight``, 0.5: early on a lagging elbow one clock runs 15-60 %
  high, the two clocks 10-27 % low; 0 keeps the one clock's speed and time); with 2 they
  give all of it. Either way the two forecasts' spread (relative
  speed, azimuth) is returned with the fit: it widens the error bounds where it exceeds them.
  With 0 the two clocks are not fitted where the one-clock RMS residual already exceeds
  ``chain_max_rms_deg`` (the forecaster hands over to the hand path or the arm; the spread is
  then NaN).
* **Prediction:** the hand every 2.5 ms from the first fitted sample to the end of the movement
  (at most ``horizon_s`` ahead): the chain's forward kinematics with the operator's mean
  segment lengths, the shoulder moving at its velocity of the last 30 ms, offset to the observed
  current hand. The peak speed (at least the fastest causal speed already seen), its time, and
  the direction of the displacement over the predicted fast phase (speed >= ``fast_fraction``
  of the peak) are read off it: the truth's definition.

By default the detector runs this forecast in the compiled kernel
(:mod:`throwopt.operator.forecast.kernel`: the same algorithm, operation for operation, equal to
this numpy reference to ~1e-13), about 20 us per forecast instead of 0.6-1.7 ms (one clock, two
clocks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.lagged import fit_lagged_clocks, prefers_lagged
from throwopt.operator.forecast.path import at_least_seen, fast_phase_direction, min_jerk
from throwopt.operator.forecast.result import Forecast
from throwopt.operator.ring import SampleRing

__all__ = [
    "ChainGrid",
    "chain_angles",
    "chain_directions",
    "chain_forecast",
    "fit_clock",
    "swing_azimuth_rad",
]


@dataclass(frozen=True, slots=True)
class ChainGrid:
    """The clock fit's coarse grid, derived from a :class:`DetectorConfig` once.

    Attributes:
        log_durations: The ``chain_grid_size`` values of ``ln T`` (``T`` geometric in
            [``arm_min_duration_s``, ``arm_max_duration_s``]) [ln s].
        phases: The ``chain_grid_size`` phases ``-onset / T`` in [0.02, 0.95].
        grid_log_durations, grid_phases: Every (``ln T``, phase) pair of the grid, flattened
            (``chain_grid_size`` squared each; the duration major).
        log_step, phase_step: The grid's spacings.
    """

    log_durations: np.ndarray
    phases: np.ndarray
    grid_log_durations: np.ndarray
    grid_phases: np.ndarray
    log_step: float
    phase_step: float

    @classmethod
    def from_config(cls, config: DetectorConfig) -> ChainGrid:
        m = config.chain_grid_size
        log_t = np.linspace(
            math.log(config.arm_min_duration_s), math.log(config.arm_max_duration_s), m
        )
        phases = np.linspace(0.02, 0.95, m)
        arrays = (log_t, phases, np.repeat(log_t, m), np.tile(phases, m))
        for array in arrays:
            array.setflags(write=False)
        return cls(*arrays, float(log_t[1] - log_t[0]), float(phases[1] - phases[0]))


def chain_forecast(
    config: DetectorConfig,
    grid: ChainGrid,
    arm: SampleRing,
    history: SampleRing,
    t_now: float,
) -> tuple[Forecast, float, tuple[float, float]] | None:
    """The chain forecast at ``t_now`` [s] (see the module docstring), its fit's RMS
    residual [rad] (priors excluded) and how far the one-clock and the two-clock forecasts lie
    apart (relative peak speed, azimuth [deg]; NaN with ``chain_clocks=1``), from the detector's arm ring (``t, shoulder, elbow, hand``
    rows, recording frame) and history ring (column 1: the causal speed); None when the arm
    samples cannot support it (too few, a segment without length)."""
    data = arm.rows_since(t_now - config.arm_search_s)
    if data.shape[0] < 6:
        return None
    t = data[:, 0]
    shoulder, hand = data[:, 1:4], data[:, 7:10]
    upper = data[:, 4:7] - shoulder
    fore = hand - data[:, 4:7]
    upper_len = np.sqrt(np.einsum("ij,ij->i", upper, upper))
    fore_len = np.sqrt(np.einsum("ij,ij->i", fore, fore))
    if upper_len.min() < 1e-6 or fore_len.min() < 1e-6:
        return None
    u = upper / upper_len[:, None]
    f = fore / fore_len[:, None]
    k_anchor = int(np.argmin(np.einsum("ij,ij->i", u, f)))  # the largest flexion
    first = int(np.searchsorted(t, t[k_anchor] - config.arm_pre_s))
    if t.size - first < 4:
        return None
    phi = swing_azimuth_rad(u[k_anchor], u[-1], config)
    q = chain_angles(u[first:], f[first:], phi)
    tt = t[first:] - t_now
    duration, onset, start, move, rms = fit_clock(config, grid, tt, q)
    durations = np.full(4, duration)
    onsets = np.full(4, onset)
    method = "chain_min_jerk"
    recent = tt >= -0.03
    drift = np.zeros(3)
    if int(np.count_nonzero(recent)) >= 2:
        x = tt[recent] - tt[recent].mean()
        xx = float(x @ x)
        if xx > 0.0:
            drift = x @ (shoulder[first:][recent] - shoulder[first:][recent].mean(axis=0)) / xx
    segments = (float(upper_len.sum()) / upper_len.size, float(fore_len.sum()) / fore_len.size)

    def predict(
        durations: np.ndarray, onsets: np.ndarray, start: np.ndarray, move: np.ndarray
    ) -> tuple[float, float, float, float]:
        return _predicted_peak(
            config,
            tt,
            t_now,
            phi,
            durations,
            onsets,
            start,
            move,
            shoulder[-1],
            hand[-1],
            drift,
            segments,
        )

    peak, t_peak, az, el = predict(durations, onsets, start, move)
    spread = (math.nan, math.nan)
    if config.chain_clocks == 2 or (
        config.chain_clocks == 0 and rms <= math.radians(config.chain_max_rms_deg)
    ):
        # the shoulder's pitch/roll and the yaw/elbow on two coupled clocks (not where the
        # one-clock fit already refuses the chain: the forecaster hands over then)
        lagged = fit_lagged_clocks(
            config,
            (grid.grid_log_durations, grid.grid_phases, grid.log_step, grid.phase_step),
            tt,
            q,
        )
        l_durations, l_onsets, l_start, l_move, l_rms, l_ssr = lagged
        l_peak, l_t_peak, l_az, l_el = predict(l_durations, l_onsets, l_start, l_move)
        # how far the two models' forecasts lie apart (relative speed, azimuth [deg])
        spread = (
            abs(l_peak / peak - 1.0) if peak > 0.0 else math.nan,
            abs((l_az - az + 180.0) % 360.0 - 180.0),
        )
        if config.chain_clocks == 2 or prefers_lagged(
            rms * rms * q.size, l_ssr, q.size, config.chain_two_clock_ratio
        ):
            az, el = l_az, l_el
            if config.chain_clocks == 2:
                peak, t_peak, rms = l_peak, l_t_peak, l_rms
                duration = float(l_durations.max())
            elif config.chain_two_clock_speed_weight > 0.0 and t_peak > t_now < l_t_peak:
                # the peak's time theirs, its speed between the two models' (the residual
                # stays the one clock's: the chain's reliability and the bounds read it);
                # only where both models put the peak ahead, so that the hand-over of a
                # chain whose peak has passed (Forecaster._is_behind) is the one clock's
                t_peak = l_t_peak
                if peak > 0.0 and l_peak > 0.0:
                    w = config.chain_two_clock_speed_weight
                    peak = math.exp((1.0 - w) * math.log(peak) + w * math.log(l_peak))
            method = "chain_two_clock_min_jerk"
    peak = at_least_seen(history, peak, float(t[k_anchor]))
    forecast = Forecast(
        t_s=t_now,
        peak_speed_mps=peak,
        t_peak_s=t_peak,
        azimuth_deg=az,
        elevation_deg=el,
        method=method,
        duration_s=duration,
        n_samples=int(tt.size),
    )
    return forecast, rms, spread


def _predicted_peak(
    config: DetectorConfig,
    tt: np.ndarray,
    t_now: float,
    phi: float,
    durations: np.ndarray,
    onsets: np.ndarray,
    start: np.ndarray,
    move: np.ndarray,
    shoulder_now: np.ndarray,
    hand_now: np.ndarray,
    drift: np.ndarray,
    segments: tuple[float, float],
) -> tuple[float, float, float, float]:
    """The peak speed, its time, azimuth and elevation of the hand path predicted by the
    fitted angles (per joint clock ``durations``, ``onsets``; ``start``, ``move``): every 2.5 ms
    from the first fitted sample to the end of the movement, the forward kinematics with the
    mean segment lengths ``segments``, the shoulder at ``drift`` [m/s], offset to the current
    hand."""
    end_s = float(np.max(onsets + durations))
    dt = 0.0025
    k_end = min(round(config.horizon_s / dt), math.ceil(end_s / dt) + 2)
    k_first = math.floor(tt[0] / dt)
    if k_end <= max(k_first, 0) + 2:
        k_end = max(k_first, 0) + 3
    tg = np.arange(k_first, k_end + 1) * dt
    progress = min_jerk((tg[:, None] - onsets[None, :]) / durations[None, :])
    q_pred = start[None, :] + move[None, :] * progress
    u_p, f_p = chain_directions(q_pred, phi)
    hand_p = (
        shoulder_now[None, :] + tg[:, None] * drift[None, :] + segments[0] * u_p + segments[1] * f_p
    )
    k_now = -k_first
    hand_p += (hand_now - hand_p[k_now])[None, :]
    step = np.diff(hand_p, axis=0)
    speed_p = np.sqrt(np.einsum("ij,ij->i", step, step)) / dt
    return fast_phase_direction(
        tg[:-1] + 0.5 * dt + t_now, hand_p[1:] - 0.5 * step, speed_p, config.fast_fraction
    )


def fit_clock(
    config: DetectorConfig,
    grid: ChainGrid,
    tt: np.ndarray,
    q: np.ndarray,
    elbow_column: int | None = 3,
) -> tuple[float, float, np.ndarray, np.ndarray, float]:
    """One minimum-jerk clock for the joint angles ``q`` (n, k) [rad] sampled at ``tt`` [s]
    (relative to now): ``q_k(t) = start_k + move_k * m((t - onset) / duration)``;
    ``elbow_column`` is the column the elbow-end prior applies to (None: no such prior).

    ``duration`` and the phase ``-onset / duration`` on a ``chain_grid_size`` grid (the
    duration geometric in [``arm_min_duration_s``, ``arm_max_duration_s``], the phase in
    [0.02, 0.95]), then ``chain_zoom_steps`` times on a 7 x 7 grid of a third of the previous
    spacing around the best point; per grid point ``start`` and ``move`` by linear least
    squares (closed form); the cost is the squared residuals over ``arm_angle_sigma_rad``
    squared plus the priors on the elbow's end flexion and on ``ln duration``.
    Returns ``(duration, onset, start, move, rms_rad)``, the last the fit's RMS residual
    (priors excluded) [rad]."""
    sigma = config.arm_angle_sigma_rad
    y = q / sigma
    inv_n = 1.0 / tt.size
    y_mean = y.sum(axis=0) * inv_n
    y_c = y - y_mean
    sst = float(np.einsum("ij,ij->", y_c, y_c))
    coarse_lt, coarse_ph = grid.grid_log_durations, grid.grid_phases
    log_step, phase_step = grid.log_step, grid.phase_step
    elbow_end = math.radians(config.arm_elbow_end_deg) / sigma
    elbow_sigma = math.radians(config.arm_elbow_end_sigma_deg) / sigma
    log_prior = math.log(config.arm_prior_duration_s)
    log_sigma = config.arm_log_duration_sigma

    def costs(
        lt: np.ndarray, ph: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        x = np.exp(-lt)[:, None] * tt[None, :] + ph[:, None]
        np.clip(x, 0.0, 1.0, out=x)
        g = x * x * x * (10.0 + x * (6.0 * x - 15.0))
        g_mean = g.sum(axis=1) * inv_n
        g -= g_mean[:, None]
        var = np.einsum("ij,ij->i", g, g)
        cov = g @ y_c
        ok = var > 1e-9
        amp = cov / np.where(ok, var, 1.0)[:, None]
        ssr = sst - np.einsum("ij,ij->i", cov, amp)
        cost = ssr + ((lt - log_prior) / log_sigma) ** 2
        if elbow_column is not None:
            end = y_mean[elbow_column] + amp[:, elbow_column] * (1.0 - g_mean)
            cost += ((end - elbow_end) / elbow_sigma) ** 2
        cost[~ok | (ph < 0.0) | (ph > 1.0)] = np.inf
        return cost, ssr, amp, g_mean

    best = (math.inf, 0.0, 0.0, y_mean, np.zeros(q.shape[1]), sst)
    spread = np.linspace(-1.0, 1.0, 7)
    for level in range(config.chain_zoom_steps + 1):
        if level == 0:
            lt, ph = coarse_lt, coarse_ph
        else:
            lt = (best[1] + log_step * spread)[:, None].repeat(7, axis=1).ravel()
            ph = np.clip(best[2] + phase_step * spread, 0.0, 1.0)[None, :].repeat(7, axis=0)
            ph = ph.ravel()
            log_step /= 3.0
            phase_step /= 3.0
        cost, ssr, amp, g_mean = costs(lt, ph)
        k = int(np.argmin(cost))
        if cost[k] < best[0]:
            best = (
                float(cost[k]),
                float(lt[k]),
                float(ph[k]),
                y_mean - amp[k] * g_mean[k],
                amp[k],
                float(ssr[k]),
            )
    _, log_duration, phase, start, move, best_ssr = best
    rms_rad = sigma * math.sqrt(max(best_ssr, 0.0) / q.size)
    duration = math.exp(log_duration)
    return duration, -phase * duration, start * sigma, move * sigma, rms_rad


def swing_azimuth_rad(u_from: np.ndarray, u_to: np.ndarray, config: DetectorConfig) -> float:
    """Azimuth [rad] of the frame whose y axis is the upper arm's swing axis from ``u_from`` to
    ``u_to`` (unit directions; a forward swing turns about that frame's +y, like a falling
    shoulder pitch); the forward azimuth when the swing is below ``chain_min_swing_deg`` or
    about a near-vertical axis."""
    nx = float(u_from[1] * u_to[2] - u_from[2] * u_to[1])
    ny = float(u_from[2] * u_to[0] - u_from[0] * u_to[2])
    if math.hypot(nx, ny) < math.sin(math.radians(config.chain_min_swing_deg)):
        return math.radians(config.forward_azimuth_deg)
    return math.atan2(-nx, ny)


def chain_angles(u: np.ndarray, f: np.ndarray, phi_rad: float) -> np.ndarray:
    """The robot chain's joint angles (pitch about -y, roll about -x, yaw about -z along the
    upper arm, elbow about -y; zero = hanging) [rad], (n, 4), of the unit upper-arm and forearm
    directions ``u``, ``f`` (n, 3), in the frame turned about z by ``phi_rad``. Pitch is read in
    (-pi/2, 3pi/2] (the joint range is [-1.0, 3.2] rad), yaw in (-pi, pi] and unwrapped along the
    rows if it spans more than pi; yaw is undefined for a straight elbow (it then reads 0)."""
    c, s = math.cos(phi_rad), math.sin(phi_rad)
    ux = c * u[:, 0] + s * u[:, 1]
    uy = -s * u[:, 0] + c * u[:, 1]
    uz = u[:, 2]
    fx = c * f[:, 0] + s * f[:, 1]
    fy = -s * f[:, 0] + c * f[:, 1]
    fz = f[:, 2]
    roll = -np.arcsin(np.clip(uy, -1.0, 1.0))
    pitch = np.arctan2(ux, -uz)
    pitch[pitch < -0.5 * math.pi] += 2.0 * math.pi  # (-pi/2, 3pi/2]: the arm overhead is pi
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    x1 = cp * fx + sp * fz  # the forearm in the upper arm's frame before yaw: Rx(r) Ry(p) f
    z1 = -sp * fx + cp * fz
    y2 = cr * fy - sr * z1
    z2 = sr * fy + cr * z1
    elbow = np.arccos(np.clip(-z2, -1.0, 1.0))
    yaw = np.arctan2(-y2, x1)
    if yaw.size and float(yaw.max() - yaw.min()) > math.pi:
        yaw = np.unwrap(yaw)
    return np.column_stack((pitch, roll, yaw, elbow))


def chain_directions(q: np.ndarray, phi_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit upper-arm and forearm directions (n, 3) of the joint angles ``q`` (n, 4) [rad] of
    :func:`chain_angles` (its inverse)."""
    pitch, roll, yaw, elbow = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    se = np.sin(elbow)
    lx = se * np.cos(yaw)  # the forearm in the upper arm's frame: Rz(-yaw) Ry(-elbow) (0, 0, -1)
    ly = -se * np.sin(yaw)
    lz = -np.cos(elbow)
    y1 = cr * ly + sr * lz  # Rx(-roll)
    z1 = -sr * ly + cr * lz
    fx = cp * lx - sp * z1  # Ry(-pitch)
    fz = sp * lx + cp * z1
    ux, uy, uz = cr * sp, -sr, -cr * cp
    c, s = math.cos(phi_rad), math.sin(phi_rad)
    u = np.column_stack((c * ux - s * uy, s * ux + c * uy, uz))
    f = np.column_stack((c * fx - s * y1, s * fx + c * y1, fz))
    return u, f
