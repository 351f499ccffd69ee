"""The hand-path forecast (:mod:`throwopt.operator.forecast.line`: a straight or bowed line on one
minimum-jerk clock, with the path-end prior), its error bounds, and the detection of
Cartesian-path throws."""

from __future__ import annotations

import math

import numpy as np

from throwopt.benchmarks.detect_accuracy import run_detector
from throwopt.benchmarks.detect_families import judge_family_throw
from throwopt.operator.config import DetectorConfig
from throwopt.operator.forecast.bounds import error_bounds, path_progress, with_bounds
from throwopt.operator.forecast.chain import ChainGrid
from throwopt.operator.forecast.line import fit_path, reach_prior_m
from throwopt.operator.forecast.result import Forecast
from throwopt.operator.synthetic_families import family_non_throws, family_set


def _min_jerk(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return 10.0 * x**3 - 15.0 * x**4 + 6.0 * x**5


def _fast_phase_azimuth_deg(path: np.ndarray, dt: float) -> float:
    """Azimuth of the displacement over the contiguous stretch around the peak speed where the
    speed is at least half of it (the truth's definition), on a densely sampled path."""
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / dt
    k = int(np.argmax(speed))
    lo = k
    while lo > 0 and speed[lo - 1] >= 0.5 * speed[k]:
        lo -= 1
    hi = k
    while hi < speed.size - 1 and speed[hi + 1] >= 0.5 * speed[k]:
        hi += 1
    d = path[hi + 1] - path[lo]
    return math.degrees(math.atan2(d[1], d[0]))


def test_the_reach_prior_is_the_arm_with_the_elbow_flexed() -> None:
    # equal segments: the hand-shoulder distance with the elbow flexed by phi is 2 l cos(phi/2)
    config = DetectorConfig(arm_elbow_end_deg=20.0, arm_elbow_end_sigma_deg=15.0)
    distance, spread = reach_prior_m(config, 0.3, 0.3)
    assert math.isclose(distance, 0.6 * math.cos(math.radians(10.0)), rel_tol=1e-12)
    assert math.isclose(spread, distance - 0.6 * math.cos(math.radians(17.5)), rel_tol=1e-12)
    # a straight arm reaches the sum of its segments
    straight = DetectorConfig(arm_elbow_end_deg=0.0, arm_elbow_end_sigma_deg=15.0)
    assert math.isclose(reach_prior_m(straight, 0.3, 0.25)[0], 0.55, rel_tol=1e-12)


def _samples(
    rng: np.random.Generator, start: np.ndarray, move: np.ndarray, bow: np.ndarray, x_now: float
) -> tuple[np.ndarray, np.ndarray, float, float]:
    duration, rate_hz = 0.12, 240.0
    onset = -x_now * duration  # the clock's phase now is x_now
    tt = -np.arange(0.0, (x_now - 0.05) * duration, 1.0 / rate_hz)[::-1]  # the last one is now
    m = _min_jerk((tt - onset) / duration)
    position = start + m[:, None] * move + (m * m)[:, None] * bow
    return tt, position + rng.normal(0.0, 0.0005, position.shape), duration, onset


def test_a_straight_line_is_fitted_as_one_with_its_clock() -> None:
    # half-way through a 0.12 s minimum-jerk line (0.5 mm noise), with the end prior centred on
    # the true end: the duration and the move come back within a few per cent, and the F test
    # keeps the straight line (the bow is exactly zero)
    rng = np.random.default_rng(11)
    config = DetectorConfig()
    grid = ChainGrid.from_config(config)
    start, move = np.array([-0.2, 0.1, 1.6]), np.array([0.7, 0.2, -0.3])
    tt, position, duration, onset = _samples(rng, start, move, np.zeros(3), 0.5)
    end = start + move
    shoulder = end - np.array([0.55, 0.0, 0.0])
    fit = fit_path(config, grid, tt, position, (shoulder, 0.55, 0.02))
    assert not np.any(fit.bow)
    assert abs(fit.duration / duration - 1.0) < 0.05, fit.duration
    assert abs(fit.onset - onset) < 0.005, fit.onset
    assert np.linalg.norm(fit.move - move) < 0.03 * np.linalg.norm(move), fit.move
    assert fit.rms_m < 0.001


def test_a_bowed_path_is_fitted_with_its_bow_and_its_direction() -> None:
    # a line bowed sideways by 8 cm at its middle (m^2 coefficient -4 * 0.08 along +y, the
    # linear term +4 * 0.08), 60 % of the way through its clock: the F test takes the bow, and
    # the direction of the fitted path's fast phase is the true path's within 1 deg (a
    # straight line would be 10+ deg off)
    rng = np.random.default_rng(12)
    config = DetectorConfig()
    grid = ChainGrid.from_config(config)
    chord = np.array([0.6, 0.0, -0.2])
    side = np.array([0.0, 1.0, 0.0]) * 0.08
    start, move, bow = np.array([-0.2, 0.0, 1.6]), chord + 4.0 * side, -4.0 * side
    tt, position, duration, onset = _samples(rng, start, move, bow, 0.6)
    fit = fit_path(config, grid, tt, position, None)
    assert np.linalg.norm(fit.bow) > 0.1, fit.bow
    dt = 1e-4
    t = np.arange(0.0, 1.0 + dt, dt)
    m_true = _min_jerk(t)
    truth = start + m_true[:, None] * move + (m_true**2)[:, None] * bow
    m_fit = _min_jerk((t * duration + onset - fit.onset) / fit.duration)
    fitted = fit.start + m_fit[:, None] * fit.move + (m_fit**2)[:, None] * fit.bow
    true_azimuth = _fast_phase_azimuth_deg(truth, dt)
    assert abs(_fast_phase_azimuth_deg(fitted, dt) - true_azimuth) < 1.0
    straight = fit_path(DetectorConfig(line_bow_sigma_m=0.0), grid, tt, position, None)
    assert not np.any(straight.bow)
    line_azimuth = math.degrees(math.atan2(straight.move[1], straight.move[0]))
    assert abs(line_azimuth - true_azimuth) > 10.0


def test_hand_path_bounds_follow_the_path_still_to_come() -> None:
    # a forecast at its own peak is half-way along its path; the bounds shrink as the hand
    # moves on, and they are read off the progress, not off the speed fraction
    def at(t_s: float) -> Forecast:
        return Forecast(t_s, 8.0, 1.0, 0.0, 0.0, method="line_min_jerk", duration_s=0.1)

    assert math.isclose(path_progress(at(1.0)), 0.5, abs_tol=1e-12)
    assert math.isclose(path_progress(at(0.995)), 10 * 0.45**3 - 15 * 0.45**4 + 6 * 0.45**5)
    early, late = with_bounds(at(0.96), 8.0, math.nan), with_bounds(at(0.99), 8.0, math.nan)
    assert early.azimuth_error_bound_deg > late.azimuth_error_bound_deg > 0.0
    assert early.speed_error_bound >= late.speed_error_bound > 0.0
    expected = error_bounds("line_min_jerk", path_progress(at(0.96)))
    assert (early.speed_error_bound, early.azimuth_error_bound_deg) == expected


def test_straight_line_throws_aimed_down_are_detected_in_time() -> None:
    # Cartesian-path throws whose hand falls at up to 0.75 of its speed from the cocked pose:
    # each detected once; with a descent limit of 0.5 of the speed some are never detected (seed 7101: held out,
    # neither a tuning seed nor one bench detect judges on)
    throws = [
        m
        for _, made in family_set("straight_line", 7101, n_operators=2, n_throws_each=4)
        for m in made
    ]
    judged = [
        judge_family_throw(run_detector(m.recording, DetectorConfig()), m.truth) for m in throws
    ]
    assert all(r["n_detections"] == 1 for r in judged)
    # how many are forecast in time is the benchmark's figure (bench detect), not this test's
    strict = DetectorConfig(max_descent_fraction=0.5)
    assert any(not run_detector(m.recording, strict) for m in throws)


def test_everyday_motions_start_no_throw() -> None:
    # one of every non-throw kind (waves, reaches, a head scratch, a rehearsal...) by operators
    # of many sizes and styles
    for sample in family_non_throws(104, n_each=1):
        assert not run_detector(sample.recording, DetectorConfig()), sample.kind
