"""The synthetic operator: consistent kinematics, truth matching the samples, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from throwopt.operator.handpeak import hand_motion
from throwopt.operator.retarget import quat_to_matrix
from throwopt.operator.synthetic import (
    NON_THROW_KINDS,
    OperatorSpec,
    ThrowSpec,
    random_operator,
    random_throw,
    synthesize_non_throw,
    synthesize_throw,
    synthetic_set,
)


def test_positions_and_quaternions_are_consistent() -> None:
    operator = OperatorSpec(upper_arm_m=0.31, forearm_m=0.26, rate_hz=240.0)
    sample = synthesize_throw(ThrowSpec(azimuth_deg=20.0), operator, np.random.default_rng(1))
    rec = sample.recording
    for i in range(0, len(rec), 37):
        ua = quat_to_matrix(rec.ua_quat_wxyz[i])
        fa = quat_to_matrix(rec.fa_quat_wxyz[i])
        upper = rec.elbow_m[i] - rec.shoulder_m[i]
        fore = rec.hand_m[i] - rec.elbow_m[i]
        np.testing.assert_allclose(ua[:, 0] * 0.31, upper, atol=1e-9)
        np.testing.assert_allclose(fa[:, 0] * 0.26, fore, atol=1e-9)
        # the hinge axis is shared by both segments
        np.testing.assert_allclose(ua[:, 1], fa[:, 1], atol=1e-9)


def test_segment_quaternions_are_the_rotations_with_a_continuous_sign() -> None:
    # the generator's batch conversion against quat_to_matrix row by row (noise off)
    from throwopt.operator.synthetic import _arm, _quats

    rng = np.random.default_rng(4)
    q = rng.uniform([-1.0, -0.6, -1.4, 0.05], [3.2, 1.2, 2.0, 2.6], (500, 4))
    _, _, upper, fore = _arm(q, OperatorSpec(), 0.4)
    for rotations in (upper, fore):
        quats = _quats(rotations)
        assert quats[0, 0] >= 0.0
        assert np.all(np.sum(quats[1:] * quats[:-1], axis=1) >= 0.0)
        np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-15)
        for rotation, quat in zip(rotations, quats, strict=True):
            np.testing.assert_allclose(quat_to_matrix(quat), rotation, atol=1e-14)


def test_still_start_and_truth_matches_the_recorded_hand() -> None:
    sample = synthesize_throw(
        ThrowSpec(azimuth_deg=-15.0, peak_speed_mps=16.0, cocked_yaw_rad=0.0),
        OperatorSpec(rate_hz=360.0),
        np.random.default_rng(2),
    )
    rec, truth = sample.recording, sample.truth
    assert truth is not None
    still = rec.between(0.0, 1.0).hand_m
    assert float(np.ptp(still, axis=0).max()) < 1e-12
    np.testing.assert_allclose(still[0], [0.0, 0.0, -0.57], atol=1e-9)  # hanging
    assert truth.peak_speed_mps == pytest.approx(16.0, rel=0.02)
    seen = hand_motion(rec, truth.t_peak_s - 0.2, truth.t_peak_s + 0.2, half_window_s=0.004)
    assert seen.peak_speed_mps == pytest.approx(truth.peak_speed_mps, rel=0.03)
    assert seen.azimuth_deg == pytest.approx(truth.azimuth_deg, abs=1.0)
    assert seen.elevation_deg == pytest.approx(truth.elevation_deg, abs=1.5)
    assert abs(truth.azimuth_deg - (-15.0)) < 2.0  # no sideways curve without yaw


@pytest.mark.slow
def test_the_hand_speed_measure_is_close_to_the_noise_free_truth() -> None:
    """``hand_motion``'s peak speed (the experiment's yardstick for the operators' speeds) on
    operators no one tuned on, at 120-360 Hz with noise and jitter, against the generator's truth
    read from the noise-free path: the centred cubic over +-25 ms, and the +-12.5 ms quadratic it
    replaced (biased by the sampling: its peak falls between samples)."""
    cubic, quadratic = [], []
    for seed in (4101, 4102, 4103, 4104):
        rng = np.random.default_rng(seed)
        for _ in range(8):
            made = synthesize_throw(random_throw(rng), random_operator(rng), rng)
            assert made.truth is not None
            truth = made.truth.peak_speed_mps
            cubic.append(hand_motion(made.recording).peak_speed_mps / truth - 1.0)
            old = hand_motion(made.recording, half_window_s=0.0125, degree=2)
            quadratic.append(old.peak_speed_mps / truth - 1.0)
    cubic_error, quadratic_error = 100 * np.array(cubic), 100 * np.array(quadratic)
    print(
        f"peak speed vs truth: cubic {cubic_error.mean():+.2f} +- {cubic_error.std():.2f} %, "
        f"quadratic {quadratic_error.mean():+.2f} +- {quadratic_error.std():.2f} %"
    )
    assert abs(cubic_error.mean()) < 2.5 and cubic_error.std() < 2.0
    # the worst is a 30 ms occlusion over the peak (-8.9 %; the quadratic -10.4 %)
    assert np.max(np.abs(cubic_error)) <= np.max(np.abs(quadratic_error)) < 12.0
    assert abs(quadratic_error.mean()) > abs(cubic_error.mean()) + 1.0


def test_degradations_and_seeds() -> None:
    operator = OperatorSpec(
        rate_hz=120.0, noise_m=0.002, dropout_probability=0.05, jitter_s=0.001, burst_s=0.03
    )
    a = synthesize_throw(ThrowSpec(), operator, np.random.default_rng(7)).recording
    b = synthesize_throw(ThrowSpec(), operator, np.random.default_rng(7)).recording
    np.testing.assert_array_equal(a.t_s, b.t_s)
    assert np.isnan(a.hand_m[:, 0]).mean() > 0.02
    assert np.all(np.diff(a.t_s) > 0.0) and np.std(np.diff(a.t_s)) > 1e-4
    kinds = {s.kind for s in synthetic_set(3, n_throws=2, n_non_throws_each=1)}
    assert kinds == {"throw", *NON_THROW_KINDS}
    with pytest.raises(ValueError, match="unknown non-throw"):
        synthesize_non_throw("juggle", operator, np.random.default_rng(0))


def test_distal_lag_delays_the_elbow_and_yaw_only() -> None:
    # with distal_lag_s the elbow flexion (read from the markers) stays at the cocked 1.9 rad
    # until the shoulder's fast phase is distal_lag_s old, while the upper arm already swings;
    # without it both start together
    import math

    from throwopt.operator.synthetic import OperatorSpec, ThrowSpec, synthesize_throw

    operator = OperatorSpec(rate_hz=360.0)
    t_fast = operator.still_s + 0.2 + 0.7 + 0.05
    for lag_s in (0.0, 0.02):
        spec = ThrowSpec(distal_lag_s=lag_s, distal_duration_ratio=0.8)
        rec = synthesize_throw(spec, operator, np.random.default_rng(0)).recording
        upper = rec.elbow_m - rec.shoulder_m
        fore = rec.hand_m - rec.elbow_m
        cos_flex = np.sum(upper * fore, axis=1) / (
            np.linalg.norm(upper, axis=1) * np.linalg.norm(fore, axis=1)
        )
        flexion = np.arccos(np.clip(cos_flex, -1.0, 1.0))
        u = upper / np.linalg.norm(upper, axis=1)[:, None]
        cocked = int(np.argmin(np.abs(rec.t_s - (t_fast - 0.01))))
        before = (rec.t_s > t_fast + 0.002) & (rec.t_s < t_fast + lag_s - 0.001)
        after = (rec.t_s > t_fast + lag_s + 0.01) & (rec.t_s < t_fast + lag_s + 0.02)
        swing = np.degrees(np.arccos(np.clip(u @ u[cocked], -1.0, 1.0)))
        if lag_s > 0.0:
            np.testing.assert_allclose(flexion[before], 1.9, atol=1e-9)
            assert swing[before].max() > 0.5  # the upper arm moved meanwhile (deg)
        assert np.all(flexion[after] < 1.9 - 1e-3)
    with pytest.raises(ValueError, match="distal_lag_s"):
        synthesize_throw(ThrowSpec(distal_lag_s=-0.01), operator, np.random.default_rng(0))
    assert math.isclose(ThrowSpec().distal_duration_ratio, 1.0)
