"""``throwopt detect``: the exact JSON keys, on a synthetic recording and on real pitches."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from throwopt.cli import main
from throwopt.operator.recording import write_recording
from throwopt.operator.synthetic import OperatorSpec, ThrowSpec, synthesize_throw
from throwopt.robot.config import REPO_ROOT

MOCAP = REPO_ROOT.parent / "shared" / "data" / "mocap" / "csv_throwaligned"


def test_detect_writes_the_contract(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sample = synthesize_throw(ThrowSpec(azimuth_deg=10.0), OperatorSpec(), np.random.default_rng(3))
    csv = tmp_path / "throw.csv"
    write_recording(csv, sample.recording)
    out = tmp_path / "out.json"
    assert main(["detect", str(csv), "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert list(payload) == ["throws"] and len(payload["throws"]) == 1
    throw = payload["throws"][0]
    assert {"t_start_s", "t_end_s", "forecast", "actual"} <= set(throw)
    assert set(throw["forecast"]) == {"t_s", "peak_speed_mps", "azimuth_deg", "elevation_deg"}
    assert set(throw["actual"]) == {"peak_speed_mps", "t_peak_s", "azimuth_deg", "elevation_deg"}
    truth = sample.truth
    assert truth is not None
    assert throw["actual"]["peak_speed_mps"] == pytest.approx(truth.peak_speed_mps, rel=0.05)
    assert throw["actual"]["azimuth_deg"] == pytest.approx(truth.azimuth_deg, abs=2.0)
    assert throw["t_start_s"] < throw["actual"]["t_peak_s"] < throw["t_end_s"]
    assert "1 throw(s)" in capsys.readouterr().out


def test_a_corrupt_recording_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,a,b\n1,2,3\n")
    assert main(["detect", str(bad)]) == 2
    assert "bad.csv:1" in capsys.readouterr().err


@pytest.mark.skipif(
    not MOCAP.is_dir(), reason=f"{MOCAP} absent: the real pitches are not in the project"
)
def test_real_pitches_are_each_detected_once(tmp_path: Path) -> None:
    for csv in sorted(MOCAP.glob("*.csv")):
        out = tmp_path / f"{csv.stem}.json"
        assert main(["detect", str(csv), "--json", str(out)]) == 0
        throws = json.loads(out.read_text())["throws"]
        truth = json.loads((MOCAP.parent / "csv" / f"{csv.stem}.json").read_text())
        assert len(throws) == 1, f"{csv.stem}: {len(throws)} detections"
        assert throws[0]["t_start_s"] < truth["time_of_peak_s"] - 0.03, csv.stem
        actual = throws[0]["actual"]
        assert actual["peak_speed_mps"] == pytest.approx(truth["peak_hand_speed_mps"], rel=0.12)
        assert abs(actual["azimuth_deg"]) < 5.0, csv.stem


def test_detect_reports_when_the_rules_held_and_when_it_forecast(tmp_path: Path) -> None:
    sample = synthesize_throw(
        ThrowSpec(peak_speed_mps=15.0), OperatorSpec(rate_hz=360.0), np.random.default_rng(6)
    )
    csv = tmp_path / "throw.csv"
    write_recording(csv, sample.recording)
    out = tmp_path / "out.json"
    # a low start threshold: the rules hold before the elbow extends, the forecast waits
    args = ["detect", str(csv), "--json", str(out), "--min-start-speed-mps", "3"]
    assert main(args) == 0
    throw = json.loads(out.read_text())["throws"][0]
    assert throw["t_start_s"] <= throw["forecast"]["t_s"] < throw["actual"]["t_peak_s"]
    times = [r["t_s"] for r in throw["refinements"]]
    assert times == sorted(times) and all(t > throw["forecast"]["t_s"] for t in times)
    assert throw["t_end_s"] > throw["actual"]["t_peak_s"]
    grid = tmp_path / "grid.json"
    assert main(["detect", str(csv), "--json", str(grid), "--forecast-method", "grid"]) == 0
    other = json.loads(grid.read_text())["throws"][0]
    assert set(other["forecast"]) == set(throw["forecast"])
    # the grid variant waits for no elbow, only for the first-forecast gate (the hand gaining
    # speed, its peak near): before the peak
    assert other["t_start_s"] <= other["forecast"]["t_s"] < other["actual"]["t_peak_s"]
