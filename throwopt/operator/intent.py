"""The throw detector: a small state machine fed one ``ArmFrame`` at a time.

Rules (the original system, §III.A), evaluated on every frame in the detector's *forward frame*
(the recording frame turned about z by ``DetectorConfig.forward_azimuth_deg``; 0 = the operator
faces +x as the recording format says):

Start, when all four hold at once (``idle`` -> ``throwing``):
  1. the hand moves forward: ``vx > min_forward_speed_mps`` (default 0);
  2. the hand is fast: ``|v| > min_start_speed_mps``;
  3. the hand is behind the elbow: ``hand_x - elbow_x < max_hand_ahead_of_elbow_m`` (default 0),
     at this hand sample or at the previous one (at most ``max_crossing_gap_s`` old: the hand
     may pass the elbow while it is occluded, or between two samples at 120 Hz);
  4. the hand is raised: ``hand_z - shoulder_z > min_hand_height_m``.
End, when all three hold (``throwing`` -> ``idle``):
  1. a throw is in progress;
  2. the arm is extended: the hand-elbow distance in the xy-plane ``> min_extension_xy_m``;
  3. the hand is slow: ``|v| < max_end_speed_mps``.
Two safety additions, both reported: a throw also ends after ``max_throw_duration_s`` (reason
``"timeout"``), and a new throw cannot start within ``min_rest_s`` of the last end.

Velocities come from a causal local quadratic fit of the hand positions over the last
``velocity_window_s`` seconds (a time window, not a sample count, so any frame rate and uneven
timestamps work; occluded frames are simply absent from the fit). The window stretches up to
2.5x while it holds fewer than ``min_fit_samples``; with fewer still there is no estimate and no
rule that needs one holds.

The forecast (:class:`Forecast`). The first one is made when the start rules hold, or -- with
the ``"chain"`` (default) and ``"arm"`` forecasts -- as soon after as the elbow has begun to
extend (``first_forecast_min_extension_deg`` below its largest flexion of the last
``first_forecast_extension_window_s``; at most ``first_forecast_max_delay_s`` later): before
that the fast phase's clock cannot be fitted (on the synthetic operator the elbow is already
extending when the rules hold, so there is no wait). :class:`ThrowStarted` carries it, with the
time the rules held (``t_rules_s``). Then it is refined every ``refit_interval_s`` (at most
``max_refits`` times, and not after the predicted peak) as :class:`ForecastUpdated`; each refit
fits more of the movement, so the errors fall (``throwopt bench detect`` lists them per refit).

The default forecast, ``"chain"`` (:meth:`ThrowDetector._forecast_chain`; ``docs/forecast.md``
has the measurements): the operator's arm as the robot's joint chain, every joint on one
minimum-jerk clock.

* **Samples fitted:** the shoulder, elbow and hand markers (recording frame, rows with all
  three visible) from ``arm_pre_s`` before the elbow's largest flexion in the last
  ``arm_search_s`` (the cocked pose, the anchor) up to the forecast time.
* **Frame:** the vertical plane the upper arm swings in: its azimuth ``phi`` is that of the
  swing axis ``u_anchor x u_now`` (a forward swing turns about the frame's +y, as a falling
  shoulder pitch does); below ``chain_min_swing_deg`` of swing, the forward axis. Gravity fixes
  z; nothing else depends on the recording frame's axes (the rotation check in the benchmark).
* **Coordinates:** per sample the four joint angles of the robot's chain in that frame (pitch
  about -y, roll about -x, yaw about -z along the upper arm, elbow about -y; zero = hanging;
  :func:`_chain_angles`), from the upper-arm and forearm directions.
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
* **Two clocks** (``chain_clocks`` 2, or 0 for the better of one and two): the shoulder's pitch
  and roll on one clock, the yaw and elbow on another (each fitted as above; the elbow prior on
  the second). The default generator moves on one clock; real throws are sequenced proximal to
  distal, and a 10 ms later elbow already turns the one-clock forecast by ~26 deg (the
  benchmark's model-mismatch check; ``chain_clocks=0`` recovers part of it at ~1.6x the cost).
* **Prediction:** the hand every 2.5 ms from the first fitted sample to the end of the movement
  (at most ``horizon_s`` ahead): the chain's forward kinematics with the operator's mean
  segment lengths, the shoulder moving at its velocity of the last 30 ms, offset to the observed
  current hand. The peak speed (at least the fastest causal speed already seen), its time, and
  the direction of the displacement over the predicted fast phase (speed >= ``fast_fraction``
  of the peak) are read off it: the truth's definition.
* **Cost:** by default (``compiled_forecast``) one C call of the compiled kernel
  (:mod:`throwopt.operator.forecast_kernel`: the same algorithm, operation for operation, on the ring
  buffers in place; equal to the numpy reference to ~1e-13), about 10 us per forecast on the
  development VM (warm caches), and the forecast frames cost 25-40 us in all. A first
  forecast comes once per throw, after a thousand frames that did not run its code: on a frame
  or two before it, when the hand moves forward faster than 0.3 ``min_start_speed_mps`` and
  would pass ``min_start_speed_mps`` within 20 ms at its current acceleration, the detector
  runs the kernel once with one grid row per level and discards the result (a "warm" frame,
  about 35 us on the development VM, changing no event), so that the first forecast does not
  pay for cold caches (see ``docs/forecast.md``). The numpy reference
  (``compiled_forecast=False``, or no C compiler) costs 0.4-0.6 ms (about 130 numpy calls at
  3-5 us each); the rule path is ~7-12 us.

The previous default, ``"arm"`` (:meth:`ThrowDetector._forecast_arm`): a minimum-jerk movement
of the whole arm on one clock, mapped to the hand through the operator's own arm.

* **Samples fitted:** as for ``"chain"``.
* **Coordinates:** per sample the upper arm's direction ``u`` and hinge axis ``y = u x f``
  (from the markers), written relative to the anchor as a *swing* (log map of ``u``: angle
  times unit tangent, 3 numbers) and a *twist* (the hinge's turn about ``u``, i.e. humeral
  rotation), and the elbow flexion ``theta``: 5 numbers, no use of the frame's axes.
* **Model, parameters, prediction:** as for ``"chain"`` on these five coordinates, on an
  ``arm_grid_size`` x ``arm_grid_size`` grid without zoom; the prediction maps swing, twist and
  flexion back to the hand.
* **Cost:** about 1 ms per forecast.
* **Limits (measured by ``throwopt bench detect``):** a swing-twist path is not a joint chain's:
  on the synthetic operator the first forecast keeps a bias (speed ~ -10 %, azimuth ~ +4 deg)
  and meets 15 % / 5 deg on 30-60 % of the throws. On the real pitches its errors are smaller
  than the chain's, hence the fallback.

The previous default, ``forecast_method="grid"`` (:meth:`ThrowDetector._forecast_grid`):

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
* Its speed samples lag (a 30 ms causal window over a 40-100 ms rise) and a constant-curvature
  path turns too little (real throws turn faster and faster): speed errors up to +250 % on the
  synthetic set, real-pitch azimuths 9-105 deg off. ``"closed_form"`` is the same model in one
  pass of plain floats (~30 us), with the onset pinned at the last speed minimum.

A third variant, ``forecast_method="joint"`` (``ThrowDetector._forecast_joint``), forecasts in
joint space: minimum jerk on the elbow flexion (from its last maximum to a ~30 deg end prior, the
duration by a small grid with a log-normal prior), the upper arm turning on about its current
angular-velocity axis at a linearly decaying rate, mapped through the operator's own segment
lengths (from the markers) to the hand. It is rotation-covariant (no use of the frame's axes). On
the real pitches it halves the speed error of the grid on CMU but not the azimuth error, and it
fails the synthetic set (whose elbow ends near 9 deg, not 30): see ``throwopt bench detect``.
It is not the default.

The baseline (:func:`constant_acceleration_forecast`) extrapolates the current causal position,
velocity and acceleration at constant acceleration over the same horizon (2.5 ms samples,
vectorised) and reads the same figures off that path.

Per-frame cost: the rule path uses plain floats and preallocated ring buffers (the arm and
history rings are numpy arrays seen through memoryviews, which the compiled kernel reads in
place; while the first forecast waits, the elbow check is one kernel call); numpy is otherwise
only used by the reference forecasts and the other methods, on the first-forecast and refit
frames. ``throwopt bench detect`` measures both paths.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import MutableSequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from throwopt.errors import ConfigError, RecordingError
from throwopt.operator.forecast_kernel import BoundKernel, load_kernel
from throwopt.operator.recording import ArmFrame, Recording

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "FORECAST_METHODS",
    "DetectorConfig",
    "Forecast",
    "ForecastUpdated",
    "HandMotion",
    "ThrowDetector",
    "ThrowEnded",
    "ThrowEvent",
    "ThrowStarted",
    "centred_speed_at",
    "constant_acceleration_forecast",
    "hand_motion",
    "learn_forward_azimuth_deg",
]


#: The forecast variants (``DetectorConfig.forecast_method``).
FORECAST_METHODS = ("chain", "arm", "grid", "closed_form", "joint")


# ---------------------------------------------------------------------------------------- config
@dataclass(frozen=True, slots=True)
class DetectorConfig:
    """Thresholds and parameters of :class:`ThrowDetector` (SI units; the rule thresholds were
    tuned on synthetic seed 1 and the real pitches, the ``arm_*`` forecast on synthetic seeds 5
    and 6, the ``chain_*`` settings on seeds 1 and 5 (``chain_max_rms_deg``: twice the p90
    residual of seed 5); ``throwopt bench detect`` evaluates seeds 2 and 11-13).

    Attributes:
        min_forward_speed_mps: Start rule 1: the hand's forward velocity must exceed this [m/s].
        min_start_speed_mps: Start rule 2: the hand speed must exceed this [m/s].
        max_hand_ahead_of_elbow_m: Start rule 3: ``hand_x - elbow_x`` (forward frame) must be
            below this [m]; 0 is the original rule "hand x < elbow x".
        min_hand_height_m: Start rule 4: ``hand_z - shoulder_z`` must exceed this [m].
        max_crossing_gap_s: Start rule 3 also holds when the hand was behind the elbow (and
            raised) at its previous sample, at most this long ago [s]: the hand can pass the
            elbow between two samples while its speed passes the threshold (an occlusion burst
            at that moment, or 120 Hz), and then the four rules never hold on one frame and the
            throw goes unseen. 0: the original rule only.
        min_extension_xy_m: End rule 2: hand-elbow distance in the xy-plane above this [m].
        max_end_speed_mps: End rule 3: hand speed below this [m/s].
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
            [deg] (0: the operator faces +x). See :func:`learn_forward_azimuth_deg`.
        fit_window_s: The forecast fits the speed estimates of this last stretch of time [s].
        horizon_s: The forecast predicts this far ahead [s] (300 ms as in the original system).
        refit_interval_s: Re-forecast at most this often while a throw lasts [s].
        max_refits: At most this many refits per throw (they cover the time before the
            predicted peak, when a plan can still use them; it also bounds the forecast frames'
            share of the per-frame cost).
        min_duration_s, max_duration_s, prior_duration_s: Grid range and prior (geometric
            centre) of the minimum-jerk duration ``T`` [s].
        prior_weight: Weight of the log-duration prior relative to the mean squared speed
            residual (relative to the squared current speed).
        max_turn_deg: Cap on the predicted path's turn over the horizon [deg].
        fast_fraction: The fast phase is where speed >= this fraction of the peak.
        forecast_method: ``"chain"`` (default: the robot's joint chain on one minimum-jerk
            clock, ~20 us per forecast compiled, ~0.5 ms in numpy, see the module docstring),
            ``"arm"`` (the previous
            default: swing-twist coordinates on one clock, ~1 ms), ``"grid"`` (the hand's speed bell by a
            numpy grid search, ~350 us), ``"closed_form"`` (the same in one pass of plain
            floats, ~30 us; the onset is pinned at the last speed minimum, which biases it low)
            or ``"joint"`` (elbow and upper arm in joint space, separate clocks).
        grid_prior_weight: The grid variant's weight of the log-duration prior (relative to the
            mean squared speed residual over the squared current speed); ``prior_weight`` is the
            closed form's weight of its prior pseudo-sample [s^2].
        joint_elbow_end_deg: ``"joint"`` forecast: the elbow flexion the extension ends at [deg]
            (the prior end point; real pitches end near 30 deg).
        joint_elbow_prior_duration_s: ``"joint"``: geometric centre of the log-normal prior on
            the elbow extension's minimum-jerk duration [s].
        joint_prior_weight: ``"joint"``: weight of that prior relative to the mean squared elbow
            angle residual over (10 deg)^2.
        joint_upper_arm_decay_s: ``"joint"``: the upper arm's angular rate is assumed to fall
            linearly to zero over this time [s] (``inf``: it keeps its current rate).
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
        chain_grid_size: ``"chain"``: coarse grid points per axis (duration, phase).
        chain_zoom_steps: ``"chain"``: 7 x 7 zoom grids after the coarse one, each of a third
            of the previous spacing.
        chain_min_swing_deg: ``"chain"``: below this upper-arm swing since the anchor [deg]
            the swing plane is undefined and the forward axis is used.
        chain_max_rms_deg: ``"chain"``: the reliability criterion: a fit whose RMS residual
            exceeds this [deg] falls back to the ``"arm"`` forecast.
        chain_clocks: ``"chain"``: 1 (default): all four joints on one clock; 2: the shoulder's
            pitch and roll on one clock, the yaw and elbow on another (proximal-to-distal
            sequencing); 0: both fits, the two-clock one when the one-clock RMS residual
            exceeds ``chain_two_clock_ratio`` times the two-clock one (about 1.6x the cost).
        chain_two_clock_ratio: See ``chain_clocks`` (0).
        compiled_forecast: Run the one-clock ``"chain"`` forecast and the baseline in the
            compiled kernel (:mod:`throwopt.operator.forecast_kernel`: one C call each, about 10 us
            instead of ~0.5 ms; equal to the numpy reference to rounding). False, or no C
            compiler on the machine: the numpy reference. Other methods and ``chain_clocks``
            other than 1 always run in numpy.
    """

    min_forward_speed_mps: float = 0.0
    min_start_speed_mps: float = 7.0
    max_hand_ahead_of_elbow_m: float = 0.0
    min_hand_height_m: float = 0.0
    min_extension_xy_m: float = 0.12
    max_end_speed_mps: float = 3.0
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
    prior_weight: float = 0.002
    max_turn_deg: float = 150.0
    fast_fraction: float = 0.5
    forecast_method: str = "chain"
    grid_prior_weight: float = 0.002
    joint_elbow_end_deg: float = 30.0
    joint_elbow_prior_duration_s: float = 0.07
    joint_prior_weight: float = 0.3
    joint_upper_arm_decay_s: float = 0.1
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
    chain_grid_size: int = 12
    chain_zoom_steps: int = 2
    chain_min_swing_deg: float = 2.0
    chain_max_rms_deg: float = 1.0
    chain_clocks: int = 1
    chain_two_clock_ratio: float = 1.15
    compiled_forecast: bool = True

    def __post_init__(self) -> None:
        positive = (
            "min_start_speed_mps",
            "min_extension_xy_m",
            "max_end_speed_mps",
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
            "joint_elbow_prior_duration_s",
            "joint_upper_arm_decay_s",
            "arm_search_s",
            "arm_min_duration_s",
            "arm_prior_duration_s",
            "arm_log_duration_sigma",
            "arm_elbow_end_sigma_deg",
            "arm_angle_sigma_rad",
            "first_forecast_extension_window_s",
        ):
            value = getattr(self, name)
            if not value > 0.0:
                raise ConfigError(f"DetectorConfig.{name}={value!r} must be > 0")
        if not 0.0 <= self.joint_elbow_end_deg < 180.0:
            raise ConfigError(
                f"DetectorConfig.joint_elbow_end_deg={self.joint_elbow_end_deg} not in [0, 180) deg"
            )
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
        if not 0.0 < self.fast_fraction < 1.0:
            raise ConfigError(f"DetectorConfig.fast_fraction={self.fast_fraction} not in (0, 1)")
        if self.min_rest_s < 0.0 or self.prior_weight < 0.0:
            raise ConfigError("DetectorConfig.min_rest_s and prior_weight must be >= 0")
        if not (math.isfinite(self.max_crossing_gap_s) and self.max_crossing_gap_s >= 0.0):
            raise ConfigError(
                f"DetectorConfig.max_crossing_gap_s={self.max_crossing_gap_s} must be >= 0 s"
            )


#: The detector warms the compiled forecast (:meth:`ThrowDetector._warm`) on the frames where
#: the hand moves forward faster than ``_WARM_SPEED_FRACTION`` of ``min_start_speed_mps`` and,
#: at its current acceleration, would pass ``min_start_speed_mps`` within ``_WARM_AHEAD_S``
#: [s] (and on those where the speed rules hold but the hand's position rules do not), at
#: most once per ``_WARM_INTERVAL_S`` [s].
_WARM_SPEED_FRACTION = 0.3
_WARM_AHEAD_S = 0.02
_WARM_INTERVAL_S = 0.008


# ---------------------------------------------------------------------------------------- values
@dataclass(frozen=True, slots=True)
class Forecast:
    """What the operator is about to throw, predicted at ``t_s``.

    Attributes:
        t_s: Time the forecast was made (the frame's time) [s].
        peak_speed_mps: Predicted peak hand speed [m/s].
        t_peak_s: Predicted time of that peak [s].
        azimuth_deg: Direction of the hand's fast-phase displacement in the recording frame's
            xy-plane [deg] (0 = +x, +90 = +y).
        elevation_deg: Its elevation above the horizontal [deg].
        method: Which forecast made it: ``"chain_min_jerk"`` (default),
            ``"chain_two_clock_min_jerk"``, ``"arm_min_jerk"``,
            ``"min_jerk_grid"``, ``"min_jerk"`` (closed form), ``"joint_min_jerk"`` or
            ``"constant_acceleration"`` (the baseline).
        duration_s: Fitted minimum-jerk duration ``T`` [s] (NaN for the baseline).
        n_samples: Number of speed samples fitted.
    """

    t_s: float
    peak_speed_mps: float
    t_peak_s: float
    azimuth_deg: float
    elevation_deg: float
    method: str = "min_jerk"
    duration_s: float = math.nan
    n_samples: int = 0

    @property
    def lead_time_s(self) -> float:
        """How long before the predicted peak the forecast was made [s]."""
        return self.t_peak_s - self.t_s


@dataclass(frozen=True, slots=True)
class ThrowStarted:
    """A throw is under way: ``forecast`` is the first forecast (plan from this one), made at
    ``t_s``; the start rules first held at ``t_rules_s`` (<= ``t_s``: the first forecast waits,
    at most ``first_forecast_max_delay_s``, until the elbow has begun to extend; NaN: same as
    ``t_s``)."""

    t_s: float
    forecast: Forecast
    baseline: Forecast
    t_rules_s: float = math.nan

    @property
    def t_detected_s(self) -> float:
        """When the start rules held [s]."""
        return self.t_s if math.isnan(self.t_rules_s) else self.t_rules_s


@dataclass(frozen=True, slots=True)
class ForecastUpdated:
    """A refined forecast made at ``t_s`` while the throw lasts."""

    t_s: float
    forecast: Forecast


@dataclass(frozen=True, slots=True)
class ThrowEnded:
    """The throw that started at ``t_start_s`` ended at ``t_s`` (``reason``: ``"rules"`` or
    ``"timeout"``)."""

    t_s: float
    t_start_s: float
    reason: str = "rules"


ThrowEvent = ThrowStarted | ForecastUpdated | ThrowEnded


# ---------------------------------------------------------------------------------------- helpers
class _Ring:
    """Preallocated ring buffer of rows of floats: plain lists (fast for scalars), or with
    ``backed`` the rows of one ``(width, capacity)`` numpy array (``data``) seen through
    memoryviews (about 10 ns more per scalar access) that the compiled forecast reads in place."""

    __slots__ = ("capacity", "columns", "count", "data", "head")

    def __init__(self, capacity: int, width: int, *, backed: bool = False) -> None:
        self.capacity = capacity
        self.data = np.zeros((width, capacity)) if backed else None
        self.columns: list[MutableSequence[float]]
        if self.data is not None:
            self.columns = [cast(MutableSequence[float], row.data) for row in self.data]
        else:
            self.columns = [[0.0] * capacity for _ in range(width)]
        self.head = 0  # index of the next write
        self.count = 0

    def push(self, *values: float) -> None:
        head = self.head
        for column, value in zip(self.columns, values, strict=True):
            column[head] = value
        self.head = (head + 1) % self.capacity
        if self.count < self.capacity:
            self.count += 1

    def clear(self) -> None:
        self.head = 0
        self.count = 0

    def index(self, age: int) -> int:
        return (self.head - 1 - age) % self.capacity

    def arrays(self, since_s: float) -> list[np.ndarray]:
        """Entries with column 0 >= since_s, oldest first, as numpy arrays per column."""
        idx = [self.index(k) for k in range(self.count)]
        times = self.columns[0]
        idx = [i for i in idx if times[i] >= since_s][::-1]
        return [np.array([column[i] for i in idx]) for column in self.columns]


def _flexion_deg(
    shoulder: tuple[float, float, float],
    elbow: tuple[float, float, float],
    hand: tuple[float, float, float],
) -> float:
    """Elbow flexion [deg]: the angle between the upper arm and the forearm (NaN if unknown)."""
    ux, uy, uz = elbow[0] - shoulder[0], elbow[1] - shoulder[1], elbow[2] - shoulder[2]
    fx, fy, fz = hand[0] - elbow[0], hand[1] - elbow[1], hand[2] - elbow[2]
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    nf = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not (nu > 1e-9 and nf > 1e-9):  # also False for NaN
        return math.nan
    c = (ux * fx + uy * fy + uz * fz) / (nu * nf)
    return math.degrees(math.acos(min(max(c, -1.0), 1.0)))


def _rotate_z(x: float, y: float, cos_a: float, sin_a: float) -> tuple[float, float]:
    """Express a recording-frame xy vector in a frame turned by the angle (cos_a, sin_a)."""
    return cos_a * x + sin_a * y, -sin_a * x + cos_a * y


def _direction_deg(dx: float, dy: float, dz: float) -> tuple[float, float]:
    return math.degrees(math.atan2(dy, dx)), math.degrees(math.atan2(dz, math.hypot(dx, dy)))


def _fast_phase_direction(
    t: np.ndarray, pos: np.ndarray, speed: np.ndarray, fraction: float
) -> tuple[float, float, float, float]:
    """Peak speed, its time, and the azimuth/elevation [deg] of the displacement over the
    contiguous interval around the peak where ``speed >= fraction * peak``."""
    k = int(np.argmax(speed))
    peak = float(speed[k])
    below = speed < fraction * peak
    before = np.flatnonzero(below[:k])
    after = np.flatnonzero(below[k + 1 :])
    lo = int(before[-1]) + 1 if before.size else 0
    hi = k + int(after[0]) if after.size else len(speed) - 1
    if hi == lo:
        lo, hi = max(lo - 1, 0), min(hi + 1, len(speed) - 1)
    d = pos[hi] - pos[lo]
    az, el = _direction_deg(float(d[0]), float(d[1]), float(d[2]))
    return peak, float(t[k]), az, el


# ---------------------------------------------------------------------------------------- detector
class ThrowDetector:
    """Throw detection and the minimum-jerk forecast, one frame at a time.

    Usage::

        detector = ThrowDetector(DetectorConfig())
        for frame in recording.frames():
            for event in detector.update(frame):
                ...  # ThrowStarted / ForecastUpdated / ThrowEnded

    ``update`` uses the frame's own time ``frame.t_s`` (it must increase); the detector keeps no
    clock of its own. A frame with the hand occluded only advances time.
    """

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        cfg = self.config
        angle = math.radians(cfg.forward_azimuth_deg)
        self._cos = math.cos(angle)
        self._sin = math.sin(angle)
        # hand samples (t, x, y, z) in the forward frame, relative times kept as absolute floats
        self._hand = _Ring(256, 4)
        # per-frame estimates (t, speed, vx, vy, vz, ax, ay, az, px, py, pz) for the forecast
        self._history = _Ring(512, 11, backed=True)
        # (t, shoulder xyz, elbow xyz, hand xyz) in the recording frame, for the forecasts
        self._arm = _Ring(256, 10, backed=True)
        # the "arm" forecast's grid: durations (n, 1) and onsets relative to now (n, n)
        n = cfg.arm_grid_size
        durations = np.geomspace(cfg.arm_min_duration_s, cfg.arm_max_duration_s, n)[:, None]
        self._arm_grid = (durations, -np.linspace(0.02, 0.95, n)[None, :] * durations)
        # the "chain" forecast's coarse grid: log-durations (n,) and phases (n,)
        m = cfg.chain_grid_size
        log_t = np.linspace(math.log(cfg.arm_min_duration_s), math.log(cfg.arm_max_duration_s), m)
        phases = np.linspace(0.02, 0.95, m)
        self._chain_grid = (
            np.repeat(log_t, m),
            np.tile(phases, m),
            float(log_t[1] - log_t[0]),
            float(phases[1] - phases[0]),
        )
        # the compiled chain forecast and baseline (None: the numpy reference)
        self._kernel: BoundKernel | None = None
        kernel = load_kernel() if cfg.compiled_forecast else None
        arm_data, history_data = self._arm.data, self._history.data
        if kernel is not None and arm_data is not None and history_data is not None:
            parameters = _chain_kernel_parameters(cfg, log_t, phases)
            self._kernel = kernel.bind(arm_data, history_data, parameters)
        self._chain_in_kernel = (
            self._kernel is not None and cfg.forecast_method == "chain" and cfg.chain_clocks == 1
        )
        # the first forecast frame's kernel results (time, chain status, baseline status),
        # computed in one call and consumed by _issue_first on the same frame
        self._prefetched: tuple[float, int, int] | None = None
        self._max_chain_rms_rad = math.radians(cfg.chain_max_rms_deg)
        self._elbow: tuple[float, float, float, float] | None = None  # (t, x, y, z)
        self._shoulder: tuple[float, float, float, float] | None = None
        #: (t, whether start rules 3 and 4 held) at the last hand sample with an elbow
        self._position_before: tuple[float, bool] | None = None
        #: per marker (hand, elbow, shoulder): its last plausible sample (t, x, y, z) and the
        #: glitches since
        self._marker_last: list[tuple[float, float, float, float] | None] = [None, None, None]
        self._marker_glitches = [0, 0, 0]  # in a row, agreeing with each other
        self._marker_candidate: list[tuple[float, float, float, float] | None] = [None, None, None]
        #: marker samples left out as glitches (non-finite, or faster than max_marker_speed_mps)
        self.glitches = 0
        self._last_t = -math.inf
        self._in_throw = False
        self._t_start = math.nan
        self._t_last_end = -math.inf
        self._t_last_fit = -math.inf
        self._t_last_warm = -math.inf  # the last frame _warm ran on
        self._pending = False  # rules held, first forecast not yet issued
        self._chain_rms_rad = math.nan  # RMS residual of the last chain fit [rad]
        #: The latest causal hand velocity [m/s] and acceleration [m/s^2] in the recording frame
        #: (NaN when unknown).
        self.velocity_mps: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self.acceleration_mps2: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        #: The forecasts of the current (or last) throw, first one first.
        self.forecasts: list[Forecast] = []
        if self._chain_in_kernel and kernel is not None and id(kernel) not in _WARMED_UP:
            _WARMED_UP.add(id(kernel))
            _warm_up(cfg)

    @property
    def is_throwing(self) -> bool:
        """True between a ThrowStarted and its ThrowEnded."""
        return self._in_throw

    @property
    def is_forecast_compiled(self) -> bool:
        """True when the forecasts run in the compiled kernel (``compiled_forecast`` and a C
        compiler on the machine; :mod:`throwopt.operator.forecast_kernel`)."""
        return self._kernel is not None

    @property
    def last_warm_s(self) -> float:
        """Time [s] of the last frame that warmed the compiled forecast before a possible
        throw (-inf: none; see ``_WARM_SPEED_FRACTION``). For cost measurements."""
        return self._t_last_warm

    @property
    def chain_fit_rms_deg(self) -> float:
        """RMS residual [deg] of the latest ``"chain"`` fit (the reliability criterion compares
        it with ``chain_max_rms_deg``); NaN before the first."""
        return math.degrees(self._chain_rms_rad)

    def _plausible(
        self, marker: int, t: float, position: tuple[float, float, float]
    ) -> tuple[float, float, float]:
        """``position`` of ``marker`` (0 hand, 1 elbow, 2 shoulder) at ``t``, or NaNs when it
        is occluded or a glitch (see ``DetectorConfig.max_marker_speed_mps``)."""
        x, y, z = position
        if x != x:  # occluded
            return position
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.glitches += 1  # never a position, and no evidence that the marker moved
            return (math.nan, math.nan, math.nan)
        sample = (t, x, y, z)
        last = self._marker_last[marker]
        if last is None or self._within_reach(last, sample):
            self._marker_last[marker] = sample
            self._marker_glitches[marker] = 0
            self._marker_candidate[marker] = None
            return position
        # away from the last plausible sample: a glitch, unless the samples away from it agree
        # with each other for marker_jump_frames in a row (the marker really moved)
        candidate = self._marker_candidate[marker]
        if candidate is not None and self._within_reach(candidate, sample):
            self._marker_glitches[marker] += 1
        else:
            self._marker_glitches[marker] = 1
        self._marker_candidate[marker] = sample
        if self._marker_glitches[marker] >= self.config.marker_jump_frames:
            self._marker_last[marker] = sample
            self._marker_glitches[marker] = 0
            self._marker_candidate[marker] = None
            return position
        self.glitches += 1
        return (math.nan, math.nan, math.nan)

    def _within_reach(
        self, a: tuple[float, float, float, float], b: tuple[float, float, float, float]
    ) -> bool:
        """Whether a marker at ``a`` (t, x, y, z) can have got to ``b``."""
        cfg = self.config
        reach = cfg.max_marker_speed_mps * (b[0] - a[0]) + cfg.marker_noise_m
        dx, dy, dz = b[1] - a[1], b[2] - a[2], b[3] - a[3]
        return dx * dx + dy * dy + dz * dz <= reach * reach

    def reset(self) -> None:
        """Forget all samples and any throw in progress (``glitches`` keeps counting)."""
        glitches = self.glitches
        self.__init__(self.config)  # type: ignore[misc]
        self.glitches = glitches

    # ------------------------------------------------------------------ estimation (hot path)
    def _fit(self, t_now: float) -> tuple[float, ...] | None:
        """Quadratic least-squares fit of the hand over the window ending at t_now.

        Returns (vx, vy, vz, ax, ay, az, px, py, pz) at t_now (forward frame) or None.
        """
        ring = self._hand
        cols = ring.columns
        ts, xs, ys, zs = cols
        window = self.config.velocity_window_s
        scale = 1.0 / window
        s0 = s1 = s2 = s3 = s4 = 0.0
        bx0 = bx1 = bx2 = by0 = by1 = by2 = bz0 = bz1 = bz2 = 0.0
        n = 0
        min_n = self.config.min_fit_samples
        cap = ring.capacity
        i = ring.head - 1
        for _ in range(ring.count):
            if i < 0:
                i += cap
            d = (ts[i] - t_now) * scale
            # the window stretches (to at most 2.5 windows) until it holds enough samples
            if d < -1.0 - 1e-9 and (n >= min_n or d < -2.5):
                break
            d2 = d * d
            s1 += d
            s2 += d2
            s3 += d2 * d
            s4 += d2 * d2
            x = xs[i]
            y = ys[i]
            z = zs[i]
            bx0 += x
            bx1 += x * d
            bx2 += x * d2
            by0 += y
            by1 += y * d
            by2 += y * d2
            bz0 += z
            bz1 += z * d
            bz2 += z * d2
            n += 1
            i -= 1
        if n < self.config.min_fit_samples:
            return None
        s0 = float(n)
        # normal equations [[s0 s1 s2][s1 s2 s3][s2 s3 s4]] c = b, by Cramer's rule
        c00 = s2 * s4 - s3 * s3
        c01 = s1 * s4 - s2 * s3
        c02 = s1 * s3 - s2 * s2
        det = s0 * c00 - s1 * c01 + s2 * c02
        if abs(det) < 1e-12:
            return None
        inv = 1.0 / det
        # cofactors for the rows of the inverse (symmetric matrix)
        m00 = c00
        m01 = -(s1 * s4 - s3 * s2)
        m02 = s1 * s3 - s2 * s2
        m11 = s0 * s4 - s2 * s2
        m12 = -(s0 * s3 - s2 * s1)
        m22 = s0 * s2 - s1 * s1
        out = []
        for b0, b1, b2 in ((bx0, bx1, bx2), (by0, by1, by2), (bz0, bz1, bz2)):
            p = (m00 * b0 + m01 * b1 + m02 * b2) * inv
            v = (m01 * b0 + m11 * b1 + m12 * b2) * inv * scale
            a = 2.0 * (m02 * b0 + m12 * b1 + m22 * b2) * inv * scale * scale
            out.append((p, v, a))
        return (
            out[0][1],
            out[1][1],
            out[2][1],
            out[0][2],
            out[1][2],
            out[2][2],
            out[0][0],
            out[1][0],
            out[2][0],
        )

    def update(self, frame: ArmFrame) -> list[ThrowEvent]:
        """Feed one frame; returns the events it caused (usually none).

        Raises:
            ValueError: ``frame.t_s`` does not increase.
        """
        cfg = self.config
        t = frame.t_s
        if not t > self._last_t:
            raise ValueError(
                f"frame t_s={t!r} s does not come after the previous frame's {self._last_t!r} s"
            )
        self._last_t = t
        cos_a = self._cos
        sin_a = self._sin
        glitches = self.glitches
        hx, hy, hz = self._plausible(0, t, frame.hand_m)
        ex, ey, ez = self._plausible(1, t, frame.elbow_m)
        sx, sy, sz = self._plausible(2, t, frame.shoulder_m)
        if self.glitches != glitches:  # the rest of the frame's use sees them occluded
            frame = dataclasses.replace(
                frame, hand_m=(hx, hy, hz), elbow_m=(ex, ey, ez), shoulder_m=(sx, sy, sz)
            )
        if hx == hx:  # not NaN
            fx, fy = _rotate_z(hx, hy, cos_a, sin_a)
            self._hand.push(t, fx, fy, hz)
        if ex == ex:
            fex, fey = _rotate_z(ex, ey, cos_a, sin_a)
            self._elbow = (t, fex, fey, ez)
        if sx == sx:
            self._shoulder = (t, sx, sy, sz)
        if hx == hx and ex == ex and sx == sx:
            self._arm.push(t, sx, sy, sz, ex, ey, ez, hx, hy, hz)

        fit = self._fit(t) if hx == hx else None
        if fit is None:
            self.velocity_mps = (math.nan, math.nan, math.nan)
            self.acceleration_mps2 = (math.nan, math.nan, math.nan)
            return self._check_timeout(t)
        vx, vy, vz, ax, ay, az = fit[:6]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        rvx, rvy = _rotate_z(vx, vy, cos_a, -sin_a)
        rax, ray = _rotate_z(ax, ay, cos_a, -sin_a)
        self.velocity_mps = (rvx, rvy, vz)
        self.acceleration_mps2 = (rax, ray, az)
        self._history.push(t, speed, rvx, rvy, vz, rax, ray, az, hx, hy, hz)

        elbow = self._elbow
        has_elbow = elbow is not None and t - elbow[0] <= cfg.max_marker_hold_s
        events: list[ThrowEvent] = []
        if not self._in_throw:
            # start rules 3 and 4 (the hand behind the elbow, raised) on every hand sample,
            # so that a crossing between two samples is seen (max_crossing_gap_s)
            behind = raised = False
            before = self._position_before
            if has_elbow and elbow is not None:
                shoulder = self._shoulder
                shoulder_z = 0.0
                if shoulder is not None and t - shoulder[0] <= cfg.max_marker_hold_s:
                    shoulder_z = shoulder[3]
                hand_fx = self._hand.columns[1][self._hand.index(0)]
                behind = hand_fx - elbow[1] < cfg.max_hand_ahead_of_elbow_m
                raised = hz - shoulder_z > cfg.min_hand_height_m
                self._position_before = (t, behind and raised)
            if t - self._t_last_end < cfg.min_rest_s:
                return events
            if not (vx > cfg.min_forward_speed_mps and speed > cfg.min_start_speed_mps):
                if (
                    self._chain_in_kernel
                    and vx > cfg.min_forward_speed_mps
                    and speed > _WARM_SPEED_FRACTION * cfg.min_start_speed_mps
                    and t - self._t_last_warm >= _WARM_INTERVAL_S
                ):
                    # the speed _WARM_AHEAD_S from now at the current acceleration
                    wx = vx + _WARM_AHEAD_S * ax
                    wy = vy + _WARM_AHEAD_S * ay
                    wz = vz + _WARM_AHEAD_S * az
                    if wx * wx + wy * wy + wz * wz > cfg.min_start_speed_mps**2:
                        self._warm(t)
                return events
            if not has_elbow or elbow is None:
                return events
            crossed = False
            if not behind and before is not None and before[1]:
                crossed = t - before[0] <= cfg.max_crossing_gap_s
                if crossed:
                    logger.debug(
                        "the hand passed the elbow between %.4f s and %.4f s: start rule 3 "
                        "held at its previous sample",
                        before[0],
                        t,
                    )
            if (behind or crossed) and raised:
                self._in_throw = True
                self._t_start = t
                self.forecasts = []
                if (
                    cfg.forecast_method in ("arm", "chain")
                    and cfg.first_forecast_min_extension_deg > 0.0
                ):
                    # wait (briefly) for the elbow to start extending: before that the
                    # fast phase's clock cannot be fitted
                    self._pending = True
                    if not self._extension_started(frame, t):
                        return events
                events += self._issue_first(t)
            elif self._chain_in_kernel and t - self._t_last_warm >= _WARM_INTERVAL_S:
                self._warm(t)
            return events
        # in a throw
        if self._pending and self._extension_started(frame, t):
            events += self._issue_first(t)
        if t - self._t_start > cfg.max_throw_duration_s:
            return events + self._end(t, "timeout")
        if has_elbow and elbow is not None:
            hand_fx = self._hand.columns[1][self._hand.index(0)]
            hand_fy = self._hand.columns[2][self._hand.index(0)]
            extension = math.hypot(hand_fx - elbow[1], hand_fy - elbow[2])
            if extension > cfg.min_extension_xy_m and speed < cfg.max_end_speed_mps:
                return events + self._end(t, "rules")
        if self._pending:
            return events
        if (
            len(self.forecasts) <= cfg.max_refits
            and t - self._t_last_fit >= cfg.refit_interval_s - 1e-9
            and t <= self.forecasts[-1].t_peak_s  # a refit after the predicted peak is no use
        ):
            self._t_last_fit = t
            refined = self.forecast(t)
            self.forecasts.append(refined)
            events.append(ForecastUpdated(t, refined))
        return events

    def _warm(self, t: float) -> None:
        """On a frame where a throw may be about to start (see ``_WARM_SPEED_FRACTION``): run
        the first forecast's code, the kernel's with one grid row per level and the Python
        that builds the events from its results, and discard them, so that the first forecast,
        a frame or two later, finds its code and data in the caches (see "Per-frame cost" in
        docs/forecast.md). It changes no state of the detector but the time of the last warm
        frame."""
        kernel = self._kernel
        if kernel is None:
            return
        self._t_last_warm = t
        arm, history = self._arm, self._history
        chain_status, baseline_status = kernel.warm(
            t, arm.head, arm.count, history.head, history.count
        )
        chain = kernel.last_chain(chain_status)
        baseline = kernel.last_baseline(baseline_status)
        if chain is not None and baseline is not None:
            _, duration, peak, t_peak, azimuth, elevation, n_samples = chain
            forecast = Forecast(
                t, peak, t_peak, azimuth, elevation, "chain_min_jerk", duration, int(n_samples)
            )
            peak, t_peak, azimuth, elevation = baseline
            ThrowStarted(
                t,
                forecast,
                Forecast(t, peak, t_peak, azimuth, elevation, method="constant_acceleration"),
                t_rules_s=t,
            )

    def _check_timeout(self, t: float) -> list[ThrowEvent]:
        if self._in_throw and t - self._t_start > self.config.max_throw_duration_s:
            return self._end(t, "timeout")
        return []

    def _issue_first(self, t: float) -> list[ThrowEvent]:
        """The first forecast (and the ThrowStarted carrying it) at ``t``."""
        self._pending = False
        self._t_last_fit = t
        kernel = self._kernel
        if kernel is not None and (self._prefetched is None or self._prefetched[0] != t):
            # the chain forecast and the baseline in one call
            arm, history = self._arm, self._history
            _, chain_status, baseline_status = kernel.first(
                t, arm.head, arm.count, history.head, history.count, chain=self._chain_in_kernel
            )
            self._prefetched = (t, chain_status, baseline_status)
        first = self.forecast(t)
        baseline = self.baseline(t)
        self._prefetched = None
        self.forecasts = [first]
        logger.debug("throw started at %.4f s (rules at %.4f s): %s", t, self._t_start, first)
        return [ThrowStarted(t, first, baseline, t_rules_s=self._t_start)]

    def _recent_max_flexion_deg(self, since_s: float) -> float:
        """The largest elbow flexion [deg] among the arm samples since ``since_s``."""
        ring = self._arm
        cols = ring.columns
        best = -math.inf
        for age in range(ring.count):
            i = ring.index(age)
            if cols[0][i] < since_s:
                break
            flexion = _flexion_deg(
                (cols[1][i], cols[2][i], cols[3][i]),
                (cols[4][i], cols[5][i], cols[6][i]),
                (cols[7][i], cols[8][i], cols[9][i]),
            )
            if flexion > best:
                best = flexion
        return best

    def _extension_started(self, frame: ArmFrame, t: float) -> bool:
        """While the first forecast waits: has the elbow extended by at least
        ``first_forecast_min_extension_deg`` from its largest flexion of the last
        ``first_forecast_extension_window_s`` (a fast extension, not a slow drift of the
        wind-up), or has the wait run out?"""
        cfg = self.config
        if t - self._t_start >= cfg.first_forecast_max_delay_s - 1e-9:
            return True
        since = t - cfg.first_forecast_extension_window_s
        kernel = self._kernel
        if kernel is not None:
            # the same check in the kernel (the frame's flexion is the newest arm row's when
            # the frame has all three markers), and if it passes, in the same call, the first
            # forecast's chain fit and baseline (consumed by _issue_first on this frame)
            arm, history = self._arm, self._history
            is_due, chain_status, baseline_status = kernel.first(
                t,
                arm.head,
                arm.count,
                history.head,
                history.count,
                since_s=since,
                min_extension_deg=cfg.first_forecast_min_extension_deg,
                chain=self._chain_in_kernel,
            )
            if is_due:
                self._prefetched = (t, chain_status, baseline_status)
            return is_due
        flexion = _flexion_deg(frame.shoulder_m, frame.elbow_m, frame.hand_m)
        if flexion != flexion:  # a marker is occluded
            return False
        recent_max = self._recent_max_flexion_deg(since)
        return recent_max - flexion >= cfg.first_forecast_min_extension_deg

    def _end(self, t: float, reason: str) -> list[ThrowEvent]:
        events: list[ThrowEvent] = self._issue_first(t) if self._pending else []
        self._in_throw = False
        self._t_last_end = t
        logger.debug("throw ended at %.4f s (%s)", t, reason)
        return [*events, ThrowEnded(t, self._t_start, reason)]

    # ------------------------------------------------------------------ forecast (plain floats)
    def _at_least_seen(self, peak_mps: float, since_s: float) -> float:
        """``peak_mps``, raised to the fastest causal speed estimate since ``since_s``: the
        forecast peak cannot be below a speed already seen."""
        seen = self._history.columns[1]
        for row in self._window(since_s):
            if seen[row] > peak_mps:
                peak_mps = seen[row]
        return peak_mps

    def _window(self, since_s: float) -> list[int]:
        """History ring indices with t >= since_s, oldest first."""
        ring = self._history
        times = ring.columns[0]
        out: list[int] = []
        for age in range(ring.count):
            i = ring.index(age)
            if times[i] < since_s:
                break
            out.append(i)
        out.reverse()
        return out

    def forecast(self, t_now: float) -> Forecast:
        """The minimum-jerk forecast from the samples up to ``t_now`` (see the module docstring).

        Closed form in plain floats (one pass over the fit window) unless
        ``config.forecast_method == "grid"``. Normally called by :meth:`update` on detection and
        refit frames; public for tests and tuning.
        """
        cfg = self.config
        if cfg.forecast_method == "chain":
            if self._kernel is not None and self._chain_in_kernel:
                chain = self._forecast_chain_compiled(self._kernel, t_now)
            else:
                chain = self._forecast_chain(t_now)
            if chain is not None and self._chain_rms_rad <= self._max_chain_rms_rad:
                return chain
            # the arm does not move as one chain on one clock: the swing-twist arm forecast
            arm = self._forecast_arm(t_now)
            if arm is not None:
                return arm
            return chain if chain is not None else self._forecast_grid(t_now)
        if cfg.forecast_method == "arm":
            arm = self._forecast_arm(t_now)
            return arm if arm is not None else self._forecast_grid(t_now)
        if cfg.forecast_method == "grid":
            return self._forecast_grid(t_now)
        if cfg.forecast_method == "joint":
            joint = self._forecast_joint(t_now)
            if joint is not None:
                return joint
            return self._forecast_grid(t_now)
        cols = self._history.columns
        ts, speeds = cols[0], cols[1]
        fit_idx = self._window(t_now - cfg.fit_window_s)
        last = fit_idx[-1]
        # the onset: the last speed minimum in the fit window
        k0 = min(range(len(fit_idx)), key=lambda k: speeds[fit_idx[k]])
        onset = fit_idx[k0]
        t0 = ts[onset]
        base = speeds[onset]
        # sqrt(v - base) / (t - t0) = beta (t1 - t): weighted line fit, weight (t - t0)^2,
        # plus the prior as a pseudo-sample "zero at t0 + prior_duration_s"
        tp = t0 + cfg.prior_duration_s
        w_sum = cfg.prior_weight
        wt = w_sum * (tp - t_now)
        wtt = wt * (tp - t_now)
        wy = wty = 0.0
        n = 0
        for i in fit_idx[k0 + 1 :]:
            u = ts[i] - t0
            rise = speeds[i] - base
            if u <= 0.0 or rise <= 0.0:
                continue
            w = u * u
            x = ts[i] - t_now
            y = math.sqrt(rise) / u
            w_sum += w
            wt += w * x
            wtt += w * x * x
            wy += w * y
            wty += w * x * y
            n += 1
        det = w_sum * wtt - wt * wt
        duration = cfg.prior_duration_s
        beta = 0.0
        is_fitted = False
        if n >= 2 and det > 0.0:
            slope = (w_sum * wty - wt * wy) / det
            intercept = (wy - slope * wt) / w_sum  # y at t_now
            if slope < 0.0 and intercept > 0.0:
                beta = -slope
                duration = t_now + intercept / beta - t0
                is_fitted = cfg.min_duration_s <= duration <= cfg.max_duration_s
        duration = min(max(duration, cfg.min_duration_s), cfg.max_duration_s)
        u_now = min(max(t_now - t0, 0.0), duration)
        if not is_fitted:
            # refit c = beta^2 for the clipped duration from the current speed
            g_now = u_now * u_now * (duration - u_now) ** 2
            rise_now = max(speeds[last] - base, 0.0)
            beta = math.sqrt(rise_now / g_now) if g_now > 0.0 else 0.0
        c = beta * beta
        half = 0.5 * duration
        peak = max(base + c * half**4, max(speeds[i] for i in fit_idx))
        t_peak = t0 + half if t0 + half > t_now else t_now
        # the fast phase of the fitted bell: speed >= fast_fraction * peak
        threshold = cfg.fast_fraction * peak - base
        m = math.sqrt(threshold / c) if c > 0.0 and threshold > 0.0 else 0.0
        u_lo = half - math.sqrt(max(half * half - m, 0.0))
        t_lo = t0 + u_lo
        t_hi = t0 + duration - u_lo
        p_lo = self._observed_position(t_lo) if t_lo <= t_now else None
        # arc length from now to t_hi along the bell (plus the base speed)
        s_ahead = base * (t_hi - t_now) + c * (
            _bell_integral(duration - u_lo, duration) - _bell_integral(u_now, duration)
        )
        v = (cols[2][last], cols[3][last], cols[4][last])
        a = (cols[5][last], cols[6][last], cols[7][last])
        p = (cols[8][last], cols[9][last], cols[10][last])
        max_turn = math.radians(cfg.max_turn_deg)
        p_hi = _arc_point(p, v, a, s_ahead, s_ahead, max_turn)
        if p_lo is None:
            s_lo = base * (t_lo - t_now) + c * (
                _bell_integral(u_lo, duration) - _bell_integral(u_now, duration)
            )
            p_lo = _arc_point(p, v, a, s_lo, s_ahead, max_turn)
        az, el = _direction_deg(p_hi[0] - p_lo[0], p_hi[1] - p_lo[1], p_hi[2] - p_lo[2])
        return Forecast(
            t_s=t_now,
            peak_speed_mps=peak,
            t_peak_s=t_peak,
            azimuth_deg=az,
            elevation_deg=el,
            method="min_jerk",
            duration_s=duration,
            n_samples=n,
        )

    # ------------------------------------------------------------------ forecast (numpy grid)
    def _forecast_grid(self, t_now: float) -> Forecast:
        """The grid-search variant (``DetectorConfig.forecast_method="grid"``): the speed bell
        ``base + rise * 16 tau^2 (1 - tau)^2`` fitted over a 20 x 18 grid of (T, current phase)
        with (base, rise) by linear least squares and a log-normal prior on T (numpy, ~350 us)."""
        cfg = self.config
        hist = self._history.arrays(t_now - cfg.horizon_s)
        t_obs, s_obs = hist[0], hist[1]
        fit_mask = t_obs >= t_now - cfg.fit_window_s
        tf, sf = t_obs[fit_mask], s_obs[fit_mask]
        v_now = np.array([hist[2][-1], hist[3][-1], hist[4][-1]])
        a_now = np.array([hist[5][-1], hist[6][-1], hist[7][-1]])
        p_now = np.array([hist[8][-1], hist[9][-1], hist[10][-1]])
        speed_now = float(np.linalg.norm(v_now))
        k0 = int(np.argmin(sf)) if sf.size else 0
        tf, sf = tf[k0:], sf[k0:]
        durations = np.geomspace(cfg.min_duration_s, cfg.max_duration_s, 20)[:, None]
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
        prior = cfg.grid_prior_weight * np.log(durations / cfg.prior_duration_s) ** 2
        i, j = np.unravel_index(int(np.argmin(resid / norm + prior)), resid.shape)
        duration = float(durations[i, 0])
        t0_fit = float(t0_grid[i, j])
        peak = float(base[i, j] + rise[i, j])
        base_fit = float(base[i, j])
        dt = 1.0 / 400.0
        t_pred = t_now + np.arange(1, round(cfg.horizon_s / dt) + 1) * dt
        tau_p = np.clip((t_pred - t0_fit) / duration, 0.0, 1.0)
        tau_n = min(max((t_now - t0_fit) / duration, 0.0), 1.0)

        def arc(x: np.ndarray) -> np.ndarray:
            return 16.0 * (x**3 / 3.0 - x**4 / 2.0 + x**5 / 5.0)

        s_pred = (peak - base_fit) * duration * (arc(tau_p) - float(arc(np.array(tau_n))))
        s_pred = s_pred + base_fit * (t_pred - t_now)
        speed_pred = base_fit + (peak - base_fit) * 16.0 * tau_p**2 * (1.0 - tau_p) ** 2
        pos_pred = _arc_path(p_now, v_now, a_now, s_pred, math.radians(cfg.max_turn_deg))
        t_all = np.concatenate([t_obs, t_pred])
        speed_all = np.concatenate([s_obs, speed_pred])
        pos_all = np.concatenate([np.column_stack(hist[8:11]), pos_pred])
        _, _, az, el = _fast_phase_direction(t_all, pos_all, speed_all, cfg.fast_fraction)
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

    # ------------------------------------------------------------------ forecast (chain, default)
    def _forecast_chain(self, t_now: float) -> Forecast | None:
        """The default forecast: the operator's four joint angles (the robot's chain, in the
        frame of the upper arm's swing plane) on one minimum-jerk clock (see the module
        docstring), or None when the arm samples cannot support it (the caller then uses the
        grid variant)."""
        cfg = self.config
        data = self._arm_samples(t_now - cfg.arm_search_s)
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
        first = int(np.searchsorted(t, t[k_anchor] - cfg.arm_pre_s))
        if t.size - first < 4:
            return None
        phi = _swing_azimuth_rad(u[k_anchor], u[-1], cfg)
        q = _chain_angles(u[first:], f[first:], phi)
        tt = t[first:] - t_now
        duration, onset, start, move = self._fit_clock(tt, q)
        durations = np.full(4, duration)
        onsets = np.full(4, onset)
        method = "chain_min_jerk"
        if cfg.chain_clocks != 1:
            # the shoulder's pitch/roll and the yaw/elbow on clocks of their own
            rms_one = self._chain_rms_rad
            d1, o1, s1, m1 = self._fit_clock(tt, q[:, :2], None)
            r1 = self._chain_rms_rad
            d2, o2, s2, m2 = self._fit_clock(tt, q[:, 2:], 1)
            r2 = self._chain_rms_rad
            rms_two = math.sqrt(0.5 * (r1 * r1 + r2 * r2))
            if cfg.chain_clocks == 2 or rms_one > cfg.chain_two_clock_ratio * rms_two:
                durations = np.array([d1, d1, d2, d2])
                onsets = np.array([o1, o1, o2, o2])
                start, move = np.concatenate((s1, s2)), np.concatenate((m1, m2))
                duration, onset = max(d1, d2), min(o1, o2)
                self._chain_rms_rad = rms_two
                method = "chain_two_clock_min_jerk"
            else:
                self._chain_rms_rad = rms_one
        end_s = float(np.max(onsets + durations))
        # the prediction, every 2.5 ms from the first fitted sample to the end of the movement
        dt = 0.0025
        k_end = min(round(cfg.horizon_s / dt), math.ceil(end_s / dt) + 2)
        k_first = math.floor(tt[0] / dt)
        if k_end <= max(k_first, 0) + 2:
            k_end = max(k_first, 0) + 3
        tg = np.arange(k_first, k_end + 1) * dt
        progress = _min_jerk((tg[:, None] - onsets[None, :]) / durations[None, :])
        q_pred = start[None, :] + move[None, :] * progress
        u_p, f_p = _chain_directions(q_pred, phi)
        recent = tt >= -0.03
        drift = np.zeros(3)
        if int(np.count_nonzero(recent)) >= 2:
            x = tt[recent] - tt[recent].mean()
            xx = float(x @ x)
            if xx > 0.0:
                drift = x @ (shoulder[first:][recent] - shoulder[first:][recent].mean(axis=0)) / xx
        hand_p = (
            shoulder[-1][None, :]
            + tg[:, None] * drift[None, :]
            + float(upper_len.sum()) / upper_len.size * u_p
            + float(fore_len.sum()) / fore_len.size * f_p
        )
        k_now = -k_first
        hand_p += (hand[-1] - hand_p[k_now])[None, :]
        step = np.diff(hand_p, axis=0)
        speed_p = np.sqrt(np.einsum("ij,ij->i", step, step)) / dt
        peak, t_peak, az, el = _fast_phase_direction(
            tg[:-1] + 0.5 * dt + t_now, hand_p[1:] - 0.5 * step, speed_p, cfg.fast_fraction
        )
        peak = self._at_least_seen(peak, float(t[k_anchor]))
        return Forecast(
            t_s=t_now,
            peak_speed_mps=peak,
            t_peak_s=t_peak,
            azimuth_deg=az,
            elevation_deg=el,
            method=method,
            duration_s=duration,
            n_samples=int(tt.size),
        )

    def _forecast_chain_compiled(self, kernel: BoundKernel, t_now: float) -> Forecast | None:
        """:meth:`_forecast_chain` (one clock) in the compiled kernel (:mod:`throwopt.operator.forecast_kernel`,
        the same algorithm on the ring buffers in place; equal to the numpy reference to
        rounding, ``tests/test_forecast_kernel.py``)."""
        prefetched = self._prefetched
        if prefetched is not None and prefetched[0] == t_now:
            result = kernel.last_chain(prefetched[1])
        else:
            arm, history = self._arm, self._history
            result = kernel.chain(t_now, arm.head, arm.count, history.head, history.count)
        if result is None:
            return None
        rms_rad, duration, peak, t_peak, azimuth, elevation, n_samples = result
        self._chain_rms_rad = rms_rad
        return Forecast(
            t_now, peak, t_peak, azimuth, elevation, "chain_min_jerk", duration, int(n_samples)
        )

    def _fit_clock(
        self, tt: np.ndarray, q: np.ndarray, elbow_column: int | None = 3
    ) -> tuple[float, float, np.ndarray, np.ndarray]:
        """One minimum-jerk clock for the joint angles ``q`` (n, k) [rad] sampled at ``tt`` [s]
        (relative to now): ``q_k(t) = start_k + move_k * m((t - onset) / duration)``;
        ``elbow_column`` is the column the elbow-end prior applies to (None: no such prior).

        ``duration`` and the phase ``-onset / duration`` on a ``chain_grid_size`` grid (the
        duration geometric in [``arm_min_duration_s``, ``arm_max_duration_s``], the phase in
        [0.02, 0.95]), then ``chain_zoom_steps`` times on a 7 x 7 grid of a third of the previous
        spacing around the best point; per grid point ``start`` and ``move`` by linear least
        squares (closed form); the cost is the squared residuals over ``arm_angle_sigma_rad``
        squared plus the priors on the elbow's end flexion and on ``ln duration``.
        Returns ``(duration, onset, start, move)``; the fit's RMS residual (priors excluded) is
        left in ``self._chain_rms_rad``."""
        cfg = self.config
        sigma = cfg.arm_angle_sigma_rad
        y = q / sigma
        inv_n = 1.0 / tt.size
        y_mean = y.sum(axis=0) * inv_n
        y_c = y - y_mean
        sst = float(np.einsum("ij,ij->", y_c, y_c))
        coarse_lt, coarse_ph, log_step, phase_step = self._chain_grid
        elbow_end = math.radians(cfg.arm_elbow_end_deg) / sigma
        elbow_sigma = math.radians(cfg.arm_elbow_end_sigma_deg) / sigma
        log_prior = math.log(cfg.arm_prior_duration_s)
        log_sigma = cfg.arm_log_duration_sigma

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
        for level in range(cfg.chain_zoom_steps + 1):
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
        self._chain_rms_rad = sigma * math.sqrt(max(best_ssr, 0.0) / q.size)
        duration = math.exp(log_duration)
        return duration, -phase * duration, start * sigma, move * sigma

    # ------------------------------------------------------------------ forecast (arm)
    def _arm_samples(self, since_s: float) -> np.ndarray:
        """The (t, shoulder, elbow, hand) rows of the arm ring since ``since_s``, oldest first."""
        ring = self._arm
        if ring.count == 0 or ring.data is None:
            return np.zeros((0, 10))
        order = (np.arange(ring.head - ring.count, ring.head)) % ring.capacity
        rows = np.ascontiguousarray(ring.data[:, order].T)
        return rows[int(np.searchsorted(rows[:, 0], since_s)) :]

    def _forecast_arm(self, t_now: float) -> Forecast | None:
        """The swing-twist forecast (the previous default, and the chain's fallback): a
        minimum-jerk movement of the whole arm with one clock (see the module docstring), or
        None when the arm samples cannot support it (the caller then uses the grid variant)."""
        cfg = self.config
        data = self._arm_samples(t_now - cfg.arm_search_s)
        if data.shape[0] < 6:
            return None
        segments = _arm_segments(data)
        if segments is None:
            return None
        t, shoulder, hand, upper_len, fore_len, u, f, flexion = segments
        k_anchor = int(np.argmax(flexion))
        keep = t >= t[k_anchor] - cfg.arm_pre_s
        hinge = _cross3(u, f)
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
        swing, twist = _swing_twist(u_a, y_a, u[keep], hinge[keep])
        sigma = cfg.arm_angle_sigma_rad
        targets = np.column_stack([swing, twist, flexion[keep]]) / sigma
        tt = t[keep] - t_now
        durations, t0 = self._arm_grid
        g = _min_jerk((tt[None, None, :] - t0[:, :, None]) / durations[:, :, None])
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
            + ((end_deg - cfg.arm_elbow_end_deg) / cfg.arm_elbow_end_sigma_deg) ** 2
            + (np.log(durations / cfg.arm_prior_duration_s) / cfg.arm_log_duration_sigma) ** 2
        )
        cost = np.where(ok, cost, np.inf)
        i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
        duration, onset = float(durations[i, 0]), float(t0[i, j])
        # the prediction: every 2.5 ms from the first fitted sample to the horizon
        dt = 0.0025
        tg = np.arange(math.floor(tt[0] / dt), round(cfg.horizon_s / dt) + 1) * dt
        progress = _min_jerk((tg - onset) / duration)[:, None]
        pred = (off[i, j][None, :] + amp[i, j][None, :] * progress) * sigma
        u_p, hinge_p = _swing_twist_inverse(u_a, y_a, pred[:, :3], pred[:, 3])
        theta = pred[:, 4]
        normal = _cross3(u_p, hinge_p)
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
        peak, t_peak, az, el = _fast_phase_direction(tg + t_now, hand_p, speed_p, cfg.fast_fraction)
        peak = self._at_least_seen(peak, float(t[k_anchor]))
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

    # ------------------------------------------------------------------ forecast (joint space)
    def _forecast_joint(self, t_now: float) -> Forecast | None:
        """The joint-space variant (``DetectorConfig.forecast_method="joint"``), or None when
        the shoulder/elbow/hand history is too short (the caller then uses the grid variant).

        * **Samples:** the shoulder, elbow and hand markers of the last 0.3 s (recording frame).
        * **Arm:** segment lengths are the medians of |elbow - shoulder| and |hand - elbow|; the
          elbow flexion ``theta`` is the angle between the two segments.
        * **Elbow model:** minimum jerk from the last flexion maximum ``theta_max`` (at
          ``t_max``) to ``joint_elbow_end_deg``; the duration ``T`` by a 24-point geometric grid
          over the observed extension since ``t_max`` with a log-normal prior
          (``joint_elbow_prior_duration_s``, ``joint_prior_weight``).
        * **Upper arm:** its direction keeps turning about its current angular-velocity axis,
          the rate falling linearly to zero over ``joint_upper_arm_decay_s``; the forearm plane
          turns with it (humeral rotation is not modelled). The shoulder keeps its velocity.
        * **Prediction:** the hand = shoulder + upper arm + forearm every 2.5 ms over
          ``horizon_s``, offset to the current hand; peak speed and fast-phase direction read
          off the observed + predicted path (the truth's definition).
        """
        cfg = self.config
        ring = self._arm
        since = t_now - 0.3
        rows = [ring.index(k) for k in range(ring.count)]
        cols = ring.columns
        rows = [i for i in rows if cols[0][i] >= since][::-1]
        if len(rows) < 6:
            return None
        data = np.array([[column[i] for column in cols] for i in rows])
        segments = _arm_segments(data)
        if segments is None:
            return None
        t, shoulder, hand, upper_len, fore_len, u, f, theta = segments
        # current state: quadratic fit over the last 25 ms (at least 3 samples)
        recent = t >= t_now - 0.025
        if int(recent.sum()) < 3:
            recent = np.zeros(t.size, dtype=bool)
            recent[-3:] = True
        basis = np.vander(t[recent] - t_now, 3, increasing=True)
        coef_u = np.linalg.lstsq(basis, u[recent], rcond=None)[0]
        coef_s = np.linalg.lstsq(basis, shoulder[recent], rcond=None)[0]
        u_now = coef_u[0] / np.linalg.norm(coef_u[0])
        omega = np.cross(u_now, coef_u[1])
        rate = float(np.linalg.norm(omega))
        axis = omega / rate if rate > 1e-9 else np.array([0.0, 0.0, 1.0])
        # elbow: minimum jerk from the last flexion maximum to the end prior
        k_max = int(np.argmax(theta))
        t_max, theta_max = float(t[k_max]), float(theta[k_max])
        theta_end = math.radians(cfg.joint_elbow_end_deg)
        after = t > t_max
        durations = np.geomspace(0.03, 0.25, 24)
        tau = (t[after][None, :] - t_max) / durations[:, None]
        pred = theta_max + (theta_end - theta_max) * _min_jerk(tau)
        resid = (
            np.mean((pred - theta[after][None, :]) ** 2, axis=1)
            if after.any()
            else np.zeros(durations.size)
        )
        cost = resid / math.radians(10.0) ** 2 + cfg.joint_prior_weight * (
            np.log(durations / cfg.joint_elbow_prior_duration_s) ** 2
        )
        duration = float(durations[int(np.argmin(cost))])
        # prediction
        dt = 0.0025
        h = np.arange(1, round(cfg.horizon_s / dt) + 1) * dt
        t_pred = t_now + h
        theta_pred = theta_max + (theta_end - theta_max) * _min_jerk((t_pred - t_max) / duration)
        decay = cfg.joint_upper_arm_decay_s
        hh = np.minimum(h, decay)
        angle = rate * (hh - hh * hh / (2.0 * decay)) if math.isfinite(decay) else rate * h
        f_now = f[-1]
        normal = f_now - float(f_now @ u_now) * u_now
        normal_len = float(np.linalg.norm(normal))
        if normal_len < 1e-6:
            return None
        normal = normal / normal_len
        u_pred = _rotate_about(u_now, axis, angle)
        n_pred = _rotate_about(normal, axis, angle)
        f_pred = np.cos(theta_pred)[:, None] * u_pred + np.sin(theta_pred)[:, None] * n_pred
        lu, lf = float(np.median(upper_len)), float(np.median(fore_len))
        s_pred = shoulder[-1][None, :] + h[:, None] * coef_s[1][None, :]
        hand_pred = s_pred + lu * u_pred + lf * f_pred
        model_now = (
            shoulder[-1]
            + lu * u_now
            + lf * (math.cos(theta[-1]) * u_now + math.sin(theta[-1]) * normal)
        )
        hand_pred = hand_pred + (hand[-1] - model_now)[None, :]
        speed_pred = np.linalg.norm(np.gradient(hand_pred, t_pred, axis=0), axis=1)
        hist = self._history.arrays(since)
        t_all = np.concatenate([hist[0], t_pred])
        speed_all = np.concatenate([hist[1], speed_pred])
        pos_all = np.concatenate([np.column_stack(hist[8:11]), hand_pred])
        peak, t_peak, az, el = _fast_phase_direction(t_all, pos_all, speed_all, cfg.fast_fraction)
        return Forecast(
            t_s=t_now,
            peak_speed_mps=peak,
            t_peak_s=t_peak,
            azimuth_deg=az,
            elevation_deg=el,
            method="joint_min_jerk",
            duration_s=duration,
            n_samples=int(after.sum()),
        )

    def _observed_position(self, t_s: float) -> tuple[float, float, float]:
        """The hand position [m] (recording frame) of the history sample nearest ``t_s``."""
        ring = self._history
        cols = ring.columns
        best = ring.index(0)
        for age in range(ring.count):
            i = ring.index(age)
            best = i
            if cols[0][i] <= t_s:
                break
        return cols[8][best], cols[9][best], cols[10][best]

    def baseline(self, t_now: float) -> Forecast:
        """The constant-acceleration baseline from the latest causal state (see
        :func:`constant_acceleration_forecast`; in the compiled kernel when it is loaded)."""
        ring = self._history
        kernel = self._kernel
        if kernel is not None:
            prefetched = self._prefetched
            if prefetched is not None and prefetched[0] == t_now:
                result = kernel.last_baseline(prefetched[2])
            else:
                result = kernel.baseline(t_now, ring.head, ring.count)
            if result is not None:
                peak, t_peak, azimuth, elevation = result
                return Forecast(
                    t_now, peak, t_peak, azimuth, elevation, method="constant_acceleration"
                )
        cols = ring.columns
        last = ring.index(0)
        rows = self._window(t_now - self.config.horizon_s)
        observed = [[cols[k][i] for i in rows] if k in (0, 1, 8, 9, 10) else [] for k in range(11)]
        return constant_acceleration_forecast(
            t_now,
            (cols[8][last], cols[9][last], cols[10][last]),
            (cols[2][last], cols[3][last], cols[4][last]),
            (cols[5][last], cols[6][last], cols[7][last]),
            observed,
            self.config,
        )


def _chain_kernel_parameters(
    config: DetectorConfig, log_t: np.ndarray, phases: np.ndarray
) -> np.ndarray:
    """The compiled chain forecast's settings (:data:`throwopt.operator.forecast_kernel.PARAMETERS`
    order, then the coarse grid's log-durations and phases and the zoom offsets), derived from
    ``config`` exactly as the numpy reference derives them."""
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
    return np.concatenate((np.asarray(head), log_t, phases, np.linspace(-1.0, 1.0, 7)))


_WARMED_UP: set[int] = set()  # id() of the kernels whose path has run once in this process


def _warm_up(config: DetectorConfig) -> None:
    """Run the first forecast's path once in this process (about 0.2 ms, when the first
    detector is made): a throwaway detector on a synthetic swing of the arm issues a first
    forecast, a refit and a warm frame, so that the first throw of a session does not pay for
    the first execution of that code (the library's pages, the libm functions, the Python
    methods)."""
    detector = ThrowDetector(config)
    n = 96
    t = np.arange(n) / 240.0
    angle = np.linspace(0.0, 2.0, n)  # the upper arm swings forward, the elbow extends
    arm, history = detector._arm, detector._history
    if arm.data is None or history.data is None:
        return
    arm.data[0, :n] = t
    arm.data[4, :n], arm.data[6, :n] = 0.3 * np.sin(angle), -0.3 * np.cos(angle)
    arm.data[7, :n] = arm.data[4, :n] + 0.28 * np.sin(2.0 * angle)
    arm.data[9, :n] = arm.data[6, :n] - 0.28 * np.cos(2.0 * angle)
    history.data[0, :n] = t
    history.data[8, :n], history.data[10, :n] = arm.data[7, :n], arm.data[9, :n]
    history.data[2:5, :n] = np.gradient(history.data[8:11, :n], t, axis=1)
    history.data[1, :n] = np.sqrt(np.sum(history.data[2:5, :n] ** 2, axis=0))
    arm.head = arm.count = history.head = history.count = n
    t_now = float(t[-1])
    last = arm.index(0)
    frame = ArmFrame(
        t_now,
        shoulder_m=(0.0, 0.0, 0.0),
        elbow_m=(float(arm.data[4, last]), 0.0, float(arm.data[6, last])),
        hand_m=(float(arm.data[7, last]), 0.0, float(arm.data[9, last])),
    )
    is_disabled = logger.disabled
    logger.disabled = True  # its "throw started" is not a throw
    try:
        detector._warm(t_now)
        detector._t_start = t_now - 0.5 * config.first_forecast_max_delay_s
        if detector._extension_started(frame, t_now):  # the elbow check, as on a real frame
            detector._issue_first(t_now)
        detector._issue_first(t_now)
        detector.forecast(t_now)
    finally:
        logger.disabled = is_disabled
    logger.isEnabledFor(logging.DEBUG)  # the logger's level cache, as the first forecast asks


def _swing_azimuth_rad(u_from: np.ndarray, u_to: np.ndarray, config: DetectorConfig) -> float:
    """Azimuth [rad] of the frame whose y axis is the upper arm's swing axis from ``u_from`` to
    ``u_to`` (unit directions; a forward swing turns about that frame's +y, like a falling
    shoulder pitch); the forward azimuth when the swing is below ``chain_min_swing_deg`` or
    about a near-vertical axis."""
    nx = float(u_from[1] * u_to[2] - u_from[2] * u_to[1])
    ny = float(u_from[2] * u_to[0] - u_from[0] * u_to[2])
    if math.hypot(nx, ny) < math.sin(math.radians(config.chain_min_swing_deg)):
        return math.radians(config.forward_azimuth_deg)
    return math.atan2(-nx, ny)


def _chain_angles(u: np.ndarray, f: np.ndarray, phi_rad: float) -> np.ndarray:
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


def _chain_directions(q: np.ndarray, phi_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit upper-arm and forearm directions (n, 3) of the joint angles ``q`` (n, 4) [rad] of
    :func:`_chain_angles` (its inverse)."""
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


def _arm_segments(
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


def _arc_path(
    p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, s: np.ndarray, max_turn_rad: float
) -> np.ndarray:
    """Vectorised :func:`_arc_point` for the arc lengths ``s`` [m] (grid variant)."""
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


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (numpy's ``cross`` costs ~20 us a call)."""
    a = np.broadcast_to(a, np.broadcast_shapes(a.shape, b.shape))
    b = np.broadcast_to(b, a.shape)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def _rodrigues(vectors: np.ndarray, axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Each row of ``vectors`` turned about the unit row of ``axes`` by ``angles`` [rad]."""
    c = np.cos(angles)[:, None]
    s = np.sin(angles)[:, None]
    along = np.sum(axes * vectors, axis=1)[:, None] * axes
    return vectors * c + _cross3(axes, vectors) * s + along * (1.0 - c)


def _swing_twist(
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
    axes = _cross3(np.broadcast_to(u_a, u.shape), tangent)
    carried = np.where(
        moving[:, None], _rodrigues(np.broadcast_to(y_a, u.shape), axes, angle), y_a[None, :]
    )
    twist = np.arctan2(np.sum(_cross3(carried, y) * u, axis=1), np.sum(carried * y, axis=1))
    return swing, np.unwrap(twist)


def _swing_twist_inverse(
    u_a: np.ndarray, y_a: np.ndarray, swing: np.ndarray, twist: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Directions and hinge axes (n, 3) from :func:`_swing_twist`'s swing and twist."""
    swing = swing - (swing @ u_a)[:, None] * u_a[None, :]
    angle = np.linalg.norm(swing, axis=1)
    moving = angle > 1e-12
    tangent = np.where(moving[:, None], swing / np.maximum(angle, 1e-12)[:, None], 0.0)
    u = np.cos(angle)[:, None] * u_a[None, :] + np.sin(angle)[:, None] * tangent
    axes = _cross3(np.broadcast_to(u_a, swing.shape), tangent)
    carried = np.where(
        moving[:, None],
        _rodrigues(np.broadcast_to(y_a, swing.shape), axes, angle),
        y_a[None, :],
    )
    return u, _rodrigues(carried, u, twist)


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress ``10 x^3 - 15 x^4 + 6 x^5`` with ``x = clip(tau, 0, 1)``."""
    x = np.clip(tau, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _rotate_about(vector: np.ndarray, axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """``vector`` (3,) turned about the unit ``axis`` by each of ``angles`` [rad] (Rodrigues)."""
    c = np.cos(angles)[:, None]
    s = np.sin(angles)[:, None]
    cross = np.cross(axis, vector)
    along = float(axis @ vector) * axis
    return vector[None, :] * c + cross[None, :] * s + along[None, :] * (1.0 - c)


def _bell_integral(u: float, duration: float) -> float:
    """``integral_0^u x^2 (duration - x)^2 dx`` for u in [0, duration]."""
    u = min(max(u, 0.0), duration)
    return duration * duration * u**3 / 3.0 - duration * u**4 / 2.0 + u**5 / 5.0


def _arc_point(
    p0: tuple[float, float, float],
    v0: tuple[float, float, float],
    a0: tuple[float, float, float],
    s: float,
    s_total: float,
    max_turn_rad: float,
) -> tuple[float, float, float]:
    """The point at arc length ``s`` [m] along the circle through ``p0`` tangent to ``v0`` with
    the curvature of (``v0``, ``a0``) (the osculating circle); the curvature is capped so that
    the turn over ``s_total`` stays below ``max_turn_rad``."""
    speed = math.sqrt(v0[0] ** 2 + v0[1] ** 2 + v0[2] ** 2)
    if speed < 1e-9:
        return p0
    e = (v0[0] / speed, v0[1] / speed, v0[2] / speed)
    along = a0[0] * e[0] + a0[1] * e[1] + a0[2] * e[2]
    perp = (a0[0] - along * e[0], a0[1] - along * e[1], a0[2] - along * e[2])
    perp_norm = math.sqrt(perp[0] ** 2 + perp[1] ** 2 + perp[2] ** 2)
    kappa = perp_norm / (speed * speed)
    if not (kappa > 1e-9 and math.isfinite(kappa)):
        return (p0[0] + s * e[0], p0[1] + s * e[1], p0[2] + s * e[2])
    if kappa * abs(s_total) > max_turn_rad:
        kappa = max_turn_rad / abs(s_total)
    nrm = (perp[0] / perp_norm, perp[1] / perp_norm, perp[2] / perp_norm)
    phi = kappa * s
    f_e = math.sin(phi) / kappa
    f_n = (1.0 - math.cos(phi)) / kappa
    return (
        p0[0] + f_e * e[0] + f_n * nrm[0],
        p0[1] + f_e * e[1] + f_n * nrm[1],
        p0[2] + f_e * e[2] + f_n * nrm[2],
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
    peak, t_peak, azimuth, elevation = _fast_phase_direction(
        times, pos, speed, config.fast_fraction
    )
    return Forecast(t_now, peak, t_peak, azimuth, elevation, method="constant_acceleration")


# ---------------------------------------------------------------------------------------- truth
@dataclass(frozen=True, slots=True)
class HandMotion:
    """What the hand actually did around one throw, read from the whole recording.

    Attributes:
        peak_speed_mps: Peak hand speed [m/s] (centred local cubic fit, see :func:`hand_motion`).
        t_peak_s: Its time [s].
        azimuth_deg, elevation_deg: Direction of the hand's displacement over the fast phase
            (the contiguous interval around the peak with speed >= half the peak) [deg].
        fast_phase_s: That interval (start, end) [s].
    """

    peak_speed_mps: float
    t_peak_s: float
    azimuth_deg: float
    elevation_deg: float
    fast_phase_s: tuple[float, float] = field(default=(math.nan, math.nan))


#: The hand-speed estimator of :func:`hand_motion` (what an operator's peak speed is measured by).
HAND_SPEED_HALF_WINDOW_S = 0.025
HAND_SPEED_DEGREE = 3


def _centred_speed(
    t: np.ndarray, pos: np.ndarray, half_window_s: float, degree: int = 2
) -> np.ndarray:
    """Speed at each sample from a least-squares polynomial of ``degree`` in time fitted to
    the positions within ``half_window_s`` of it (where the window holds too few, the
    ``degree + 1`` or so nearest samples); NaN where even those are too few."""
    return np.array([centred_speed_at(t, pos, k, half_window_s, degree) for k in range(len(t))])


def centred_speed_at(
    t: np.ndarray, pos: np.ndarray, k: int, half_window_s: float, degree: int = 2
) -> float:
    """The speed at sample ``k`` of :func:`_centred_speed` (NaN where too few samples)."""
    n = len(t)
    m = np.abs(t - t[k]) <= half_window_s + 1e-9
    if m.sum() < degree + 1:
        half = (degree + 1) // 2
        m = np.zeros(n, dtype=bool)
        m[max(k - half, 0) : k + half + 1] = True
    d = t[m] - t[k]
    if d.size < degree + 1:
        return math.nan
    A = np.vander(d, degree + 1, increasing=True)
    coef = np.linalg.lstsq(A, pos[m], rcond=None)[0]
    return float(np.linalg.norm(coef[1]))


def hand_motion(
    recording: Recording,
    start_s: float = -math.inf,
    stop_s: float = math.inf,
    *,
    half_window_s: float = HAND_SPEED_HALF_WINDOW_S,
    degree: int = HAND_SPEED_DEGREE,
    fast_fraction: float = 0.5,
) -> HandMotion:
    """The hand's peak speed and fast-phase direction between ``start_s`` and ``stop_s`` [s].

    The speed is that of a centred least-squares polynomial of ``degree`` in time over
    ``half_window_s`` either side of each sample (default: a cubic over +-25 ms, a
    Savitzky-Golay differentiator). Against the generator's noise-free truth on 80 seeds of 8
    synthetic operators (seeds 1000-1079; 120-360 Hz, marker noise, jitter) its peak is off by
    -1.6 % (mean) +- 1.4 % (sd); the quadratic over +-12.5 ms used before (three samples at
    120 Hz), -3.7 +- 2.1 %. Occluded frames are bridged by linear interpolation of the hand
    positions.
    """
    seen = ~np.isnan(recording.hand_m[:, 0])
    t_all = recording.t_s
    keep = seen & (t_all >= start_s - 0.05) & (t_all <= stop_s + 0.05)
    t = t_all[keep]
    pos = recording.hand_m[keep]
    nan = math.nan
    if t.size < degree + 1:
        return HandMotion(nan, nan, nan, nan)
    speed = _centred_speed(t, pos, half_window_s, degree)
    inside = (t >= start_s) & (t <= stop_s) & np.isfinite(speed)
    if not np.any(inside):
        return HandMotion(nan, nan, nan, nan)
    speed_in = np.where(inside, speed, -np.inf)
    k = int(np.nanargmax(speed_in))
    peak = float(speed[k])
    lo = hi = k
    while lo > 0 and speed[lo - 1] >= fast_fraction * peak:
        lo -= 1
    while hi < len(t) - 1 and speed[hi + 1] >= fast_fraction * peak:
        hi += 1
    d = pos[hi] - pos[lo]
    az, el = _direction_deg(float(d[0]), float(d[1]), float(d[2]))
    return HandMotion(peak, float(t[k]), az, el, (float(t[lo]), float(t[hi])))


def learn_forward_azimuth_deg(recording: Recording, *, still_s: float = 1.0) -> float:
    """The operator's forward direction [deg] from a still segment with the arm hanging.

    With the arm hanging, the upper arm's segment z axis (x proximal->distal, y the elbow hinge)
    points backwards (the forearm flexes forwards about +y): forward is its horizontal opposite.
    Pass the result as ``DetectorConfig.forward_azimuth_deg``.
    """
    from throwopt.operator.retarget import (  # local: retarget imports pinocchio
        is_rotation,
        quat_to_matrix,
    )

    t = recording.t_s
    if len(recording) == 0:
        raise RecordingError("an empty recording has no still segment", path=recording.source)
    keep = (t <= t[0] + still_s) & is_rotation(recording.ua_quat_wxyz)
    if not np.any(keep):
        raise RecordingError(
            f"no upper-arm orientation in the first {still_s} s to learn the forward direction",
            path=recording.source,
        )
    backward = np.zeros(3)
    for quat in recording.ua_quat_wxyz[keep]:
        backward += quat_to_matrix(quat)[:, 2]
    return math.degrees(math.atan2(-backward[1], -backward[0]))
