"""The operator profile: its JSON round trip, the version check, refused entries, and the
detector settings laid over a base configuration by field name."""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from throwopt.errors import ConfigError
from throwopt.operator.config import DetectorConfig
from throwopt.operator.profile import (
    PROFILE_VERSION,
    OperatorProfile,
    ThrowStyle,
    read_profile,
    write_profile,
)
from throwopt.operator.retarget import SEGMENT_IN_LINK


def _profile(**changes) -> OperatorProfile:
    base = OperatorProfile(
        upper_arm_m=0.31,
        forearm_m=0.27,
        ua_quat_wxyz=(0.5, -0.5, 0.5, -0.5),
        fa_quat_wxyz=(0.0, 0.7071067811865476, 0.0, 0.7071067811865476),
        forward_azimuth_deg=12.5,
        min_hand_speed_mps=6.0,
        max_hand_speed_mps=17.0,
        throw_count=5,
        style=ThrowStyle(0.12, 0.1, 8.0, 0.5, 0.0, 95.0, 2.1),
        detector={"min_start_speed_mps": 4.5, "arm_elbow_end_deg": 8.0, "chain_clocks": 0},
        sources=("a.csv", "b.csv"),
    )
    return dataclasses.replace(base, **changes)


def test_json_round_trip(tmp_path: Path) -> None:
    profile = _profile()
    path = tmp_path / "p.json"
    write_profile(path, profile)
    again = read_profile(path)
    assert again == profile
    payload = json.loads(path.read_text())
    assert payload["version"] == PROFILE_VERSION
    assert payload["format"] == "throwopt-operator-profile"


def test_detector_config_replaces_the_fitted_fields_only() -> None:
    base = DetectorConfig(max_end_speed_mps=2.5)
    config = _profile().detector_config(base)
    assert config.min_start_speed_mps == 4.5
    assert config.arm_elbow_end_deg == 8.0
    assert config.chain_clocks == 0
    assert config.forward_azimuth_deg == 12.5
    assert config.max_end_speed_mps == 2.5, "the base's other settings stay"
    assert DetectorConfig().min_start_speed_mps != 4.5, "the test must be able to fail"


def test_an_unknown_detector_field_is_skipped(caplog) -> None:
    profile = _profile(detector={"min_start_speed_mps": 4.0, "no_such_field": 1.0})
    with caplog.at_level(logging.WARNING, logger="throwopt.operator.profile"):
        config = profile.detector_config()
    assert config.min_start_speed_mps == 4.0
    assert "no_such_field" in caplog.text


def test_a_fitted_value_the_detector_refuses_raises() -> None:
    with pytest.raises(ConfigError, match="min_start_speed_mps"):
        _profile(detector={"min_start_speed_mps": -1.0}).detector_config()


def test_the_calibration_is_the_stored_orientations() -> None:
    # the segment-in-link rotation (markers on the bones) is a half turn about (1, 0, -1)
    half = math.sqrt(0.5)
    calibration = _profile(ua_quat_wxyz=(0.0, half, 0.0, -half)).calibration()
    np.testing.assert_allclose(calibration.ua_rotation, SEGMENT_IN_LINK, atol=1e-12)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda p: p.update(version=2), "profile version 2 is unknown"),
        (lambda p: p.pop("version"), "profile version None is unknown"),
        (lambda p: p.update(format="other"), "not an operator profile"),
        (lambda p: p["segments"].pop("forearm_m"), "no entry 'forearm_m'"),
        (lambda p: p["segments"].update(upper_arm_m=-0.3), "upper_arm_m=-0.3 must be > 0"),
        (lambda p: p["segments"].update(ua_quat_wxyz=[0, 0, 0, 0]), "not a quaternion"),
        (lambda p: p["hand_speed_mps"].update(min=20.0), "is below min_hand_speed_mps"),
        (lambda p: p["style"].update(duration_s="fast"), "wrong type"),
    ],
)
def test_bad_profiles_name_the_problem(tmp_path: Path, change, message: str) -> None:
    payload = _profile().to_json()
    change(payload)
    path = tmp_path / "p.json"
    path.write_text(json.dumps(payload))
    with pytest.raises(ConfigError, match=message) as info:
        read_profile(path)
    assert str(path) in str(info.value)


def test_a_non_finite_number_is_refused(tmp_path: Path) -> None:
    payload = _profile().to_json()
    payload["forward_azimuth_deg"] = math.nan
    path = tmp_path / "p.json"
    path.write_text(json.dumps(payload))  # json writes NaN
    with pytest.raises(ConfigError, match="NaN in the profile"):
        read_profile(path)
    with pytest.raises(ConfigError, match="forward_azimuth_deg=nan must be a finite"):
        _profile(forward_azimuth_deg=math.nan)


def test_a_missing_or_broken_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such profile file"):
        read_profile(tmp_path / "absent.json")
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    with pytest.raises(ConfigError, match="not JSON"):
        read_profile(broken)


def test_the_detector_forward_direction_wins_over_the_still_arms() -> None:
    # calibration writes the forward direction the practice throws were forecast best with
    profile = _profile(detector={"forward_azimuth_deg": -4.0, "min_start_speed_mps": 3.0})
    assert profile.detector_config().forward_azimuth_deg == -4.0
    assert profile.forward_azimuth_deg == 12.5, "the still arm's stays in the profile"
    assert _profile(detector={}).detector_config().forward_azimuth_deg == 12.5


def test_the_forecast_correction_is_read_back_and_applied(tmp_path: Path) -> None:
    correction = {
        "forecast_speed_scale": 1.07,
        "forecast_azimuth_offset_deg": -2.5,
        "forecast_elevation_offset_deg": 6.0,
        "forecast_correction_lead_s": 0.02,
    }
    profile = _profile(detector={"min_start_speed_mps": 4.5, **correction})
    path = tmp_path / "p.json"
    write_profile(path, profile)
    config = read_profile(path).detector_config()
    assert {k: getattr(config, k) for k in correction} == correction
    # a profile fitted without a correction: the forecasts stay as they are
    plain = _profile().detector_config()
    defaults = DetectorConfig()
    assert all(getattr(plain, k) == getattr(defaults, k) for k in correction)
    assert defaults.forecast_speed_scale == 1.0 and defaults.forecast_azimuth_offset_deg == 0.0
