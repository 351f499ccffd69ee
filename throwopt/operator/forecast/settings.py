"""The compiled forecast kernel's settings: one float64 vector, derived from a
:class:`~throwopt.operator.config.DetectorConfig` once per detector exactly as the numpy
reference derives them (:func:`kernel_parameters`), in the order the C source reads them
(:mod:`throwopt.operator.forecast.kernel` has the layout)."""

from __future__ import annotations

import math

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.arm import ArmGrid
from throwopt.operator.forecast.bounds import BOUND_TABLES, RMS_REFERENCE_DEG
from throwopt.operator.forecast.chain import ChainGrid
from throwopt.operator.forecast.lagged import (
    LAG_PRIOR_S,
    LAG_SIGMA_S,
    LOG_RATIO_SIGMA,
    RATIO_PRIOR,
)

__all__ = [
    "ARM_PARAMETERS",
    "BOUND_KNOTS",
    "GRID_DURATIONS",
    "GRID_PARAMETERS",
    "GRID_PHASES",
    "LAGGED_PARAMETERS",
    "LINE_PARAMETERS",
    "METHODS",
    "PARAMETERS",
    "SELECT_PARAMETERS",
    "kernel_parameters",
]

#: The chain settings' order in the parameter vector (then the coarse grid and the zoom offsets).
PARAMETERS = (
    "arm_search_s",  # the anchor is sought this far back [s]
    "arm_pre_s",  # the fit starts this long before the anchor [s]
    "sin_min_swing",  # sin(chain_min_swing_deg)
    "forward_azimuth_rad",  # the swing plane's azimuth below that swing [rad]
    "sigma_rad",  # arm_angle_sigma_rad
    "elbow_end",  # the elbow-end prior's mean over sigma_rad
    "elbow_end_sigma",  # its standard deviation over sigma_rad
    "log_prior_duration",  # ln arm_prior_duration_s
    "log_duration_sigma",  # arm_log_duration_sigma
    "log_step",  # the coarse grid's ln-duration spacing
    "phase_step",  # the coarse grid's phase spacing
    "zoom_steps",  # chain_zoom_steps (an integer)
    "horizon_steps",  # round(horizon_s / 2.5 ms) (an integer)
    "fast_fraction",  # the fast phase: speed >= this fraction of the peak
    "grid_size",  # chain_grid_size (an integer)
    "horizon_s",  # the baseline's horizon [s]
)
#: The coupled two-clock settings' order after the zoom offsets
#: (:mod:`throwopt.operator.forecast.lagged`).
LAGGED_PARAMETERS = (
    "chain_clocks",  # 1: one clock; 0: the coupled clocks' direction when preferred; 2: always
    "lag_prior_s",  # LAG_PRIOR_S
    "lag_sigma_s",  # LAG_SIGMA_S
    "log_ratio_prior",  # ln RATIO_PRIOR
    "log_ratio_sigma",  # LOG_RATIO_SIGMA
    "chain_two_clock_ratio",  # the one-clock RMS over the coupled one the direction needs
    "chain_max_rms_rad",  # radians(chain_max_rms_deg): above it (one clock) no coupled fit
    "chain_two_clock_speed_weight",  # the two clocks' weight in the blended peak (0: none)
)

#: The hand-path settings' order after :data:`LAGGED_PARAMETERS`
#: (:mod:`throwopt.operator.forecast.line`).
LINE_PARAMETERS = (
    "line_start_fraction",  # the movement starts where the hand was last slower than this
    "line_position_sigma_m",  # the positions' residual scale [m]
    "line_bow_ridge",  # (line_position_sigma_m / line_bow_sigma_m)^2 (0 without a bow)
    "line_bow_min_f",  # the F statistic the bow needs
    "cos_elbow_end",  # cos(arm_elbow_end_deg): the path-end prior's reach
    "cos_elbow_end_spread",  # cos(arm_elbow_end_deg + arm_elbow_end_sigma_deg): its spread
    "has_bow",  # 1 when line_bow_sigma_m > 0
    "line_min_samples",  # an integer
    "line_min_span_s",  # or at least 4 samples over this span [s]
    "line_restart_fraction",  # the later start, where the first fit is not one smooth line
    "line_max_rms_m",  # that fit's RMS residual bound [m]
)

#: The swing-twist settings' order after :data:`LINE_PARAMETERS`
#: (:mod:`throwopt.operator.forecast.arm`), then the grid's durations, their log-duration prior
#: terms and its onsets (``arm_grid_size``, ``arm_grid_size``, ``arm_grid_size`` squared values).
ARM_PARAMETERS = (
    "arm_grid_size",  # an integer
    "arm_elbow_end_deg",  # the elbow-end prior [deg]
    "arm_elbow_end_sigma_deg",  # its standard deviation [deg]
)

#: The speed-bell settings' order after the swing-twist grid
#: (:mod:`throwopt.operator.forecast.grid`), then its 20 durations, their 20 log-duration prior
#: terms and its 18 phases.
GRID_PARAMETERS = (
    "fit_window_s",  # the speed estimates of this last stretch are fitted [s]
    "grid_steps",  # round(horizon_s * 400): the prediction's 2.5 ms steps (an integer)
    "max_turn_rad",  # radians(max_turn_deg)
)
#: The speed-bell grid's durations and phases (:func:`throwopt.operator.forecast.grid.grid_forecast`).
GRID_DURATIONS, GRID_PHASES = 20, 18

