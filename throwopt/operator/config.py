"""The throw detector's settings: the rules' thresholds, the marker gate, the velocity fit and
the forecasts' parameters, in one frozen value (:class:`DetectorConfig`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from throwopt.errors import ConfigError

__all__ = ["FORECAST_METHODS", "DetectorConfig"]

#: The forecast variants (``DetectorConfig.forecast_method``).
FORECAST_METHODS = ("chain", "arm", "grid")


@dataclass(frozen=True, slots=True)
class DetectorConfig:
    """Thresholds and parameters of :class:`throwopt.operator.intent.ThrowDetector` (SI units).

    What they were tuned on: the start speed and the slow-start rules (``min_start_speed_mps``,
    ``min_elbow_speed_fraction``, ``max_descent_fraction``, ``max_forearm_only_speed_mps``) on
    synthetic operators of seeds 31-35, 100-104 and 4242-4243 (throws at 3-18 m/s of every
    family the generator makes, and its waves, reaches, swings, raised arms, fast waves, head
    scratches and rehearsals); the other rule thresholds on synthetic seed 1 and the real
    pitches; the ``arm_*`` forecast on synthetic seeds 5 and 6, the ``chain_*`` settings on
    seeds 1 and 5 (``chain_max_rms_deg``: twice the p90 residual of seed 5), all one-clock
    throws detected at 7 m/s; ``line_*`` not tuned (a 5 mm residual is a few times the marker
    noise, ``line_position_sigma_m`` the markers' noise, ``line_bow_min_f`` an F test at about
    p = 0.005; the descent limit and the hand path's bounds from family seeds 100-101 and
    3100-3103; the first forecast's lead limits and speed fraction on family seeds 8300-8302).
    ``throwopt bench detect`` evaluates seeds 2, 11-13 and 9000-9999 and the eight pitches.

    Attributes:
        min_forward_speed_mps: Start rule 1: the hand's forward velocity must exceed this [m/s].
        min_start_speed_mps: Start rule 2: the hand speed must exceed this [m/s] (2.4: a
            gentle 3 m/s toss passes it at 80 % of its peak).
        min_peak_speed_mps: A start whose first forecast's peak speed is below this [m/s] is
            refused (no event; the rules may hold again ``refit_interval_s`` later). 0: off.
        min_elbow_speed_fraction: Start rule 5 (below ``max_forearm_only_speed_mps``): the
            elbow's speed over the last ``elbow_speed_window_s`` must be at least this fraction
            of the hand's (a throw swings the whole arm; a wave or a head scratch moves the
            forearm about a still elbow). 0: off.
        max_descent_fraction: Start rule 5 too: the hand must not fall faster than this
            fraction of its speed (0.9: about 64 deg below the horizontal; an arm dropped
            straight down). Cartesian-path throws fall at up to 0.86 of their speed from the
            cocked pose; an arm let down at 0.6-0.7 (refused by the other rules).
        max_forearm_only_speed_mps: Rule 5 holds by itself at or above this hand speed [m/s]
            (no wave is that fast); below it the start is a "slow start", and a slow start's
            first forecast waits for the elbow to extend (``first_forecast_min_extension_deg``)
            as long as the hand stays below this speed, and is dropped without an event if the
            throw ends first.
        elbow_speed_window_s: The elbow's speed of rule 5 is its displacement over at least this
            long [s] (arm samples at most three times as far apart).
        max_hand_ahead_of_elbow_m: Start rule 3: ``hand_x - elbow_x`` (forward frame) must be
            below this [m]; 0 is the original rule "hand x < elbow x".
        min_hand_height_m: Start rule 4: ``hand_z - shoulder_z`` must exceed this [m].
        max_crossing_gap_s: Start rule 3 also holds when the hand was behind the elbow (and
            raised) at its previous sample, at most this long ago [s]: the hand can pass the
            elbow between two samples while its speed passes the threshold (an occlusion burst
            at that moment, or 120 Hz), and then the four rules never hold on one frame and the
            throw goes unseen. 0: the original rule only.
        min_extension_xy_m: End rule 2: hand-elbow distance in the xy-plane above this [m].
        max_end_speed_mps: End rule 3: hand speed below this [m/s] ...
        end_speed_fraction: ... and below this fraction of its fastest since the start: the
            hand is past its peak. A gentle toss starts below ``max_end_speed_mps``, and
            without this its throw ended on the next frames whenever the forearm was already
            out in the xy-plane (18 of 96 throws of the eight operator families, seed 4100),
            with no refined forecast and the manual release at the start.
        max_throw_duration_s: A throw that has not ended after this long ends (``"timeout"``) [s].
        min_rest_s: No new start within this time of the last end [s].
        velocity_window_s: Length of the causal polynomial fit window for velocity [s].
        min_fit_samples: Fewest samples in that window for an estimate (>= 4 for a quadratic).
        max_marker_hold_s: An occluded elbow/shoulder is replaced by its last position for at
            most this long [s].
        max_marker_speed_mps: A marker that moved faster than this since its last sample [m/s]
            (plus ``marker_noise_m``) is a glitch (a swapped or mislabelled marker, a corrupt
            packet) and taken as occluded in that frame; a hand at 60 m/s is twice the fastest
            pitch. Non-finite positions are occluded too.
        marker_noise_m: The distance a marker may jump on top of that, for noise [m].
        marker_jump_frames: After this many glitches of one marker in a row its position is
            taken as it is (the marker really moved: a rigid body re-labelled, a new origin).
            ``ThrowDetector.glitches`` counts the samples left out.
        forward_azimuth_deg: Azimuth of the operator's forward direction in the recording frame
            [deg] (0: the operator faces +x). See
            :func:`throwopt.operator.retarget.learn_forward_azimuth_deg`.
        fit_window_s: ``"grid"``: the speed estimates of this last stretch are fitted [s].
        horizon_s: The forecast predicts this far ahead [s] (300 ms as in the original system).
        refit_interval_s: Re-forecast at most this often while a throw lasts [s].
        max_refits: At most this many refits per throw (they cover the time before the
            predicted peak, when a plan can still use them; it also bounds the forecast frames'
            share of the per-frame cost).
        min_duration_s, max_duration_s, prior_duration_s: ``"grid"``: range and prior
            (geometric centre) of the minimum-jerk duration ``T`` [s].
        max_turn_deg: ``"grid"``: cap on the predicted path's turn over the horizon [deg].
        fast_fraction: The fast phase is where speed >= this fraction of the peak.
        forecast_method: ``"chain"`` (default: the robot's joint chain on one minimum-jerk
            clock, ~20 us per forecast compiled, ~0.5 ms in numpy;
            :mod:`throwopt.operator.forecast.chain`), ``"arm"`` (swing-twist coordinates on one
            clock, ~1 ms; the chain's fallback, :mod:`throwopt.operator.forecast.arm`) or
            ``"grid"`` (the hand's speed bell by a numpy grid search, ~350 us; the fallback of
            both, :mod:`throwopt.operator.forecast.grid`).
        grid_prior_weight: The grid variant's weight of the log-duration prior (relative to the
            mean squared speed residual over the squared current speed).
        arm_search_s: ``"arm"``: the anchor (largest elbow flexion) is sought this far back [s].
        arm_pre_s: ``"arm"``: the fit starts this long before the anchor [s].
        arm_min_duration_s, arm_max_duration_s: ``"arm"``: range of the clock's duration ``T``
            [s].
        arm_grid_size: ``"arm"``: grid points per axis (duration, phase).
        arm_prior_duration_s, arm_log_duration_sigma: ``"arm"``: log-normal prior on ``T``
            (geometric centre [s], standard deviation of ``ln T``).
        arm_elbow_end_deg, arm_elbow_end_sigma_deg: ``"arm"``: prior on the elbow flexion the
            extension ends at [deg] (mean, standard deviation).
        arm_angle_sigma_rad: ``"arm"``: residual scale of the swing, twist and flexion [rad].
        first_forecast_min_extension_deg: ``"chain"``, ``"arm"``: the first forecast waits
            until the elbow has extended this much [deg] (0: forecast when the rules hold) ...
        first_forecast_extension_window_s: ... from its largest flexion of this last stretch
            [s] (a fast extension, not the wind-up's drift) ...
        first_forecast_max_delay_s: ... but at most this long after the rules held [s].
        is_first_forecast_gated: After that wait, the first forecast (the one a plan is made
            on) is emitted only when the motion determines it: the hand gains speed (its
            tangential acceleration is positive), the forecast is a model of the arm or the
            hand's path (not the ``"grid"`` fallback) with its peak still ahead, and it is due:
            its predicted peak is at most ``first_forecast_max_lead_s`` away, or at most
            ``first_forecast_max_early_lead_s`` away with the hand at
            ``first_forecast_min_speed_fraction`` of its forecast peak or its error bounds
            within ``first_forecast_max_speed_bound`` and
            ``first_forecast_max_azimuth_bound_deg``. Until then the throw is in progress
            without an event; it is emitted at the throw's end at the latest (a slow start
            none of whose forecasts put the peak ``refit_interval_s`` ahead is dropped then).
            False: emitted after the elbow's wait.
        first_forecast_path_max_speed_fraction: While a slow start's first forecast waits for
            the elbow, a hand-path forecast (``"line_min_jerk"``) may be issued if it is due
            (the bounds or the speed fraction below) and the hand is below this fraction of its
            forecast peak: it still has speed to gain (an arm let down or a hand coasting has
            none). 0: never before the elbow extends.
        first_forecast_max_lead_s: See ``is_first_forecast_gated`` [s].
        first_forecast_max_early_lead_s: See ``is_first_forecast_gated`` [s] (a forecast
            that puts its peak further away has not settled: its peak is too low and late).
        first_forecast_min_speed_fraction: See ``is_first_forecast_gated``.
        first_forecast_max_speed_bound: See ``is_first_forecast_gated`` (relative).
        first_forecast_max_azimuth_bound_deg: See ``is_first_forecast_gated`` [deg].
        chain_grid_size: ``"chain"``: coarse grid points per axis (duration, phase).
        chain_zoom_steps: ``"chain"``: 7 x 7 zoom grids after the coarse one, each of a third
            of the previous spacing.
        chain_min_swing_deg: ``"chain"``: below this upper-arm swing since the anchor [deg]
            the swing plane is undefined and the forward axis is used.
        chain_max_rms_deg: ``"chain"``: the reliability criterion: a fit whose RMS residual
            exceeds this [deg] falls back to the ``"arm"`` forecast.
        chain_clocks: ``"chain"``: 1: all four joints on one clock; 2: the shoulder's pitch
            and roll on one clock, the yaw and elbow on a second, lagging one, the two fitted
            jointly (:mod:`throwopt.operator.forecast.lagged`); 0 (default): the one-clock
            forecast, its direction from the two clocks when they explain the angles better
            (``lagged.prefers_lagged``) and the one-clock RMS residual exceeds
            ``chain_two_clock_ratio`` times theirs (about 2x the kernel's cost).
        chain_two_clock_ratio: See ``chain_clocks`` (0).
        chain_two_clock_speed_weight: ``chain_clocks=0``: where the two clocks give the direction
            (and both peaks are ahead), their peak time and this weight on their peak speed in a
            geometric blend with the one clock's (0: the one clock's speed and time).
        line_max_rms_m: When the chain does not fit (``chain_max_rms_deg``), the hand-line
            forecast (:mod:`throwopt.operator.forecast.line`: the hand on a straight line on one
            minimum-jerk clock) is taken if its RMS residual is at most this [m], before the
            ``"arm"`` fallback. 0: off.
        line_start_fraction: The hand-line fit starts where the hand was last slower than this
            fraction of its speed (nearly still: the fit sees the movement's onset).
        line_restart_fraction: Where that path is not one smooth line (RMS residual above
            ``line_max_rms_m``: the trunk carried the hand, a wind-up flowed into the throw),
            the fit starts again where the hand was last slower than this fraction of it.
        line_position_sigma_m: The hand-line fit's residual scale of the hand positions [m]
            (the markers' noise; it weighs the samples against the duration and path-end
            priors).
        line_bow_sigma_m: The hand-line fit's prior on how far the path bows: the coefficient
            of ``m^2`` is normal with this standard deviation [m] (a path bowed by ``d`` at its
            middle has a coefficient of about ``4 d``); 0: a straight line only.
        line_bow_min_f: The bowed path replaces the straight line when the F statistic of
            its three bow coefficients (at the line's clock) is at least this.
        line_min_samples, line_min_span_s: The hand-line fit needs at least
            ``line_min_samples`` hand samples of the movement (since its start, above), or 4
            (the bow's F test needs them) that span at least ``line_min_span_s`` [s]: the clock
            needs a stretch of the movement in time.
        compiled_forecast: Run the forecasts (``"chain"``, its hand-line fallback, ``"arm"``,
            ``"grid"``) and the baseline in the compiled kernel
            (:mod:`throwopt.operator.forecast.kernel`: one C call each, 10-45 us instead of
            0.5-2 ms; equal to the numpy reference to rounding). False, or no C compiler on the
            machine: the numpy reference.
        forecast_speed_scale: The operator's correction of every forecast (fitted by
            ``throwopt calibrate``, ``docs/calibration.md``; the defaults change nothing): the
            peak speed is multiplied by this ...
        forecast_azimuth_offset_deg: ... this is added to the azimuth [deg] ...
        forecast_elevation_offset_deg: ... and this to the elevation [deg] (the sum kept in
            -90..90 deg), each in full for a forecast made at least
            ``forecast_correction_lead_s`` before its predicted peak ...
        forecast_correction_lead_s: ... and in proportion to its lead for one made nearer its
            peak (a forecast at the peak is the measured speed, and needs none) [s]; 0: in full
            at every lead.
    """

    min_forward_speed_mps: float = 0.0
    min_start_speed_mps: float = 2.4
    max_hand_ahead_of_elbow_m: float = 0.0
    min_hand_height_m: float = 0.0
    min_peak_speed_mps: float = 0.0
    min_elbow_speed_fraction: float = 0.2
    max_forearm_only_speed_mps: float = 8.5
    elbow_speed_window_s: float = 0.025
    max_descent_fraction: float = 0.9
    min_extension_xy_m: float = 0.12
    max_end_speed_mps: float = 3.0
    end_speed_fraction: float = 0.5
    max_throw_duration_s: float = 1.5
    min_rest_s: float = 0.3
    velocity_window_s: float = 0.03
    min_fit_samples: int = 4
    max_marker_hold_s: float = 0.1
    max_crossing_gap_s: float = 0.05
    max_marker_speed_mps: float = 60.0
    marker_noise_m: float = 0.02
    marker_jump_frames: int = 12
    forward_azimuth_deg: float = 0.0
    fit_window_s: float = 0.1
    horizon_s: float = 0.3
    refit_interval_s: float = 0.01
    max_refits: int = 3
    min_duration_s: float = 0.08
    max_duration_s: float = 0.5
    prior_duration_s: float = 0.14
    max_turn_deg: float = 150.0
    fast_fraction: float = 0.5
    forecast_method: str = "chain"
    grid_prior_weight: float = 0.002
    arm_search_s: float = 0.25
    arm_pre_s: float = 0.02
    arm_min_duration_s: float = 0.04
    arm_max_duration_s: float = 0.4
    arm_grid_size: int = 20
    arm_prior_duration_s: float = 0.12
    arm_log_duration_sigma: float = 1.0
    arm_elbow_end_deg: float = 20.0
    arm_elbow_end_sigma_deg: float = 15.0
    arm_angle_sigma_rad: float = 0.02
    first_forecast_min_extension_deg: float = 5.0
    first_forecast_extension_window_s: float = 0.03
    first_forecast_max_delay_s: float = 0.1
    is_first_forecast_gated: bool = True
    first_forecast_path_max_speed_fraction: float = 0.9
    first_forecast_max_lead_s: float = 0.035
    first_forecast_max_early_lead_s: float = 0.05
    first_forecast_min_speed_fraction: float = 0.5
    first_forecast_max_speed_bound: float = 0.15
    first_forecast_max_azimuth_bound_deg: float = 5.0
    chain_grid_size: int = 12
    chain_zoom_steps: int = 2
    chain_min_swing_deg: float = 2.0
    chain_max_rms_deg: float = 1.0
    chain_clocks: int = 0
    chain_two_clock_ratio: float = 1.15
    chain_two_clock_speed_weight: float = 0.5
    line_max_rms_m: float = 0.005
    line_start_fraction: float = 0.05
    line_restart_fraction: float = 0.2
    line_position_sigma_m: float = 0.002
    line_bow_sigma_m: float = 0.3
    line_bow_min_f: float = 5.0
    line_min_samples: int = 6
    line_min_span_s: float = 0.02
    compiled_forecast: bool = True
    forecast_speed_scale: float = 1.0
    forecast_azimuth_offset_deg: float = 0.0
    forecast_elevation_offset_deg: float = 0.0
    forecast_correction_lead_s: float = 0.0

    def __post_init__(self) -> None:
        positive = (
            "min_start_speed_mps",
            "min_extension_xy_m",
            "max_end_speed_mps",
            "end_speed_fraction",
            "max_throw_duration_s",
            "velocity_window_s",
            "max_marker_hold_s",
            "max_marker_speed_mps",
            "marker_noise_m",
            "fit_window_s",
            "horizon_s",
            "refit_interval_s",
            "min_duration_s",
            "prior_duration_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"DetectorConfig.{name}={value!r} must be a finite value > 0")
        if not (isinstance(self.marker_jump_frames, int) and self.marker_jump_frames >= 1):
            raise ConfigError(
                f"DetectorConfig.marker_jump_frames={self.marker_jump_frames} must be an int >= 1"
            )
        if self.min_fit_samples < 4:
            raise ConfigError(
                f"DetectorConfig.min_fit_samples={self.min_fit_samples} must be >= 4 "
                "(a quadratic fit needs 3 samples plus one for noise)"
            )
        if not self.max_duration_s > self.min_duration_s:
            raise ConfigError(
                f"DetectorConfig.max_duration_s={self.max_duration_s} must exceed "
                f"min_duration_s={self.min_duration_s}"
            )
        if self.forecast_method not in FORECAST_METHODS:
            raise ConfigError(
                f"DetectorConfig.forecast_method={self.forecast_method!r}: expected one of "
                f"{FORECAST_METHODS}"
            )
        for name in (
            "arm_search_s",
            "arm_min_duration_s",
            "arm_prior_duration_s",
            "arm_log_duration_sigma",
            "arm_elbow_end_sigma_deg",
            "arm_angle_sigma_rad",
            "first_forecast_extension_window_s",
            "line_position_sigma_m",
        ):
            value = getattr(self, name)
            if not value > 0.0:
                raise ConfigError(f"DetectorConfig.{name}={value!r} must be > 0")
        if not self.arm_max_duration_s > self.arm_min_duration_s:
            raise ConfigError(
                f"DetectorConfig.arm_max_duration_s={self.arm_max_duration_s} must exceed "
                f"arm_min_duration_s={self.arm_min_duration_s}"
            )
        if self.arm_grid_size < 4:
            raise ConfigError(f"DetectorConfig.arm_grid_size={self.arm_grid_size} must be >= 4")
        if self.chain_grid_size < 4:
            raise ConfigError(f"DetectorConfig.chain_grid_size={self.chain_grid_size} must be >= 4")
        if self.chain_zoom_steps < 0:
            raise ConfigError(
                f"DetectorConfig.chain_zoom_steps={self.chain_zoom_steps} must be >= 0"
            )
        if self.chain_clocks not in (0, 1, 2):
            raise ConfigError(
                f"DetectorConfig.chain_clocks={self.chain_clocks}: expected 1 (one clock), "
                "2 (shoulder and yaw/elbow clocks) or 0 (the better of the two)"
            )
        if not self.chain_two_clock_ratio >= 1.0:
            raise ConfigError(
                f"DetectorConfig.chain_two_clock_ratio={self.chain_two_clock_ratio} must be >= 1"
            )
        if not 0.0 <= (weight := self.chain_two_clock_speed_weight) <= 1.0:
            raise ConfigError(f"DetectorConfig.chain_two_clock_speed_weight={weight} not in [0, 1]")
        if not self.chain_max_rms_deg > 0.0:
            raise ConfigError(
                f"DetectorConfig.chain_max_rms_deg={self.chain_max_rms_deg} must be > 0 deg"
            )
        if not 0.0 < self.chain_min_swing_deg < 90.0:
            raise ConfigError(
                f"DetectorConfig.chain_min_swing_deg={self.chain_min_swing_deg} not in (0, 90) deg"
            )
        if self.arm_pre_s < 0.0 or self.first_forecast_min_extension_deg < 0.0:
            raise ConfigError(
                "DetectorConfig.arm_pre_s and first_forecast_min_extension_deg must be >= 0"
            )
        if self.first_forecast_max_delay_s < 0.0:
            raise ConfigError(
                f"DetectorConfig.first_forecast_max_delay_s={self.first_forecast_max_delay_s} "
                "must be >= 0"
            )
        for name in (
            "min_peak_speed_mps",
            "min_elbow_speed_fraction",
            "max_descent_fraction",
            "max_forearm_only_speed_mps",
            "elbow_speed_window_s",
            "line_max_rms_m",
            "line_start_fraction",
            "line_bow_sigma_m",
            "line_bow_min_f",
            "line_min_span_s",
            "first_forecast_max_lead_s",
            "first_forecast_max_early_lead_s",
            "first_forecast_path_max_speed_fraction",
            "first_forecast_min_speed_fraction",
            "first_forecast_max_speed_bound",
            "first_forecast_max_azimuth_bound_deg",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"DetectorConfig.{name}={value!r} must be a finite value >= 0")
        if not (isinstance(self.line_min_samples, int) and self.line_min_samples >= 4):
            raise ConfigError(
                f"DetectorConfig.line_min_samples={self.line_min_samples!r} must be an integer >= 4"
            )
        for name in ("line_start_fraction", "line_restart_fraction"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ConfigError(f"DetectorConfig.{name}={getattr(self, name)!r} not in (0, 1)")
        if not 0.0 < self.fast_fraction < 1.0:
            raise ConfigError(f"DetectorConfig.fast_fraction={self.fast_fraction} not in (0, 1)")
        if self.min_rest_s < 0.0:
            raise ConfigError(f"DetectorConfig.min_rest_s={self.min_rest_s} must be >= 0 s")
        if not (math.isfinite(self.forecast_speed_scale) and self.forecast_speed_scale > 0.0):
            raise ConfigError(
                f"DetectorConfig.forecast_speed_scale={self.forecast_speed_scale!r} must be a "
                "finite value > 0"
            )
        for name in ("forecast_azimuth_offset_deg", "forecast_elevation_offset_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and abs(value) <= 90.0):
                raise ConfigError(f"DetectorConfig.{name}={value!r} must be within -90..90 deg")
        if not (
            math.isfinite(self.forecast_correction_lead_s) and self.forecast_correction_lead_s >= 0
        ):
            raise ConfigError(
                f"DetectorConfig.forecast_correction_lead_s={self.forecast_correction_lead_s!r} "
                "must be a finite value >= 0 s"
            )
        if not (math.isfinite(self.max_crossing_gap_s) and self.max_crossing_gap_s >= 0.0):
            raise ConfigError(
                f"DetectorConfig.max_crossing_gap_s={self.max_crossing_gap_s} must be >= 0 s"
            )
