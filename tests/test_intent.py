"""The throw detector and its forecasts: velocity estimator, rules, events, config, forward
axis, the chain, arm and baseline forecasts."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from throwopt.errors import ConfigError
from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowEnded, ThrowStarted
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import ArmFrame
from throwopt.operator.retarget import learn_forward_azimuth_deg
from throwopt.operator.synthetic import (
    OperatorSpec,
    ThrowSpec,
    random_throw,
    synthesize_non_throw,
    synthesize_throw,
)

#: A start at 7 m/s of hand speed (no slow tier): the operating point at which the one-clock
#: synthetic throws below hold the chain forecast's targets (with the default 2.4 m/s start the
#: first forecast comes earlier, and its spread is what ``Forecast.speed_error_bound`` states).
FAST_START = DetectorConfig(min_start_speed_mps=7.0)


@pytest.mark.parametrize("rate_hz", [120.0, 240.0, 360.0])
def test_causal_fit_is_exact_on_a_quadratic_with_jitter_and_dropouts(rate_hz: float) -> None:
    rng = np.random.default_rng(int(rate_hz))
    detector = ThrowDetector()
    t = np.cumsum(rng.uniform(0.7, 1.3, 201) / rate_hz)
    for k, tk in enumerate(t):
        if k % 7 == 3:
            detector.update(ArmFrame(tk))  # occluded
            continue
        pos = (0.3 * tk + 1.5 * tk * tk, -0.2 * tk, 0.1 - 2.0 * tk * tk)
        detector.update(ArmFrame(tk, hand_m=pos, elbow_m=(0, 0, -0.3)))
    tk = float(t[-1])
    np.testing.assert_allclose(detector.velocity_mps, (0.3 + 3 * tk, -0.2, -4 * tk), atol=1e-8)
    np.testing.assert_allclose(detector.acceleration_mps2, (3.0, 0.0, -4.0), atol=1e-6)


def _events(sample, config: DetectorConfig | None = None) -> list:
    detector = ThrowDetector(config)
    events = []
    for frame in sample.recording.frames():
        events += detector.update(frame)
    return events


def test_a_clean_throw_is_detected_once_with_a_forecast_before_the_peak() -> None:
    sample = synthesize_throw(
        ThrowSpec(peak_speed_mps=16.0), OperatorSpec(rate_hz=240.0), np.random.default_rng(1)
    )
    events = _events(sample)
    starts = [e for e in events if isinstance(e, ThrowStarted)]
    ends = [e for e in events if isinstance(e, ThrowEnded)]
    assert len(starts) == 1 and len(ends) == 1 and ends[0].reason == "rules"
    assert sample.truth is not None
    forecast = starts[0].forecast
    assert forecast.t_s == starts[0].t_s < sample.truth.t_peak_s
    assert sample.truth.fast_phase_s[0] - 0.05 < forecast.t_s
    refits = [e for e in events if isinstance(e, ForecastUpdated)]
    assert 1 <= len(refits) <= DetectorConfig().max_refits
    assert all(starts[0].t_s < e.t_s < ends[0].t_s for e in refits)
    assert math.isfinite(forecast.peak_speed_mps) and forecast.peak_speed_mps > 7.0


@pytest.mark.parametrize("kind", ["slow_reach", "underhand_swing", "raise_arm"])
def test_non_throws_do_not_fire(kind: str) -> None:
    sample = synthesize_non_throw(kind, OperatorSpec(noise_m=0.001), np.random.default_rng(9))
    assert not [e for e in _events(sample) if isinstance(e, ThrowStarted)]


def test_the_rules_need_the_hand_behind_the_elbow() -> None:
    sample = synthesize_throw(ThrowSpec(), OperatorSpec(), np.random.default_rng(1))
    strict = dataclasses.replace(DetectorConfig(), max_hand_ahead_of_elbow_m=-1.0)
    assert not [e for e in _events(sample, strict) if isinstance(e, ThrowStarted)]


def test_forward_axis_learned_at_calibration_handles_a_turned_operator() -> None:
    sample = synthesize_throw(
        ThrowSpec(azimuth_deg=100.0), OperatorSpec(), np.random.default_rng(2)
    )
    forward = learn_forward_azimuth_deg(sample.recording)
    assert forward == pytest.approx(100.0, abs=1e-6)
    plain = [e for e in _events(sample) if isinstance(e, ThrowStarted)]
    turned = dataclasses.replace(DetectorConfig(), forward_azimuth_deg=forward)
    learned = [e for e in _events(sample, turned) if isinstance(e, ThrowStarted)]
    assert not plain and len(learned) == 1
    assert sample.truth is not None
    assert abs(learned[0].forecast.azimuth_deg - sample.truth.azimuth_deg) < 30.0


def test_bad_config_and_time_going_back() -> None:
    with pytest.raises(ConfigError, match="min_start_speed_mps"):
        DetectorConfig(min_start_speed_mps=-1.0)
    with pytest.raises(ConfigError, match="min_fit_samples"):
        DetectorConfig(min_fit_samples=2)
    detector = ThrowDetector()
    detector.update(ArmFrame(1.0))
    with pytest.raises(ValueError, match="does not come after"):
        detector.update(ArmFrame(1.0))


def test_wave_does_not_fire() -> None:
    for seed in range(4):
        sample = synthesize_non_throw(
            "wave", OperatorSpec(noise_m=0.001), np.random.default_rng(seed)
        )
        assert not [e for e in _events(sample) if isinstance(e, ThrowStarted)], seed


def test_an_unknown_forecast_method_is_refused() -> None:
    for method in ("neural", "nope"):
        with pytest.raises(ConfigError, match="forecast_method"):
            DetectorConfig(forecast_method=method)


def _first_forecast(sample, config: DetectorConfig):
    starts = [e for e in _events(sample, config) if isinstance(e, ThrowStarted)]
    assert len(starts) == 1, f"expected one detection, got {len(starts)}"
    return starts[0].forecast


# ------------------------------------------------------------------ the arm forecast (fallback)
def _wrap(angle_deg: float) -> float:
    return (angle_deg + 180.0) % 360.0 - 180.0


def test_swing_twist_round_trip_and_geometry() -> None:
    from throwopt.operator.forecast.arm import swing_twist, swing_twist_inverse

    rng = np.random.default_rng(7)
    u_a = rng.normal(size=3)
    u_a /= np.linalg.norm(u_a)
    y_a = np.cross(u_a, rng.normal(size=3))
    y_a /= np.linalg.norm(y_a)
    swing = rng.normal(size=(50, 3))
    swing -= (swing @ u_a)[:, None] * u_a[None, :]
    swing *= (rng.uniform(0.0, 2.5, 50) / np.linalg.norm(swing, axis=1))[:, None]
    twist = rng.uniform(-2.0, 2.0, 50)
    u, y = swing_twist_inverse(u_a, y_a, swing, twist)
    # independent checks: unit directions at the swing angle from u_a, hinge perpendicular
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(y, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(u * y, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(
        np.arccos(np.clip(u @ u_a, -1, 1)), np.linalg.norm(swing, axis=1), atol=1e-9
    )
    swing_back, twist_back = swing_twist(u_a, y_a, u, y)
    np.testing.assert_allclose(swing_back, swing, atol=1e-9)
    np.testing.assert_allclose(
        (twist_back - twist + math.pi) % (2 * math.pi) - math.pi, 0.0, atol=1e-9
    )


def test_arm_forecast_converges_on_clean_throws() -> None:
    # noise-free operators at 360 Hz, six random throws: the first forecast is within 25 % and
    # 8 deg, and a forecast 5 ms before the peak within 10 % and 8 deg (the model's path is a
    # swing-twist of the upper arm, not the generator's joint chain: a few deg of bias remain)
    rng = np.random.default_rng(21)
    for k in range(6):
        sample = synthesize_throw(random_throw(rng), OperatorSpec(rate_hz=360.0), rng)
        truth = sample.truth
        assert truth is not None
        detector = ThrowDetector(DetectorConfig(forecast_method="arm"))
        first = None
        for frame in sample.recording.frames():
            if frame.t_s > truth.t_peak_s - 0.005:
                break
            for event in detector.update(frame):
                if isinstance(event, ThrowStarted):
                    first = event.forecast
        assert first is not None and first.method == "arm_min_jerk", k
        assert abs(first.peak_speed_mps / truth.peak_speed_mps - 1.0) < 0.25, (k, first)
        assert abs(_wrap(first.azimuth_deg - truth.azimuth_deg)) < 8.0, (k, first)
        late = detector.forecast(frame.t_s)
        assert abs(late.peak_speed_mps / truth.peak_speed_mps - 1.0) < 0.10, (k, late)
        assert abs(_wrap(late.azimuth_deg - truth.azimuth_deg)) < 8.0, (k, late)


def test_arm_forecast_turns_with_the_operator() -> None:
    operator = OperatorSpec(rate_hz=240.0, upper_arm_m=0.33, forearm_m=0.28)
    angle_deg = 53.0
    plain = synthesize_throw(ThrowSpec(azimuth_deg=0.0), operator, np.random.default_rng(5))
    turned = synthesize_throw(ThrowSpec(azimuth_deg=angle_deg), operator, np.random.default_rng(5))
    config = DetectorConfig(forecast_method="arm")
    f0 = _first_forecast(plain, config)
    f1 = _first_forecast(turned, dataclasses.replace(config, forward_azimuth_deg=angle_deg))
    assert f0.method == f1.method == "arm_min_jerk"
    assert abs(_wrap(f1.azimuth_deg - f0.azimuth_deg) - angle_deg) < 1e-6
    assert f1.peak_speed_mps == pytest.approx(f0.peak_speed_mps, rel=1e-9)
    assert f1.elevation_deg == pytest.approx(f0.elevation_deg, abs=1e-9)


def test_first_forecast_waits_for_the_elbow_to_extend() -> None:
    # with a low start threshold the rules hold while the elbow has barely moved: the first
    # forecast waits until it has extended by first_forecast_min_extension_deg (the end
    # threshold is lowered too, or the slow start would also satisfy the end rules)
    sample = synthesize_throw(
        ThrowSpec(peak_speed_mps=16.0), OperatorSpec(rate_hz=360.0), np.random.default_rng(8)
    )
    # (the first forecast's gate, which may wait longer, is off: this is the elbow's wait)
    early = DetectorConfig(
        min_start_speed_mps=1.5,
        max_end_speed_mps=1.0,
        max_forearm_only_speed_mps=1.5,
        is_first_forecast_gated=False,
    )
    ends = [e for e in _events(sample, early) if isinstance(e, ThrowEnded)]
    assert sample.truth is not None
    assert len(ends) == 1 and ends[0].t_s > sample.truth.t_peak_s
    starts = [e for e in _events(sample, early) if isinstance(e, ThrowStarted)]
    assert len(starts) == 1
    start = starts[0]
    assert start.t_rules_s < start.t_s <= start.t_rules_s + early.first_forecast_max_delay_s
    assert start.t_detected_s == start.t_rules_s
    rec = sample.recording
    upper = rec.elbow_m - rec.shoulder_m
    fore = rec.hand_m - rec.elbow_m
    flexion = np.degrees(
        np.arccos(
            np.sum(upper * fore, axis=1)
            / (np.linalg.norm(upper, axis=1) * np.linalg.norm(fore, axis=1))
        )
    )
    t = rec.t_s
    k = int(np.argmin(np.abs(t - start.t_s)))
    window = (t >= start.t_s - early.first_forecast_extension_window_s) & (t <= start.t_s)
    assert flexion[window].max() - flexion[k] >= early.first_forecast_min_extension_deg
    k_prev = k - 1  # one frame earlier it had not yet
    window_prev = (t >= t[k_prev] - early.first_forecast_extension_window_s) & (t <= t[k_prev])
    assert flexion[window_prev].max() - flexion[k_prev] < early.first_forecast_min_extension_deg
    # without the wait the first forecast is made on the detection frame
    now = dataclasses.replace(early, first_forecast_min_extension_deg=0.0)
    immediate = [e for e in _events(sample, now) if isinstance(e, ThrowStarted)]
    assert len(immediate) == 1 and immediate[0].t_s == immediate[0].t_rules_s == start.t_rules_s


def test_arm_forecast_peak_is_not_below_what_was_seen_and_falls_back_without_the_arm() -> None:
    sample = synthesize_throw(
        ThrowSpec(peak_speed_mps=15.0), OperatorSpec(rate_hz=240.0), np.random.default_rng(4)
    )
    detector = ThrowDetector(DetectorConfig(forecast_method="arm"))
    seen = 0.0
    forecasts = []
    for frame in sample.recording.frames():
        events = detector.update(frame)
        if detector.is_throwing or events:
            speed = math.sqrt(sum(v * v for v in detector.velocity_mps))
            if speed == speed:
                seen = max(seen, speed)
        forecasts += [(e.forecast, seen) for e in events if hasattr(e, "forecast")]
    assert 2 <= len(forecasts) <= 1 + DetectorConfig().max_refits
    for (before, _), (after, _) in zip(forecasts, forecasts[1:], strict=False):
        assert after.t_s <= before.t_peak_s, "a refit after the predicted peak"
    for forecast, fastest in forecasts:
        assert forecast.method == "arm_min_jerk"
        assert forecast.peak_speed_mps >= fastest - 1e-9
    for method in ("arm", "chain"):
        bare = ThrowDetector(DetectorConfig(forecast_method=method))
        for k in range(40):
            t = 0.01 * k
            bare.update(ArmFrame(t, hand_m=(t, 0.0, 0.3)))
        assert bare.forecast(0.39).method == "min_jerk_grid", method


def test_arm_config_is_checked() -> None:
    with pytest.raises(ConfigError, match="arm_max_duration_s"):
        DetectorConfig(arm_min_duration_s=0.5, arm_max_duration_s=0.4)
    with pytest.raises(ConfigError, match="arm_grid_size"):
        DetectorConfig(arm_grid_size=2)
    with pytest.raises(ConfigError, match="arm_angle_sigma_rad"):
        DetectorConfig(arm_angle_sigma_rad=0.0)
    with pytest.raises(ConfigError, match="first_forecast_max_delay_s"):
        DetectorConfig(first_forecast_max_delay_s=-0.1)


# ------------------------------------------------------------------ the chain forecast (default)
def test_chain_angles_invert_the_generators_joint_chain() -> None:
    # the synthetic operator's own forward kinematics (throwopt.operator.synthetic._arm, an independent
    # implementation with rotation matrices) turned by phi: the angles come back exactly, and
    # chain_directions maps them back onto the same unit directions
    from throwopt.operator.forecast.chain import chain_angles, chain_directions
    from throwopt.operator.synthetic import _arm

    rng = np.random.default_rng(31)
    n = 200
    q = np.column_stack(
        [
            rng.uniform(-1.0, 3.2, n),
            rng.uniform(-0.6, 1.2, n),
            rng.uniform(-1.4, 2.0, n),
            rng.uniform(0.05, 2.6, n),
        ]
    )
    for phi_deg in (0.0, 37.0, -140.0):
        phi = math.radians(phi_deg)
        elbow, hand, _, _ = _arm(q, OperatorSpec(upper_arm_m=0.31, forearm_m=0.26), phi)
        u = elbow / np.linalg.norm(elbow, axis=1)[:, None]
        fore = hand - elbow
        f = fore / np.linalg.norm(fore, axis=1)[:, None]
        for k in range(n):  # row by row: no unwrapping across unrelated poses
            back = chain_angles(u[k : k + 1], f[k : k + 1], phi)[0]
            np.testing.assert_allclose(back, q[k], atol=1e-9, err_msg=f"phi {phi_deg}, row {k}")
        u2, f2 = chain_directions(q, phi)
        np.testing.assert_allclose(u2, u, atol=1e-12)
        np.testing.assert_allclose(f2, f, atol=1e-12)


def test_swing_azimuth_is_the_pitch_plane_of_the_upper_arm() -> None:
    from throwopt.operator.forecast.chain import chain_directions, swing_azimuth_rad

    config = DetectorConfig(forward_azimuth_deg=12.0)
    for phi_deg in (0.0, 25.0, -70.0, 160.0):
        phi = math.radians(phi_deg)
        q = np.array([[2.5, 0.0, 0.3, 1.9], [1.9, 0.0, 0.1, 1.2]])  # a falling pitch only
        u, _ = chain_directions(q, phi)
        assert _wrap(math.degrees(swing_azimuth_rad(u[0], u[1], config)) - phi_deg) == (
            pytest.approx(0.0, abs=1e-9)
        )
    # a swing smaller than chain_min_swing_deg: the forward azimuth
    u, _ = chain_directions(np.array([[2.5, 0.0, 0.0, 1.0], [2.49, 0.0, 0.0, 1.0]]), 0.7)
    assert swing_azimuth_rad(u[0], u[1], config) == pytest.approx(math.radians(12.0), abs=1e-12)


def _lstsq_clock_cost(
    tt: np.ndarray, q: np.ndarray, duration: float, onset: float, sigma: float
) -> tuple[float, np.ndarray]:
    """Squared residual over sigma^2 and the (start, move) rows of the plain lstsq fit."""
    x = np.clip((tt - onset) / duration, 0.0, 1.0)
    basis = np.column_stack([np.ones_like(x), x**3 * (10 - 15 * x + 6 * x * x)])
    coef, *_ = np.linalg.lstsq(basis, q, rcond=None)
    return float(np.sum((basis @ coef - q) ** 2)) / sigma**2, coef


def test_chain_clock_fit_is_least_squares_and_no_worse_than_its_grid() -> None:
    # for the clock it returns, (start, move) are the linear least-squares solution (checked
    # with lstsq); its cost is no higher than that of any coarse grid point (computed here
    # independently); and on noise-free data well into the movement (phase 0.6-0.8), priors off,
    # it finds the duration within 15 % and the onset within 6 ms. Earlier in the movement the
    # duration/amplitude valley is long and flat: there the priors carry the fit (see
    # docs/forecast.md; the synthetic benchmark measures the result)
    from throwopt.operator.forecast.chain import ChainGrid, fit_clock

    config = DetectorConfig(arm_elbow_end_sigma_deg=1e6, arm_log_duration_sigma=1e6)
    grid = ChainGrid.from_config(config)
    sigma = config.arm_angle_sigma_rad
    rng = np.random.default_rng(3)
    for _ in range(5):
        duration = float(rng.uniform(0.08, 0.25))
        onset = -float(rng.uniform(0.6, 0.8)) * duration
        start = rng.uniform(-1.0, 2.0, 4)
        move = rng.uniform(-1.5, 1.5, 4)
        tt = np.arange(onset - 0.02, 1e-9, 1.0 / 360.0)
        x = np.clip((tt - onset) / duration, 0.0, 1.0)
        q = start + move * (x**3 * (10 - 15 * x + 6 * x * x))[:, None]
        q += rng.normal(0.0, 1e-4, q.shape)

        fitted_t, fitted_onset, fitted_start, fitted_move, _ = fit_clock(config, grid, tt, q)
        cost, coef = _lstsq_clock_cost(tt, q, fitted_t, fitted_onset, sigma)
        np.testing.assert_allclose(fitted_start, coef[0], atol=1e-9)
        np.testing.assert_allclose(fitted_move, coef[1], atol=1e-9)
        for log_t in np.linspace(math.log(0.04), math.log(0.4), config.chain_grid_size):
            for phase in np.linspace(0.02, 0.95, config.chain_grid_size):
                duration_k = math.exp(log_t)
                grid_cost, _ = _lstsq_clock_cost(tt, q, duration_k, -phase * duration_k, sigma)
                assert cost <= grid_cost + 1e-6 * max(grid_cost, 1.0) + 1e-9
        assert fitted_t == pytest.approx(duration, rel=0.15)
        assert fitted_onset == pytest.approx(onset, abs=0.006)


def test_chain_forecast_meets_the_targets_on_clean_throws() -> None:
    # noise-free operators (arm lengths and rates drawn at random), six throws: the first
    # forecast, made when the rules hold, is within 15 % and 5 deg and made before the peak
    rng = np.random.default_rng(41)
    for k in range(6):
        operator = OperatorSpec(
            upper_arm_m=float(rng.uniform(0.26, 0.36)),
            forearm_m=float(rng.uniform(0.23, 0.31)),
            rate_hz=float(rng.choice([120.0, 240.0, 360.0])),
        )
        sample = synthesize_throw(random_throw(rng), operator, rng)
        truth = sample.truth
        assert truth is not None
        starts = [e for e in _events(sample, FAST_START) if isinstance(e, ThrowStarted)]
        assert len(starts) == 1, k
        first = starts[0].forecast
        assert first.method == "chain_min_jerk", k
        assert starts[0].t_s == starts[0].t_rules_s, k  # no wait on these throws
        assert first.t_s < truth.t_peak_s - 0.01, k
        assert abs(first.peak_speed_mps / truth.peak_speed_mps - 1.0) < 0.15, (k, first, truth)
        assert abs(_wrap(first.azimuth_deg - truth.azimuth_deg)) < 5.0, (k, first, truth)


def test_chain_forecast_turns_with_the_operator() -> None:
    operator = OperatorSpec(rate_hz=240.0, upper_arm_m=0.33, forearm_m=0.28)
    angle_deg = 53.0
    plain = synthesize_throw(ThrowSpec(azimuth_deg=0.0), operator, np.random.default_rng(5))
    turned = synthesize_throw(ThrowSpec(azimuth_deg=angle_deg), operator, np.random.default_rng(5))
    config = DetectorConfig()
    f0 = _first_forecast(plain, config)
    f1 = _first_forecast(turned, dataclasses.replace(config, forward_azimuth_deg=angle_deg))
    assert f0.method == f1.method == "chain_min_jerk"
    assert abs(_wrap(f1.azimuth_deg - f0.azimuth_deg) - angle_deg) < 1e-6
    assert f1.peak_speed_mps == pytest.approx(f0.peak_speed_mps, rel=1e-9)
    assert f1.elevation_deg == pytest.approx(f0.elevation_deg, abs=1e-9)


def test_chain_forecast_falls_back_to_the_arm_when_the_arm_is_not_one_chain() -> None:
    # the reliability criterion: an RMS residual above chain_max_rms_deg hands over to the
    # swing-twist arm forecast (the hand-path fallback off: its early stretch of this
    # joint-driven hand path is straight within line_max_rms_m); on a clean throw the chain
    # fits to a fraction of a degree
    sample = synthesize_throw(ThrowSpec(), OperatorSpec(rate_hz=240.0), np.random.default_rng(6))
    clean = ThrowDetector()
    strict = ThrowDetector(DetectorConfig(chain_max_rms_deg=1e-6, line_max_rms_m=0.0))
    assert math.isnan(clean.chain_fit_rms_deg)
    methods = []
    for detector in (clean, strict):
        for frame in sample.recording.frames():
            for event in detector.update(frame):
                if isinstance(event, ThrowStarted):
                    methods.append(event.forecast.method)
                    if detector is clean:
                        assert detector.chain_fit_rms_deg < 0.2
    assert methods == ["chain_min_jerk", "arm_min_jerk"]


def test_arm_rows_match_the_ring() -> None:
    rng = np.random.default_rng(2)
    detector = ThrowDetector()
    t = 0.0
    for k in range(400):  # more than the ring holds, with occlusions
        t += float(rng.uniform(0.002, 0.005))
        hidden = k % 5 == 2
        hand = (math.nan, math.nan, math.nan) if hidden else tuple(rng.normal(size=3))
        detector.update(
            ArmFrame(t, shoulder_m=(0.0, 0.0, 0.0), elbow_m=tuple(rng.normal(size=3)), hand_m=hand)
        )
    since = t - 0.3
    ring = detector._arm
    rows = [
        [column[ring.index(age)] for column in ring.columns]
        for age in range(ring.count)
        if ring.columns[0][ring.index(age)] >= since
    ][::-1]
    np.testing.assert_array_equal(ring.rows_since(since), np.array(rows))


def test_vectorised_baseline_matches_the_sampled_loop() -> None:
    # the constant-acceleration baseline against an obvious per-sample loop (the definition)
    from throwopt.operator.forecast.baseline import constant_acceleration_forecast

    rng = np.random.default_rng(12)
    config = DetectorConfig()
    for _ in range(20):
        n = int(rng.integers(1, 40))
        observed: list[list[float]] = [[] for _ in range(11)]
        observed[0] = list(np.sort(rng.uniform(-0.3, 0.0, n)))
        observed[1] = list(rng.uniform(0.0, 8.0, n))
        for k in (8, 9, 10):
            observed[k] = list(rng.normal(size=n))
        p, v, a = rng.normal(size=3), rng.normal(0, 5, 3), rng.normal(0, 40, 3)
        got = constant_acceleration_forecast(0.0, tuple(p), tuple(v), tuple(a), observed, config)
        times, speed = list(observed[0]), list(observed[1])
        pos = [np.array(x) for x in zip(observed[8], observed[9], observed[10], strict=True)]
        for k in range(1, round(config.horizon_s / 0.0025) + 1):
            h = k * 0.0025
            times.append(h)
            speed.append(float(np.linalg.norm(v + h * a)))
            pos.append(p + h * v + 0.5 * h * h * a)
        k = max(range(len(speed)), key=speed.__getitem__)
        lo = hi = k
        while lo > 0 and speed[lo - 1] >= 0.5 * speed[k]:
            lo -= 1
        while hi < len(speed) - 1 and speed[hi + 1] >= 0.5 * speed[k]:
            hi += 1
        if hi == lo:
            lo, hi = max(lo - 1, 0), min(hi + 1, len(speed) - 1)
        d = pos[hi] - pos[lo]
        assert got.peak_speed_mps == pytest.approx(speed[k], rel=1e-12)
        assert got.t_peak_s == pytest.approx(times[k], abs=1e-12)
        assert got.azimuth_deg == pytest.approx(math.degrees(math.atan2(d[1], d[0])), abs=1e-9)
        assert got.elevation_deg == pytest.approx(
            math.degrees(math.atan2(d[2], math.hypot(d[0], d[1]))), abs=1e-9
        )


def test_chain_config_is_checked() -> None:
    with pytest.raises(ConfigError, match="chain_grid_size"):
        DetectorConfig(chain_grid_size=3)
    with pytest.raises(ConfigError, match="chain_zoom_steps"):
        DetectorConfig(chain_zoom_steps=-1)
    with pytest.raises(ConfigError, match="chain_min_swing_deg"):
        DetectorConfig(chain_min_swing_deg=0.0)
    with pytest.raises(ConfigError, match="chain_max_rms_deg"):
        DetectorConfig(chain_max_rms_deg=0.0)
    assert DetectorConfig().forecast_method == "chain"


@pytest.mark.parametrize(("lag_s", "ratio", "speed_mps"), [(0.01, 1.0, 14.0), (0.02, 0.8, 18.0)])
def test_two_clock_chain_follows_an_elbow_that_starts_late(
    lag_s: float, ratio: float, speed_mps: float
) -> None:
    # a noise-free throw whose yaw and elbow start after the shoulder (not one clock): the
    # one-clock chain misses the direction by more than 10 deg; with chain_clocks=0 the
    # two-clock fit is chosen (its RMS residual is far lower) and gets within 5 deg; the speed
    # stays the one clock's (18-21 % high here: the lagging elbow's clock is not yet known)
    spec = ThrowSpec(
        azimuth_deg=10.0, peak_speed_mps=speed_mps, distal_lag_s=lag_s, distal_duration_ratio=ratio
    )
    sample = synthesize_throw(spec, OperatorSpec(rate_hz=360.0), np.random.default_rng(0))
    truth = sample.truth
    assert truth is not None
    one = _first_forecast(sample, dataclasses.replace(FAST_START, chain_clocks=1))
    best = _first_forecast(sample, dataclasses.replace(FAST_START, chain_clocks=0))
    assert one.method == "chain_min_jerk"
    assert abs(_wrap(one.azimuth_deg - truth.azimuth_deg)) > 10.0
    assert best.method == "chain_two_clock_min_jerk"
    assert abs(_wrap(best.azimuth_deg - truth.azimuth_deg)) < 5.0, best
    assert abs(best.peak_speed_mps / truth.peak_speed_mps - 1.0) < 0.25, best
    # and on a one-clock throw the choice stays with one clock
    plain = synthesize_throw(ThrowSpec(), OperatorSpec(rate_hz=360.0), np.random.default_rng(0))
    assert _first_forecast(plain, DetectorConfig(chain_clocks=0)).method == "chain_min_jerk"


def test_chain_clock_options_are_checked() -> None:
    with pytest.raises(ConfigError, match="chain_clocks"):
        DetectorConfig(chain_clocks=3)
    with pytest.raises(ConfigError, match="chain_two_clock_ratio"):
        DetectorConfig(chain_two_clock_ratio=0.9)


def _starts(recording, config=None) -> tuple[list[ThrowStarted], ThrowDetector]:
    detector = ThrowDetector(config)
    starts = []
    for frame in recording.frames():
        starts += [e for e in detector.update(frame) if isinstance(e, ThrowStarted)]
    return starts, detector


@pytest.mark.parametrize("glitch", [(5.0, 5.0, 5.0), (1e200, 0.0, 0.0), (math.inf, 0.0, 0.0)])
def test_a_glitched_marker_sample_is_left_out_not_thrown(glitch) -> None:
    """One corrupt hand sample in the wind-up (a mislabelled marker, a bad packet) made a
    phantom throw; it is taken as occluded, and the real throw is unchanged."""
    sample = synthesize_throw(
        ThrowSpec(peak_speed_mps=16.0), OperatorSpec(rate_hz=240.0), np.random.default_rng(1)
    )
    clean, _ = _starts(sample.recording)
    frames = list(sample.recording.frames())
    k = 400  # the wind-up, 0.35 s before the peak
    frames[k] = dataclasses.replace(frames[k], hand_m=glitch)
    from throwopt.operator.recording import Recording

    glitched = Recording.from_frames(frames)
    starts, detector = _starts(glitched)
    assert len(clean) == 1 and len(starts) == 1, [s.forecast.azimuth_deg for s in starts]
    assert starts[0].forecast == clean[0].forecast
    assert detector.glitches == 1
    # without the gate, the phantom (the test's own check that the glitch matters)
    if math.isfinite(glitch[0]) and glitch[0] < 10:
        ungated, _ = _starts(glitched, DetectorConfig(max_marker_speed_mps=1e9))
        assert len(ungated) == 2


def test_a_marker_that_really_moved_is_taken_up_after_a_few_frames() -> None:
    """A whole arm that jumps 10 m and stays there (a rigid body re-labelled, the origin moved)
    is followed after ``marker_jump_frames`` frames, not left out for ever."""
    sample = synthesize_throw(
        ThrowSpec(peak_speed_mps=16.0), OperatorSpec(rate_hz=240.0), np.random.default_rng(1)
    )
    offset = np.array([0.0, 10.0, 0.0])  # further than 60 m/s for marker_jump_frames frames
    frames = [
        dataclasses.replace(
            f,
            hand_m=tuple(np.add(f.hand_m, offset)),
            elbow_m=tuple(np.add(f.elbow_m, offset)),
            shoulder_m=tuple(np.add(f.shoulder_m, offset)),
        )
        if i >= 100
        else f
        for i, f in enumerate(sample.recording.frames())
    ]
    from throwopt.operator.recording import Recording

    starts, detector = _starts(Recording.from_frames(frames))
    jump = DetectorConfig().marker_jump_frames
    assert detector.glitches == 3 * (jump - 1)
    assert len(starts) == 1 and starts[0].t_s > frames[100 + jump].t_s


def test_corrupt_samples_in_a_row_do_not_make_a_single_wild_one_the_marker() -> None:
    """Eleven non-finite samples and then one far off (a corrupt burst) were counted as a
    marker that "really moved": the wild one became its position and the next eleven real
    samples were thrown away. A jump is taken only from samples that agree with each other."""
    sample = synthesize_throw(
        ThrowSpec(peak_speed_mps=16.0), OperatorSpec(rate_hz=240.0), np.random.default_rng(1)
    )
    frames = list(sample.recording.frames())
    k = 200  # the still start
    for i in range(k, k + 11):
        frames[i] = dataclasses.replace(frames[i], hand_m=(math.inf, 0.0, -0.6))
    frames[k + 11] = dataclasses.replace(frames[k + 11], hand_m=(5.0, 5.0, 5.0))
    detector = ThrowDetector()
    for frame in frames[: k + 24]:
        detector.update(frame)
    assert detector.glitches == 12  # the burst, and nothing after it
    last = detector._gate.last[0]
    assert last is not None and last[1:] == pytest.approx(frames[k + 23].hand_m)


def test_the_hand_measure_on_too_few_samples_is_nan_not_an_error() -> None:
    from throwopt.operator.handpeak import hand_motion
    from throwopt.operator.recording import Recording

    n = 3  # a cubic needs four
    t = np.arange(n) / 120.0
    rows = np.zeros((n, 3))
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    motion = hand_motion(Recording(t, rows, rows, rows + t[:, None], quats, quats))
    assert math.isnan(motion.peak_speed_mps)


def test_a_hand_that_passes_the_elbow_while_occluded_still_starts_a_throw() -> None:
    """Rule 2 (fast) and rule 3 (behind the elbow) only hold together for a moment; an
    occlusion burst over it (here 30 ms, from just before the hand passes 7 m/s to just after
    it passes the elbow) left the four rules never holding on one frame, and the throw unseen.
    Rule 3 now also holds when the hand was behind the elbow at its previous sample
    (``max_crossing_gap_s``); with that off the throw is missed, as before."""
    from throwopt.operator.recording import Recording

    operator = OperatorSpec(rate_hz=240.0, upper_arm_m=0.3, forearm_m=0.27)
    sample = synthesize_throw(ThrowSpec(peak_speed_mps=11.0), operator, np.random.default_rng(3))
    rec, truth = sample.recording, sample.truth
    assert truth is not None
    t = rec.t_s
    # the hand's speed from the noise-free samples, and where it passes the elbow
    speed = np.linalg.norm(np.gradient(rec.hand_m, t, axis=0), axis=1)
    fast = np.flatnonzero((speed > FAST_START.min_start_speed_mps) & (t < truth.t_peak_s))
    ahead = np.flatnonzero((rec.hand_m[:, 0] > rec.elbow_m[:, 0]) & (t > t[fast[0]] - 0.1))
    first_fast, crossing = int(fast[0]), int(ahead[0])
    assert 0 < crossing - first_fast, "the hand is fast before it passes the elbow"
    hidden = slice(first_fast - 1, crossing + 1)
    assert t[hidden.stop] - t[hidden.start - 1] <= DetectorConfig().max_crossing_gap_s
    arrays = [
        np.array(a)
        for a in (rec.shoulder_m, rec.elbow_m, rec.hand_m, rec.ua_quat_wxyz, rec.fa_quat_wxyz)
    ]
    for a in arrays[1:3]:
        a[hidden] = np.nan  # the hand and the elbow
    occluded = dataclasses.replace(sample, recording=Recording(t, *arrays, source="occluded"))

    starts = [e for e in _events(occluded, FAST_START) if isinstance(e, ThrowStarted)]
    assert len(starts) == 1
    assert t[hidden.stop] <= starts[0].t_rules_s < truth.t_peak_s
    assert abs(starts[0].forecast.peak_speed_mps / truth.peak_speed_mps - 1.0) < 0.15
    off = dataclasses.replace(FAST_START, max_crossing_gap_s=0.0)
    assert not [e for e in _events(occluded, off) if isinstance(e, ThrowStarted)]
    # and nothing changes where the rules held on one frame
    plain = [e for e in _events(sample, FAST_START) if isinstance(e, ThrowStarted)]
    plain_off = [e for e in _events(sample, off) if isinstance(e, ThrowStarted)]
    assert [e.t_s for e in plain] == [e.t_s for e in plain_off] and len(plain) == 1
