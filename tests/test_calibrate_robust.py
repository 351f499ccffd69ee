"""Calibration on operators of every generator family (seeds below the benchmark's 9000): each
practice session calibrates, a bad one is one line naming the problem, the batched derivative
is exact on a cubic, and a fitted setting is kept only when it forecasts the practice throws
better than the defaults."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from throwopt.benchmarks.detect_accuracy import run_detector
from throwopt.errors import RecordingError
from throwopt.operator.calibrate import fit
from throwopt.operator.calibrate_measure import local_derivative
from throwopt.operator.calibrate_select import ThrowTarget, select_settings, throw_score
from throwopt.operator.config import DetectorConfig
from throwopt.operator.synthetic import OperatorSpec, ThrowSpec, synthesize_throw
from throwopt.operator.synthetic_families import (
    FAMILIES,
    draw_operator,
    operator_rng,
    practice_session,
)
from throwopt.operator.synthetic_non_throws import synthesize_non_throw
from throwopt.operator.synthetic_specs import ALL_NON_THROW_KINDS

SEED = 700  # below the benchmark's 9000


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_calibrates(family: str) -> None:
    for index in range(2):
        rng = operator_rng(family, SEED, index)
        person = draw_operator(family, rng)
        practice = practice_session(person, rng, 5)
        result = fit([item.recording for item in practice])
        profile = result.profile
        assert profile.throw_count == 5, (family, index, result.rejected)
        truths = sorted(item.truth.peak_speed_mps for item in practice if item.truth)
        # the peak meter (a cubic over +-25 ms) reads one-clock peaks 1.6 +- 1.4 % low, the
        # sharper peaks of a lagging elbow at 120 Hz up to 8 % low
        assert profile.min_hand_speed_mps == pytest.approx(truths[0], rel=0.10)
        assert profile.max_hand_speed_mps == pytest.approx(truths[-1], rel=0.10)
        for throw in result.throws:
            assert math.isfinite(throw.duration_s) and throw.duration_s > 0.0
            assert math.isfinite(throw.elbow_end_deg)
        config = profile.detector_config()
        assert config.min_start_speed_mps >= DetectorConfig().min_start_speed_mps


def test_the_120_hz_operator_that_raised_a_numpy_error() -> None:
    # 120 Hz with dropouts: a +-25 ms window can hold fewer than 5 samples
    rng = operator_rng("one_clock", 100, 1)
    person = draw_operator("one_clock", rng)
    assert person.operator.rate_hz == 120.0
    result = fit([item.recording for item in practice_session(person, rng, 5)])
    assert result.profile.throw_count == 5


def test_a_wind_up_off_the_still_arms_forward_is_left_out_and_every_throw_kept() -> None:
    # this operator's first still arm faces about -27 deg and their throws go -16..+33 deg:
    # a throw lies 60 deg off the still arm, its wind-up's swing 70-110 deg
    rng = operator_rng("one_clock", 100, 2)
    person = draw_operator("one_clock", rng)
    result = fit([item.recording for item in practice_session(person, rng, 5)])
    assert result.profile.throw_count == 5
    assert all(t.peak_speed_mps > 8.0 for t in result.throws), "the throws, not the wind-ups"


def test_a_session_without_throws_is_one_line() -> None:
    rng = operator_rng("mixed", SEED, 0)
    person = draw_operator("mixed", rng)
    practice = practice_session(person, rng, 1)
    waves = [
        synthesize_non_throw(kind, person.operator, rng, style=person.style).recording
        for kind in ("underhand_swing", "raise_arm", "slow_reach", "rehearsal")
    ]
    with pytest.raises(RecordingError, match=r"too few throws: 1 practice throw\(s\) found") as e:
        fit([practice[0].recording, *waves])
    assert "\n" not in str(e.value)


def test_an_unseen_hand_is_one_line() -> None:
    rng = operator_rng("one_clock", SEED, 0)
    person = draw_operator("one_clock", rng)
    practice = [item.recording for item in practice_session(person, rng, 5)]
    blind = dataclasses.replace(practice[1], hand_m=np.full_like(practice[1].hand_m, np.nan))
    with pytest.raises(RecordingError, match="no frame shows the shoulder, the elbow and the hand"):
        fit([practice[0], blind, *practice[2:]])


def test_the_batched_derivative_is_exact_on_a_cubic() -> None:
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.5, 1.5, 400) / 120.0)
    t = np.delete(t, np.arange(50, 400, 37))  # dropouts: some windows hold < 5 samples
    t = np.delete(t, [200, 201, 202])
    a, b, c, d = 0.3, -1.2, 2.5, 0.7
    values = np.stack([a + b * t + c * t**2 + d * t**3, np.sin(0.1 * t)], axis=1)
    got = local_derivative(t, values, 0.025)
    assert np.all(np.isfinite(got)), "narrow windows are widened, never NaN"
    assert np.allclose(got[:, 0], b + 2 * c * t + 3 * d * t**2, rtol=0, atol=1e-7)
    assert np.allclose(got[:, 1], 0.1 * np.cos(0.1 * t), rtol=0, atol=1e-7)
    one_d = local_derivative(t, values[:, 0], 0.025)
    assert one_d.shape == t.shape and np.allclose(one_d, got[:, 0])
    assert np.all(np.isnan(local_derivative(t[:4], values[:4], 0.025)))


OPERATOR = OperatorSpec(upper_arm_m=0.32, forearm_m=0.26, rate_hz=240.0, noise_m=0.001)


def _session(facing_deg: float, seed: int) -> list:
    rng = np.random.default_rng(seed)
    out = []
    for i, (speed, turn) in enumerate(((13.0, 0.0), (11.0, -5.0), (16.0, 4.0), (12.0, 7.0))):
        operator = OPERATOR if i == 0 else dataclasses.replace(OPERATOR, still_s=0.0)
        spec = ThrowSpec(azimuth_deg=facing_deg + turn, peak_speed_mps=speed)
        out.append(synthesize_throw(spec, operator, rng))
    return out


def _targets(session: list) -> list[ThrowTarget]:
    # judged against the generator's truth, not the calibration's measurements
    return [
        ThrowTarget.of(
            s.recording,
            s.truth.t_peak_s,
            s.truth.peak_speed_mps,
            s.truth.azimuth_deg,
            s.truth.duration_s,
        )
        for s in session
    ]


def test_a_harmful_setting_is_not_kept_and_a_helpful_one_is() -> None:
    targets = _targets(_session(0.0, 71))
    base = DetectorConfig()
    bad = {"arm_elbow_end_deg": 70.0, "arm_elbow_end_sigma_deg": 1.0}
    assert np.mean([throw_score(t, dataclasses.replace(base, **bad)) for t in targets]) > (
        np.mean([throw_score(t, base) for t in targets]) + 0.1
    ), "the test must be able to fail: the bad prior does hurt"
    selection = select_settings(targets, base, [], [("bad elbow", bad, 0.1)])
    assert "arm_elbow_end_deg" not in selection.settings
    assert selection.score == selection.default_score
    # defaults with a wrong prior: the right one is kept
    wrong = dataclasses.replace(base, **bad)
    fix = {"arm_elbow_end_deg": 20.0, "arm_elbow_end_sigma_deg": 15.0}
    selection = select_settings(targets, wrong, [], [("elbow", fix, 0.1)])
    assert selection.settings == fix and selection.score < selection.default_score - 0.1


def test_an_operator_facing_sideways_gets_their_forward_direction() -> None:
    # the mocap frame's x axis points 90 deg off the operator's forward
    session = _session(90.0, 72)
    # the calibration needs 5 throws: a fifth
    rng = np.random.default_rng(73)
    extra = synthesize_throw(
        ThrowSpec(azimuth_deg=88.0, peak_speed_mps=14.0),
        dataclasses.replace(OPERATOR, still_s=0.0),
        rng,
    )
    result = fit([s.recording for s in [*session, extra]])
    config = result.profile.detector_config()
    assert abs(config.forward_azimuth_deg - 90.0) < 15.0, result.selection
    for item in [*session, extra]:
        found = run_detector(item.recording, config)
        assert len(found) == 1 and found[0].start.t_s < item.truth.t_peak_s


def test_the_calibrated_detector_fires_on_no_more_motions_than_the_defaults() -> None:
    base = DetectorConfig()
    for index in range(2):
        rng = operator_rng("mixed", SEED, index)
        person = draw_operator("mixed", rng)
        own = fit([i.recording for i in practice_session(person, rng, 5)]).profile
        config = own.detector_config()
        # the start thresholds are never lowered below the defaults
        assert config.min_start_speed_mps >= base.min_start_speed_mps
        assert config.min_hand_height_m >= base.min_hand_height_m
        for kind in ALL_NON_THROW_KINDS:
            sample = synthesize_non_throw(kind, person.operator, rng, style=person.style)
            mine = run_detector(sample.recording, config)
            assert len(mine) <= len(run_detector(sample.recording, base)), (index, kind)


def test_gentle_tosses_at_120_hz_calibrate() -> None:
    # 3-5 m/s tosses at 120 Hz: few samples per throw, the wind-up barely slower than the toss
    found = 0
    for index in range(40):
        rng = operator_rng("slow_fast", SEED, index)
        person = draw_operator("slow_fast", rng)
        if person.operator.rate_hz != 120.0 or person.speed_range_mps[1] > 6.0:
            continue
        practice = practice_session(person, rng, 5)
        result = fit([item.recording for item in practice])
        assert result.profile.throw_count == 5, result.rejected
        assert result.profile.max_hand_speed_mps < 6.0
        found += 1
        if found == 2:
            break
    assert found == 2, "the test must see two gentle 120 Hz operators"
