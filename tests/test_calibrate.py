"""Calibration on synthetic operators: the generator's truth recovered (segment lengths,
forward direction, throw durations), the fitted detector finds the same operator's next throws,
and each bad input of ``throwopt calibrate`` is one line with exit status 2."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from throwopt.cli import main
from throwopt.cli.detect import detect_throws
from throwopt.errors import RecordingError
from throwopt.operator.calibrate import CalibrationSettings, fit, still_duration_s
from throwopt.operator.config import DetectorConfig
from throwopt.operator.profile import read_profile
from throwopt.operator.recording import Recording, write_recording
from throwopt.operator.synthetic import (
    OperatorSpec,
    SyntheticRecording,
    ThrowSpec,
    synthesize_throw,
)

FACING_DEG = 23.0
OPERATOR = OperatorSpec(
    upper_arm_m=0.33,
    forearm_m=0.255,
    rate_hz=240.0,
    noise_m=0.001,
    noise_deg=0.5,
    dropout_probability=0.02,
    jitter_s=0.0005,
)
#: Practice throws: peak hand speed [m/s], azimuth from the operator's forward [deg].
PRACTICE = ((14.0, 0.0), (11.5, -6.0), (17.0, 4.0), (12.5, 8.0), (15.5, -3.0))


def _throw(
    rng: np.random.Generator, speed_mps: float, turn_deg: float, *, still: bool
) -> SyntheticRecording:
    spec = ThrowSpec(
        azimuth_deg=FACING_DEG + turn_deg,
        peak_speed_mps=speed_mps,
        release_pitch_rad=float(rng.uniform(1.0, 1.5)),
        cocked_yaw_rad=float(rng.uniform(0.1, 0.5)),
        pause_s=float(rng.uniform(0.0, 0.1)),
    )
    operator = OPERATOR if still else dataclasses.replace(OPERATOR, still_s=0.0)
    return synthesize_throw(spec, operator, rng)


@pytest.fixture(scope="module")
def practice() -> list[SyntheticRecording]:
    rng = np.random.default_rng(61)
    # the still arm at the start of the first recording only
    return [_throw(rng, s, a, still=i == 0) for i, (s, a) in enumerate(PRACTICE)]


@pytest.fixture(scope="module")
def practice_files(practice: list[SyntheticRecording], tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("practice")
    paths = []
    for i, item in enumerate(practice):
        path = folder / f"throw_{i}.csv"
        write_recording(path, item.recording)
        paths.append(path)
    return paths


def test_calibration_recovers_the_operators_truth(practice: list[SyntheticRecording]) -> None:
    result = fit([item.recording for item in practice])
    profile = result.profile
    assert profile.upper_arm_m == pytest.approx(OPERATOR.upper_arm_m, abs=0.002)
    assert profile.forearm_m == pytest.approx(OPERATOR.forearm_m, abs=0.002)
    # the still arm hangs in the first recording's frame, turned by its throw's azimuth
    assert profile.forward_azimuth_deg == pytest.approx(FACING_DEG + PRACTICE[0][1], abs=0.5)
    assert profile.throw_count == len(PRACTICE)
    assert 0.9 < result.still_s < 1.3, "the generator's still arm lasts 1 s, the wind-up eases in"
    truths = sorted(item.truth.peak_speed_mps for item in practice if item.truth)
    assert profile.min_hand_speed_mps == pytest.approx(truths[0], rel=0.04)
    assert profile.max_hand_speed_mps == pytest.approx(truths[-1], rel=0.04)
    durations = {round(t.peak_speed_mps, 6): t.duration_s for t in result.throws}
    for item in practice:
        assert item.truth is not None
        nearest = min(durations, key=lambda s: abs(s - item.truth.peak_speed_mps))
        assert durations[nearest] == pytest.approx(item.truth.duration_s, rel=0.06)
    # the generator's elbow ends its extension at 0.15 rad (8.6 deg), all joints on one clock
    assert profile.style.elbow_end_deg == pytest.approx(math.degrees(0.15), abs=1.5)
    assert abs(profile.style.distal_lag_s) < 0.008
    assert "chain_clocks" not in profile.detector


def test_the_fitted_detector_finds_the_operators_next_throws(
    practice: list[SyntheticRecording],
) -> None:
    profile = fit([item.recording for item in practice]).profile
    config = profile.detector_config()
    # the forward direction the practice throws were forecast best with
    assert config.forward_azimuth_deg == profile.detector["forward_azimuth_deg"]
    rng = np.random.default_rng(62)
    for speed, turn in ((10.0, 2.0), (13.0, -8.0), (16.0, 5.0), (18.5, 0.0), (12.0, 9.0)):
        item = _throw(rng, speed, turn, still=False)
        throws = detect_throws(item.recording, config)
        assert len(throws) == 1, f"a {speed} m/s throw detected {len(throws)} times"
        assert item.truth is not None
        assert throws[0]["t_start_s"] < item.truth.t_peak_s, "detected before the peak"


def test_a_lagging_elbow_is_measured() -> None:
    rng = np.random.default_rng(63)
    recordings = []
    for i, (speed, turn) in enumerate(PRACTICE):
        spec = ThrowSpec(azimuth_deg=turn, peak_speed_mps=speed, distal_lag_s=0.025)
        operator = OPERATOR if i == 0 else dataclasses.replace(OPERATOR, still_s=0.0)
        recordings.append(synthesize_throw(spec, operator, rng).recording)
    # against the one clock's peak speed and time (chain_two_clock_speed_weight=0; with the
    # default blend the current model scores within the margin of the two clocks here)
    result = fit(recordings, base=DetectorConfig(chain_two_clock_speed_weight=0.0))
    assert result.profile.style.distal_lag_s == pytest.approx(0.025, abs=0.008)
    # the clocks are the forecast model's step, not the selection's; a lagging elbow is
    # forecast on two clocks (held out and corrected, better than the one clock's speed)
    assert all("clock" not in name for name, _, _, _ in result.selection)
    assert result.model is not None
    assert result.profile.detector["chain_clocks"] == 2
    scores = {name: score for name, score, _, _ in result.model.trials}
    assert scores["two clocks"] <= scores["current"] - CalibrationSettings().model_margin


def test_the_still_arm_ends_where_the_hand_leaves_it() -> None:
    t = np.arange(0.0, 2.0, 0.01)
    hand = np.zeros((len(t), 3))
    hand[:, 2] = -0.55
    hand[t >= 0.8, 0] = 0.5 * (t[t >= 0.8] - 0.8)  # 0.5 m/s forward from 0.8 s
    nan4 = np.full((len(t), 4), np.nan)
    recording = Recording(t, np.zeros((len(t), 3)), hand * 0.5, hand, nan4, nan4)
    # within 0.02 m until 0.8 + 0.04 s
    assert still_duration_s(recording, tolerance_m=0.02) == pytest.approx(0.84, abs=0.011)


def _run(capsys, *argv: str) -> tuple[int, list[str]]:
    status = main(["calibrate", *argv])
    return status, capsys.readouterr().err.strip().splitlines()


def test_cli_writes_a_profile_and_a_report(practice_files: list[Path], tmp_path: Path, capsys):
    out, report = tmp_path / "p.json", tmp_path / "r.json"
    status = main(
        ["calibrate", *map(str, practice_files), "--out", str(out), "--json", str(report)]
    )
    assert status == 0
    profile = read_profile(out)
    assert profile.throw_count == len(PRACTICE)
    payload = json.loads(report.read_text())
    assert len(payload["throws"]) == len(PRACTICE)
    assert payload["profile"] == json.loads(out.read_text())


def test_too_few_throws(practice_files: list[Path], tmp_path: Path, capsys) -> None:
    status, err = _run(capsys, *map(str, practice_files[:3]), "--out", str(tmp_path / "p.json"))
    assert status == 2 and len(err) == 1
    assert "too few throws: 3 practice throw(s) found" in err[0] and "at least 5" in err[0]


def test_no_still_arm_at_the_start_of_the_first(practice_files: list[Path], tmp_path: Path, capsys):
    # the second recording starts with its wind-up
    order = [practice_files[1], practice_files[0], *practice_files[2:]]
    status, err = _run(capsys, *map(str, order), "--out", str(tmp_path / "p.json"))
    assert status == 2 and len(err) == 1
    assert "no still arm at the start" in err[0] and "throw_1.csv" in err[0]
    assert not (tmp_path / "p.json").exists()


def test_a_recording_of_another_person(practice_files: list[Path], tmp_path: Path, capsys):
    other = dataclasses.replace(OPERATOR, upper_arm_m=0.28, still_s=0.0)
    rng = np.random.default_rng(64)
    item = synthesize_throw(ThrowSpec(azimuth_deg=FACING_DEG), other, rng)
    path = tmp_path / "someone_else.csv"
    write_recording(path, item.recording)
    argv = [*map(str, practice_files), str(path), "--out", str(tmp_path / "p.json")]
    status, err = _run(capsys, *argv)
    assert status == 2 and len(err) == 1
    assert "someone_else.csv" in err[0] and "another person" in err[0]
    assert "upper arm 0.280 m against 0.330 m" in err[0]


def test_a_nan_time_and_a_missing_file(practice_files: list[Path], tmp_path: Path, capsys):
    lines = practice_files[0].read_text().splitlines()
    fields = lines[5].split(",")
    fields[0] = "nan"
    lines[5] = ",".join(fields)
    broken = tmp_path / "broken.csv"
    broken.write_text("\n".join(lines) + "\n")
    status, err = _run(capsys, str(broken), "--out", str(tmp_path / "p.json"))
    assert status == 2 and len(err) == 1 and "broken.csv:6" in err[0]
    status, err = _run(capsys, str(tmp_path / "absent.csv"), "--out", str(tmp_path / "p.json"))
    assert status == 2 and len(err) == 1 and "absent.csv" in err[0]


def test_an_occluded_still_arm(practice: list[SyntheticRecording]) -> None:
    first = practice[0].recording
    quats = np.array(first.ua_quat_wxyz)
    quats[first.t_s < 1.6] = np.nan  # no upper-arm orientation while the arm hangs
    blind = dataclasses.replace(first, ua_quat_wxyz=quats, source="blind.csv")
    with pytest.raises(RecordingError, match=r"no still hanging arm.*no segment orientations"):
        fit([blind, *(item.recording for item in practice[1:])])


def test_profile_on_the_other_commands(practice_files: list[Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "p.json"
    assert main(["calibrate", *map(str, practice_files), "--out", str(out)]) == 0
    capsys.readouterr()
    result = tmp_path / "d.json"
    argv = ["detect", str(practice_files[2]), "--profile", str(out), "--json", str(result)]
    assert main(argv) == 0
    assert len(json.loads(result.read_text())["throws"]) == 1
    bad = tmp_path / "v9.json"
    payload = json.loads(out.read_text())
    payload["version"] = 9
    bad.write_text(json.dumps(payload))
    for command in (["detect", str(practice_files[2])], ["simulate", "--synthetic", "1"]):
        capsys.readouterr()
        assert main([*command, "--profile", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "profile version 9 is unknown" in err[0]


def test_the_stored_quaternion_is_the_still_rotation(practice: list[SyntheticRecording]) -> None:
    from scipy.spatial.transform import Rotation

    from throwopt.operator.retarget import Calibration

    result = fit([item.recording for item in practice])
    still = Calibration.from_still(
        practice[0].recording, duration_s=result.still_s, max_motion_m=0.04
    )
    stored = result.profile.calibration()
    for mine, reference in (
        (stored.ua_rotation, still.ua_rotation),
        (stored.fa_rotation, still.fa_rotation),
    ):
        angle = Rotation.from_matrix(mine.T @ reference).magnitude()
        assert angle < 1e-9, f"stored calibration off by {angle} rad"