#: The issued forecast's settings after the speed bell's grid (``select_kernel.c``), then one
#: error-bound table per method of :data:`METHODS` (from
#: :data:`~throwopt.operator.forecast.bounds.BOUND_TABLES`: the number of knots, then
#: ``BOUND_KNOTS`` knots, speed bounds and azimuth bounds, padded).
SELECT_PARAMETERS = (
    "line_max_rms_m",  # the hand path is taken up to this RMS residual [m]
    "rms_reference_deg",  # bounds.RMS_REFERENCE_DEG
)
#: The kernel's method codes: ``Forecast.method`` of each.
METHODS = (
    "chain_min_jerk",
    "chain_two_clock_min_jerk",
    "line_min_jerk",
    "arm_min_jerk",
    "min_jerk_grid",
)
BOUND_KNOTS = 9


def kernel_parameters(
    config: DetectorConfig, grid: ChainGrid, arm_grid: ArmGrid | None = None
) -> np.ndarray:
    """The compiled forecasts' settings (:data:`PARAMETERS` order, then the coarse grid's
    log-durations and phases and the zoom offsets), derived from ``config`` and its chain grid
    exactly as the numpy reference derives them."""
    log_t, phases = grid.log_durations, grid.phases
    sigma = config.arm_angle_sigma_rad
    head = [
        config.arm_search_s,
        config.arm_pre_s,
        math.sin(math.radians(config.chain_min_swing_deg)),
        math.radians(config.forward_azimuth_deg),
        sigma,
        math.radians(config.arm_elbow_end_deg) / sigma,
        math.radians(config.arm_elbow_end_sigma_deg) / sigma,
        math.log(config.arm_prior_duration_s),
        config.arm_log_duration_sigma,
        float(log_t[1] - log_t[0]),
        float(phases[1] - phases[0]),
        float(config.chain_zoom_steps),
        float(round(config.horizon_s / 0.0025)),
        config.fast_fraction,
        float(config.chain_grid_size),
        config.horizon_s,
    ]
    has_bow = config.line_bow_sigma_m > 0.0
    line = [
        config.line_start_fraction,
        config.line_position_sigma_m,
        (config.line_position_sigma_m / config.line_bow_sigma_m) ** 2 if has_bow else 0.0,
        config.line_bow_min_f,
        math.cos(math.radians(config.arm_elbow_end_deg)),
        math.cos(math.radians(config.arm_elbow_end_deg + config.arm_elbow_end_sigma_deg)),
        1.0 if has_bow else 0.0,
        float(config.line_min_samples),
        config.line_min_span_s,
        config.line_restart_fraction,
        config.line_max_rms_m,
    ]
    lagged = [
        float(config.chain_clocks),
        LAG_PRIOR_S,
        LAG_SIGMA_S,
        math.log(RATIO_PRIOR),
        LOG_RATIO_SIGMA,
        config.chain_two_clock_ratio,
        math.radians(config.chain_max_rms_deg),
        config.chain_two_clock_speed_weight,
    ]
    arm_grid = arm_grid or ArmGrid.from_config(config)
    durations = arm_grid.durations[:, 0]
    duration_prior = (
        np.log(arm_grid.durations / config.arm_prior_duration_s) / config.arm_log_duration_sigma
    ) ** 2
    arm = [float(durations.size), config.arm_elbow_end_deg, config.arm_elbow_end_sigma_deg]
    grid_durations = np.geomspace(config.min_duration_s, config.max_duration_s, GRID_DURATIONS)
    bell = [
        config.fit_window_s,
        float(round(config.horizon_s / (1.0 / 400.0))),
        math.radians(config.max_turn_deg),
    ]
    return np.concatenate(
        (
            np.asarray(head),
            log_t,
            phases,
            np.linspace(-1.0, 1.0, 7),
            np.asarray(lagged),
            np.asarray(line),
            np.asarray(arm),
            durations,
            duration_prior[:, 0],
            arm_grid.onsets.ravel(),
            np.asarray(bell),
            grid_durations,
            config.grid_prior_weight * np.log(grid_durations / config.prior_duration_s) ** 2,
            np.linspace(0.05, 0.75, GRID_PHASES),
            np.asarray([config.line_max_rms_m, RMS_REFERENCE_DEG]),
            *(_bound_row(BOUND_TABLES[method]) for method in METHODS),
        )
    )


def _bound_row(table: tuple[tuple[float, ...], ...]) -> np.ndarray:
    """One method's error-bound table as the kernel reads it (see :data:`SELECT_PARAMETERS`)."""
    knots, speed, azimuth = table
    if len(knots) > BOUND_KNOTS:
        raise ValueError(f"an error-bound table of {len(knots)} knots: at most {BOUND_KNOTS}")
    pad = [math.nan] * (BOUND_KNOTS - len(knots))
    return np.asarray([float(len(knots)), *knots, *pad, *speed, *pad, *azimuth, *pad])
