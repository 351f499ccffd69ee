"""The speed mapping: both modes, both clips, the envelope table."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from throwopt.errors import ConfigError, RequestError
from throwopt.planner.reach import envelope_from_table
from throwopt.teleop.speedmap import SpeedMap, SpeedMapping


def constant(speed_mps: float):
    return lambda azimuth_deg, elevation_deg: speed_mps


def test_faithful_is_proportional_below_the_knee() -> None:
    speed_map = SpeedMap(constant(10.0), SpeedMapping(mode="faithful", ratio=0.3))
    for hand in (4.0, 10.0, 20.0):
        # ceiling 9.5, knee 7.6: 0.3 * 20 = 6 is below it
        assert speed_map.robot_speed_mps(hand, 0.0, 10.0) == pytest.approx(0.3 * hand, abs=1e-12)


def test_soft_clip_is_monotone_continuous_and_below_the_ceiling() -> None:
    mapping = SpeedMapping(mode="faithful", ratio=0.5, margin=0.9, knee=0.8)
    speed_map = SpeedMap(constant(8.0), mapping)
    ceiling = 0.9 * 8.0
    hands = np.linspace(0.0, 60.0, 6001)
    speeds = np.array([speed_map.robot_speed_mps(h, 0.0, 0.0) for h in hands])
    assert np.all(np.diff(speeds[hands > 2.0]) > 0.0), "the order of throws must be kept"
    assert speeds.max() < ceiling
    knee = 0.8 * ceiling
    eps = 1e-7
    below = speed_map.clip(knee - eps, ceiling)
    above = speed_map.clip(knee + eps, ceiling)
    assert above - below == pytest.approx(2 * eps, rel=1e-5), "slope 1 on both sides of the knee"


def test_hard_clip_and_minimum() -> None:
    speed_map = SpeedMap(constant(6.0), SpeedMapping(ratio=0.5, clip="hard", margin=1.0))
    assert speed_map.robot_speed_mps(20.0, 0.0, 0.0) == 6.0
    assert speed_map.robot_speed_mps(0.5, 0.0, 0.0) == 1.0  # min_speed_mps


def test_enhanced_spans_the_reachable_range() -> None:
    mapping = SpeedMapping(
        mode="enhanced",
        human_min_mps=5.0,
        human_max_mps=25.0,
        enhanced_min_share=0.4,
        margin=1.0,
        clip="hard",
    )
    speed_map = SpeedMap(constant(10.0), mapping)
    assert speed_map.robot_speed_mps(5.0, 0.0, 0.0) == pytest.approx(4.0, abs=1e-12)
    assert speed_map.robot_speed_mps(15.0, 0.0, 0.0) == pytest.approx(7.0, abs=1e-12)
    assert speed_map.robot_speed_mps(25.0, 0.0, 0.0) == pytest.approx(10.0, abs=1e-12)


def test_envelope_table_is_bilinear_and_clamped() -> None:
    az = np.array([-30.0, 0.0, 30.0])
    el = np.array([0.0, 40.0])
    table = np.array([[5.0, 6.0], [7.0, 9.0], [6.0, 8.0]])
    envelope = envelope_from_table(az, el, table)
    # at (15, 10): along az between rows 1 and 2 at 0.5, along el at 0.25
    expected = 0.5 * (7.0 + 0.25 * (9.0 - 7.0)) + 0.5 * (6.0 + 0.25 * (8.0 - 6.0))
    assert envelope(15.0, 10.0) == pytest.approx(expected, abs=1e-12)
    assert envelope(90.0, 80.0) == pytest.approx(8.0, abs=1e-12)
    speed_map = SpeedMap(envelope, SpeedMapping(ratio=1.0, clip="hard", margin=1.0))
    assert speed_map.robot_speed_mps(50.0, -30.0, 0.0) == pytest.approx(5.0, abs=1e-12)
    with pytest.raises(ConfigError):
        envelope_from_table(az, el, table[:2])


def test_bad_values_raise() -> None:
    with pytest.raises(ConfigError):
        SpeedMapping(mode="fast")
    with pytest.raises(ConfigError):
        SpeedMapping(human_min_mps=10.0, human_max_mps=5.0)
    speed_map = SpeedMap(constant(5.0))
    with pytest.raises(RequestError):
        speed_map.robot_speed_mps(-1.0, 0.0, 0.0)
    with pytest.raises(RequestError):
        speed_map.robot_speed_mps(float("nan"), 0.0, 0.0)
    with pytest.raises(ConfigError, match="every direction"):
        SpeedMap(constant(float("nan")))  # the uniform ceiling searches it at once
    with pytest.raises(RequestError):
        SpeedMap(constant(float("nan")), SpeedMapping(ceiling="direction")).robot_speed_mps(
            10.0, 0.0, 0.0
        )
    with pytest.raises(ConfigError):
        SpeedMapping(ceiling="lowest")


def _uneven_table():
    """Strong straight ahead (9 m/s), weak to the right (6 m/s, at one node only)."""
    az = np.array([-60.0, 0.0, 30.0, 60.0])
    el = np.array([-10.0, 20.0])
    table = np.array([[8.0, 8.5], [9.0, 9.0], [7.0, 6.0], [7.5, 7.5]])
    return envelope_from_table(az, el, table)


def test_uniform_ceiling_keeps_the_order_of_hands_aimed_anywhere() -> None:
    envelope = _uneven_table()
    rng = np.random.default_rng(4)
    hands = rng.uniform(8.0, 25.0, 200)
    directions = np.column_stack([rng.uniform(-90.0, 90.0, 200), rng.uniform(-60.0, 60.0, 200)])
    speeds = {}
    for ceiling in ("uniform", "direction"):
        speed_map = SpeedMap(envelope, SpeedMapping(ratio=0.4, ceiling=ceiling))
        speeds[ceiling] = np.array(
            [
                speed_map.robot_speed_mps(h, az, el)
                for h, (az, el) in zip(hands, directions, strict=True)
            ]
        )
        # never above what the arm reaches in the throw's own direction
        reach = np.array([envelope(az, el) for az, el in directions])
        assert np.all(speeds[ceiling] < 0.95 * reach)
    order = np.argsort(hands)
    assert np.all(np.diff(speeds["uniform"][order]) > 0.0)
    # a ceiling per direction breaks the order (the case the uniform ceiling exists for)
    assert np.any(np.diff(speeds["direction"][order]) < 0.0)
    assert SpeedMap(envelope).ceiling_mps(0.0, 0.0) == pytest.approx(0.95 * 6.0, abs=1e-12)


def test_uniform_ceiling_reads_a_table_as_the_search_of_its_directions_does() -> None:
    envelope = _uneven_table()
    fast = SpeedMap(envelope).lowest_mps  # the table's nodes
    searched = SpeedMap(lambda az, el: envelope(az, el)).lowest_mps  # a plain callable: searched
    assert fast == searched == 6.0
    assert SpeedMap(envelope, SpeedMapping(ceiling="direction")).lowest_mps is None


def test_a_profile_spreads_the_operators_range_over_the_reach() -> None:
    from throwopt.operator.profile import OperatorProfile, ThrowStyle

    profile = OperatorProfile(
        upper_arm_m=0.3,
        forearm_m=0.27,
        ua_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        fa_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        forward_azimuth_deg=0.0,
        min_hand_speed_mps=6.0,
        max_hand_speed_mps=12.0,
        throw_count=5,
        style=ThrowStyle(0.12, 0.1, 8.0, 0.5, 0.0, 95.0, 2.0),
    )
    base = SpeedMapping(mode="enhanced", enhanced_min_share=0.4, margin=1.0, clip="hard")
    speed_map = SpeedMap(constant(8.0), base.for_profile(profile))
    # slowest practice throw -> 0.4 of the reach, fastest -> all of it, linear between
    assert speed_map.robot_speed_mps(6.0, 0.0, 0.0) == pytest.approx(3.2, abs=1e-12)
    assert speed_map.robot_speed_mps(9.0, 0.0, 0.0) == pytest.approx(5.6, abs=1e-12)
    assert speed_map.robot_speed_mps(12.0, 0.0, 0.0) == pytest.approx(8.0, abs=1e-12)
    # without the profile the default range 4-20 m/s puts 12 m/s half-way
    assert SpeedMap(constant(8.0), base).robot_speed_mps(12.0, 0.0, 0.0) == pytest.approx(5.6)
    narrow = dataclasses.replace(profile, min_hand_speed_mps=10.0, max_hand_speed_mps=10.2)
    widened = base.for_profile(narrow, min_span_mps=1.0)
    assert (widened.human_min_mps, widened.human_max_mps) == pytest.approx((9.6, 10.6))
