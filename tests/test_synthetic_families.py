"""The operator families: each family's defining property measured on what the generator made
(joint lags, hand-path straightness and bow, shoulder travel, marker offsets, rates, sizes, peak
speeds), the inverse kinematics against the forward chain, and the non-throws' properties."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from throwopt.operator.synthetic import (
    ALL_NON_THROW_KINDS,
    REHEARSAL_MAX_SPEED_MPS,
    OperatorSpec,
    ThrowSpec,
    synthesize_non_throw,
    synthesize_throw,
)
from throwopt.operator.synthetic_families import (
    FAMILIES,
    draw_operator,
    family_non_throws,
    family_set,
    practice_session,
)
from throwopt.operator.synthetic_motion import arm, arm_ik, min_jerk, swivel_of

CLEAN = OperatorSpec(rate_hz=360.0)


def _t_fast(operator: OperatorSpec, spec: ThrowSpec) -> float:
    """Start of the fast phase for throws of 10 m/s and more (wind-up 0.7 s)."""
    return operator.still_s + 0.2 + 0.7 + spec.pause_s


def _peak_time(t: np.ndarray, value: np.ndarray) -> float:
    """Time [s] of the largest |d value / dt|, refined by a parabola through its neighbours."""
    rate = np.abs(np.gradient(value, t))
    k = int(np.nanargmax(rate))
    a, b, c = rate[k - 1], rate[k], rate[k + 1]
    shift = 0.5 * (a - c) / (a - 2.0 * b + c)
    return float(t[k] + shift * (t[k + 1] - t[k - 1]) / 2.0)


def _pitch_and_flexion(rec) -> tuple[np.ndarray, np.ndarray]:
    """Shoulder pitch (from the upper arm's direction, azimuth 0) and elbow flexion [rad], read
    from the marker positions."""
    upper = rec.elbow_m - rec.shoulder_m
    fore = rec.hand_m - rec.elbow_m
    u = upper / np.linalg.norm(upper, axis=1)[:, None]
    f = fore / np.linalg.norm(fore, axis=1)[:, None]
    # u = (sin p cos r, -sin r, -cos p cos r) for pitch p and roll r
    pitch = np.unwrap(np.arctan2(u[:, 0], -u[:, 2]))
    flexion = np.arccos(np.clip(np.sum(u * f, axis=1), -1.0, 1.0))
    return pitch, flexion


@pytest.mark.parametrize(("lag_s", "ratio"), [(0.0, 1.0), (0.01, 1.0), (0.03, 0.8), (0.05, 0.6)])
def test_distal_lag_is_the_delay_between_the_joints_speed_peaks(lag_s: float, ratio: float) -> None:
    """The shoulder pitch peaks in speed at t_fast + T/2 and the elbow at t_fast + lag + ratio T/2
    (both minimum-jerk): measured from the markers, the elbow's peak follows by
    lag + (ratio - 1) T / 2."""
    spec = ThrowSpec(distal_lag_s=lag_s, distal_duration_ratio=ratio, peak_speed_mps=12.0)
    made = synthesize_throw(spec, CLEAN, np.random.default_rng(0))
    assert made.truth is not None
    duration = made.truth.duration_s
    pitch, flexion = _pitch_and_flexion(made.recording)
    t = made.recording.t_s
    t_fast = _t_fast(CLEAN, spec)
    fast = (t > t_fast - 0.01) & (t < t_fast + max(duration, lag_s + ratio * duration) + 0.01)
    t_pitch = _peak_time(t[fast], pitch[fast])
    t_elbow = _peak_time(t[fast], flexion[fast])
    assert t_pitch == pytest.approx(t_fast + duration / 2.0, abs=1.5e-3)
    measured = t_elbow - t_pitch
    expected = lag_s + (ratio - 1.0) * duration / 2.0
    assert measured == pytest.approx(expected, abs=2e-3), (measured, expected)
    assert made.truth.peak_speed_mps == pytest.approx(12.0, rel=0.01)


def test_inverse_kinematics_puts_the_hand_and_elbow_where_asked() -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform([0.5, -0.3, -0.6, 0.3], [2.8, 0.6, 0.8, 2.4], (300, 4))
    elbow, hand, _, _ = arm(q, 0.31, 0.26, 0.0)
    swivel = swivel_of(elbow, hand)
    solved = arm_ik(hand, swivel, 0.31, 0.26)
    elbow2, hand2, _, _ = arm(solved, 0.31, 0.26, 0.0)
    np.testing.assert_allclose(hand2, hand, atol=1e-12)
    np.testing.assert_allclose(elbow2, elbow, atol=1e-12)
    np.testing.assert_allclose(solved, q, atol=1e-9)  # one solution with roll in +-90 deg
    with pytest.raises(ValueError, match="out of reach"):
        arm_ik(np.array([[0.6, 0.0, 0.0]]), np.zeros(1), 0.31, 0.26)


def _fast_hand(made, spec: ThrowSpec) -> tuple[np.ndarray, np.ndarray]:
    assert made.truth is not None
    t = made.recording.t_s
    t_fast = _t_fast(made.operator, spec)
    inside = (t >= t_fast) & (t <= t_fast + made.truth.duration_s)
    return t[inside] - t_fast, made.recording.hand_m[inside]


def test_a_straight_line_path_is_straight_and_minimum_jerk() -> None:
    spec = ThrowSpec(hand_path="line", azimuth_deg=20.0, peak_speed_mps=15.0)
    made = synthesize_throw(spec, CLEAN, np.random.default_rng(1))
    assert made.truth is not None
    t, hand = _fast_hand(made, spec)
    start, chord = hand[0], hand[-1] - hand[0]
    length = float(np.linalg.norm(chord))
    along = (hand - start) @ (chord / length)
    off_line = np.linalg.norm(hand - start - along[:, None] * chord / length, axis=1)
    assert off_line.max() < 1e-9
    # the progress along the line is the minimum-jerk profile of the fast phase
    duration = made.truth.duration_s
    np.testing.assert_allclose(along / length, min_jerk(t / duration), atol=2e-3)
    # its peak: 1.875 * length / T, exactly the requested speed
    assert 1.875 * length / duration == pytest.approx(15.0, rel=5e-3)
    assert made.truth.peak_speed_mps == pytest.approx(15.0, rel=1e-3)
    # a joint path is not a line: the default throw bows by centimetres
    joint = synthesize_throw(ThrowSpec(peak_speed_mps=15.0), CLEAN, np.random.default_rng(1))
    _, curved = _fast_hand(joint, ThrowSpec())
    chord = curved[-1] - curved[0]
    rel = curved - curved[0]
    deviation = np.linalg.norm(np.cross(rel, chord / np.linalg.norm(chord)), axis=1)
    assert deviation.max() > 0.05


@pytest.mark.parametrize("angle_deg", [0.0, 90.0, -45.0])
def test_a_bowed_path_leaves_the_chord_by_the_bow_in_its_direction(angle_deg: float) -> None:
    bow = 0.1
    spec = ThrowSpec(hand_path="line", path_bow_m=bow, path_bow_angle_deg=angle_deg)
    made = synthesize_throw(spec, CLEAN, np.random.default_rng(2))
    _, hand = _fast_hand(made, spec)
    chord = hand[-1] - hand[0]
    along = chord / np.linalg.norm(chord)
    rel = hand - hand[0]
    offset = rel - (rel @ along)[:, None] * along
    k = int(np.argmax(np.linalg.norm(offset, axis=1)))
    assert np.linalg.norm(offset[k]) == pytest.approx(bow, rel=2e-3)
    up = np.array([0.0, 0.0, 1.0]) - along[2] * along
    up /= np.linalg.norm(up)
    left = np.cross(up, along)  # +y-ish for a throw towards +x
    assert left[1] > 0.9
    direction = offset[k] / np.linalg.norm(offset[k])
    angle = math.degrees(math.atan2(direction @ left, direction @ up))
    assert angle == pytest.approx(angle_deg, abs=1.0)


def test_the_trunk_carries_the_shoulder_along_the_throw() -> None:
    spec = ThrowSpec(shoulder_travel_m=0.25, azimuth_deg=-25.0, peak_speed_mps=13.0)
    made = synthesize_throw(spec, CLEAN, np.random.default_rng(3))
    assert made.truth is not None
    shoulder = made.recording.shoulder_m
    travel = shoulder[-1] - shoulder[0]
    assert np.linalg.norm(travel) == pytest.approx(0.25, abs=1e-9)
    assert math.degrees(math.atan2(travel[1], travel[0])) == pytest.approx(-25.0, abs=1e-6)
    assert abs(travel[2]) < 1e-12
    t = made.recording.t_s
    t_fast = _t_fast(CLEAN, spec)
    moving = np.linalg.norm(np.diff(shoulder, axis=0), axis=1) > 1e-9
    assert t[1:][moving].min() >= t_fast - 0.25 - 1e-9  # the carry starts at most 0.25 s early
    # the truth is the hand in the world: it includes the shoulder's speed
    assert made.truth.peak_speed_mps == pytest.approx(13.0, rel=2e-3)
    rel = made.recording.hand_m - shoulder
    rel_peak = np.max(np.linalg.norm(np.gradient(rel, t, axis=0), axis=1))
    world_peak = np.max(np.linalg.norm(np.gradient(made.recording.hand_m, t, axis=0), axis=1))
    assert world_peak == pytest.approx(made.truth.peak_speed_mps, rel=0.01)
    assert rel_peak < 0.97 * made.truth.peak_speed_mps


@pytest.mark.parametrize("elbow_deg", [8.6, 20.0, 35.0])
def test_the_elbow_ends_its_extension_at_the_release_flexion(elbow_deg: float) -> None:
    spec = ThrowSpec(release_elbow_rad=math.radians(elbow_deg), peak_speed_mps=12.0)
    made = synthesize_throw(spec, CLEAN, np.random.default_rng(4))
    assert made.truth is not None
    rec = made.recording
    upper = rec.elbow_m - rec.shoulder_m
    fore = rec.hand_m - rec.elbow_m
    cos = np.sum(upper * fore, axis=1) / (
        np.linalg.norm(upper, axis=1) * np.linalg.norm(fore, axis=1)
    )
    flexion = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    t_end = _t_fast(CLEAN, spec) + made.truth.duration_s
    at_end = int(np.argmin(np.abs(rec.t_s - t_end)))
    # the end of the fast phase is the extension's end: the flexion asked for, its least
    assert flexion[at_end] == pytest.approx(elbow_deg, abs=0.05)
    fast = (rec.t_s >= _t_fast(CLEAN, spec)) & (rec.t_s <= t_end)
    assert flexion[fast].min() == pytest.approx(elbow_deg, abs=0.05)


def test_marker_clusters_off_the_bone_are_a_constant_offset() -> None:
    offset_deg = (2.0, -3.0, 4.0)
    shifted = dataclasses.replace(
        CLEAN,
        ua_cluster_offset_deg=offset_deg,
        fa_cluster_offset_deg=(0.0, 5.0, 0.0),
        elbow_marker_offset_m=(0.0, 0.015, 0.0),
        hand_marker_offset_m=(0.01, 0.0, -0.01),
    )
    spec = ThrowSpec(azimuth_deg=10.0)
    true = synthesize_throw(spec, CLEAN, np.random.default_rng(4))
    seen = synthesize_throw(spec, shifted, np.random.default_rng(4))
    assert seen.truth == true.truth  # the truth is what the hand did, not the marker
    a, b = true.recording, seen.recording
    for q_true, q_seen, expected in (
        (a.ua_quat_wxyz, b.ua_quat_wxyz, np.radians(offset_deg)),
        (a.fa_quat_wxyz, b.fa_quat_wxyz, np.radians([0.0, 5.0, 0.0])),
    ):
        r_true = Rotation.from_quat(q_true[:, [1, 2, 3, 0]])
        r_seen = Rotation.from_quat(q_seen[:, [1, 2, 3, 0]])
        local = (r_true.inv() * r_seen).as_rotvec()  # in the segment's own frame
        np.testing.assert_allclose(local, np.repeat(expected[None, :], len(local), 0), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(b.elbow_m - a.elbow_m, axis=1), 0.015, atol=1e-12)
    np.testing.assert_allclose(
        np.linalg.norm(b.hand_m - a.hand_m, axis=1), math.hypot(0.01, 0.01), atol=1e-12
    )
    np.testing.assert_array_equal(b.shoulder_m, a.shoulder_m)


@pytest.mark.parametrize("speed_mps", [3.0, 5.0, 18.0])
def test_slow_and_fast_throws_reach_the_requested_peak_in_the_fast_phase(speed_mps: float) -> None:
    for path in ("joint", "line"):
        spec = ThrowSpec(peak_speed_mps=speed_mps, hand_path=path, excursion=0.8)
        made = synthesize_throw(spec, CLEAN, np.random.default_rng(5))
        assert made.truth is not None
        assert made.truth.peak_speed_mps == pytest.approx(speed_mps, rel=5e-3), path
        # the wind-up and follow-through stay slower: the peak is inside the fast phase
        start, end = made.truth.fast_phase_s
        assert made.truth.t_onset_s < start < made.truth.t_peak_s < end
        speed = np.linalg.norm(
            np.gradient(made.recording.hand_m, made.recording.t_s, axis=0), axis=1
        )
        outside = (made.recording.t_s < made.truth.t_onset_s) | (made.recording.t_s > end + 0.3)
        assert speed[outside].max() < 0.6 * speed_mps, path


def test_families_draw_their_parameter_sizes_rates_and_speeds() -> None:
    seen_rates: set[float] = set()
    for family in FAMILIES:
        made = family_set(family, 9100, n_operators=4, n_throws_each=2)
        assert len(made) == 4
        for person, throws in made:
            op, style = person.operator, person.style
            assert 0.24 <= op.upper_arm_m <= 0.36 and 0.22 <= op.forearm_m <= 0.32
            seen_rates.add(op.rate_hz)
            low, high = person.speed_range_mps
            assert 3.0 <= low < high <= 18.0
            if family == "distal_lag":
                assert 0.01 <= style.distal_lag_s <= 0.05
            if family in ("straight_line", "curved_path"):
                assert style.hand_path == "line"
            if family == "curved_path":
                assert 0.05 <= style.path_bow_m <= 0.15
            if family == "trunk_carry":
                assert 0.1 <= style.shoulder_travel_m <= 0.3
            if family == "marker_offset":
                angle = np.linalg.norm(op.ua_cluster_offset_deg)
                assert 2.0 <= angle <= 6.0
            if family == "slow_fast":
                assert person.speed_range_mps in ((3.0, 5.0), (14.0, 18.0))
            if family == "bent_elbow":
                assert 10.0 <= math.degrees(style.release_elbow_rad) <= 35.0
            else:
                assert style.release_elbow_rad == ThrowSpec().release_elbow_rad
            for throw in throws:
                assert throw.truth is not None and throw.throw is not None
                if family != "bent_elbow":  # only that family varies it
                    assert throw.throw.release_elbow_rad == ThrowSpec().release_elbow_rad
                requested = throw.throw.peak_speed_mps
                assert low <= requested <= high
                assert throw.truth.peak_speed_mps == pytest.approx(requested, rel=0.03)
                dt = np.median(np.diff(throw.recording.t_s))
                assert dt == pytest.approx(1.0 / op.rate_hz, rel=0.05)
    assert seen_rates == {120.0, 240.0, 360.0}
    # seeded: the same seed gives the same operators, another seed others
    again = family_set("mixed", 9100, n_operators=2, n_throws_each=1)
    assert [p for p, _ in again] == [p for p, _ in family_set("mixed", 9100, n_operators=2)][:2]
    other = family_set("mixed", 9101, n_operators=2, n_throws_each=1)
    assert [p for p, _ in other] != [p for p, _ in again]
    with pytest.raises(ValueError, match="unknown operator family"):
        draw_operator("juggler", np.random.default_rng(0))


def test_a_hanging_arm_measures_the_operator_and_a_practice_session_starts_still() -> None:
    person = draw_operator("one_clock", np.random.default_rng(6))
    clean = dataclasses.replace(
        person, operator=dataclasses.replace(person.operator, noise_m=0.0, dropout_probability=0.0)
    )
    session = practice_session(clean, np.random.default_rng(7), n_throws=5)
    assert len(session) == 5
    first = session[0].recording
    still = first.between(0.0, 1.0)
    arm_length = np.linalg.norm(still.hand_m - still.shoulder_m, axis=1)
    np.testing.assert_allclose(
        arm_length, person.operator.upper_arm_m + person.operator.forearm_m, atol=1e-9
    )
    assert [s.operator.still_s for s in session] == [1.0, 0.3, 0.3, 0.3, 0.3]
    for later in session[1:]:
        hand = later.recording.hand_m
        assert float(np.ptp(later.recording.between(0.0, 0.3).hand_m, axis=0).max()) < 1e-9
        assert np.ptp(hand[:, 0]) > 0.3  # and then throws


def _clean_speed(rec) -> np.ndarray:
    return np.linalg.norm(np.gradient(rec.hand_m, rec.t_s, axis=0), axis=1)


def test_the_non_throws_do_what_their_names_say() -> None:
    rng = np.random.default_rng(8)
    made = {kind: synthesize_non_throw(kind, CLEAN, rng) for kind in ALL_NON_THROW_KINDS}
    for kind, sample in made.items():
        assert sample.truth is None and sample.kind == kind
    rehearsal = made["rehearsal"]
    assert rehearsal.throw is not None
    assert _clean_speed(rehearsal.recording).max() < REHEARSAL_MAX_SPEED_MPS
    # the rehearsal is the throwing motion: the hand goes behind and above the shoulder
    assert rehearsal.recording.hand_m[:, 2].max() > 0.2
    wave = made["fast_wave"].recording
    raised = wave.hand_m[:, 2] > 0.3
    assert _clean_speed(wave)[raised].max() > 3.0  # faster than a gentle toss, hand raised
    shelf = made["shelf_reach"].recording
    top = int(np.argmax(shelf.hand_m[:, 2]))
    assert shelf.hand_m[top, 2] > 0.35 and shelf.hand_m[top, 0] > 0.35
    scratch = made["head_scratch"].recording
    t1 = CLEAN.still_s + 0.2
    during = (scratch.t_s > t1 + 1.7) & (scratch.t_s < t1 + 3.2)
    hand, elbow = scratch.hand_m[during], scratch.elbow_m[during]
    assert np.all(hand[:, 2] > 0.2) and np.all(hand[:, 0] < elbow[:, 0] - 0.15)
    assert np.all(hand[:, 0] < 0.0)  # behind the shoulder
    assert np.ptp(hand, axis=0).max() > 0.01  # scratching, not still
    with pytest.raises(ValueError, match="unknown non-throw"):
        synthesize_non_throw("juggle", CLEAN, rng)


def test_family_non_throws_are_seeded_and_cover_every_kind() -> None:
    made = family_non_throws(9200, n_each=1)
    assert [s.kind for s in made] == list(ALL_NON_THROW_KINDS)
    again = family_non_throws(9200, n_each=1)
    for a, b in zip(made, again, strict=True):
        np.testing.assert_array_equal(a.recording.hand_m, b.recording.hand_m)


def test_bad_throw_specs_name_the_field() -> None:
    rng = np.random.default_rng(0)
    for bad, field in (
        (ThrowSpec(hand_path="spiral"), "hand_path"),
        (ThrowSpec(path_bow_m=0.1), "path_bow_m"),
        (ThrowSpec(hand_path="line", distal_lag_s=0.02), "distal_lag_s"),
        (ThrowSpec(shoulder_travel_m=-0.1), "shoulder_travel_m"),
        (ThrowSpec(peak_speed_mps=0.0), "peak_speed_mps"),
        (ThrowSpec(excursion=0.0), "excursion"),
        (ThrowSpec(release_elbow_rad=-0.1), "release_elbow_rad"),
    ):
        with pytest.raises(ValueError, match=field):
            synthesize_throw(bad, CLEAN, rng)
