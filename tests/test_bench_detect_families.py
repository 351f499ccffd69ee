"""``bench detect``'s per-family table: the lead rule, the two bars, the calibrated rows (with a
calibration, refused, or absent), the seed range, and the command's bad input."""

from __future__ import annotations

import dataclasses
import math

import pytest

from throwopt.benchmarks import detect_families
from throwopt.benchmarks.detect_accuracy import Detection
from throwopt.benchmarks.detect_families import (
    evaluate_families,
    judge_family_throw,
    required_lead_s,
)
from throwopt.cli import main
from throwopt.errors import ThrowoptError
from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ThrowStarted
from throwopt.operator.forecast import Forecast
from throwopt.operator.synthetic_specs import ThrowTruth

TRUTH = ThrowTruth(
    peak_speed_mps=10.0,
    t_peak_s=2.0,
    azimuth_deg=20.0,
    elevation_deg=-30.0,
    fast_phase_s=(1.95, 2.05),
    duration_s=0.15,
    t_onset_s=1.9,
)


def _found(t_s: float, speed_mps: float, azimuth_deg: float, times: int = 1) -> list[Detection]:
    forecast = Forecast(t_s, speed_mps, 2.0, azimuth_deg, -30.0, method="chain_min_jerk")
    baseline = dataclasses.replace(forecast, method="constant_acceleration")
    return [Detection(ThrowStarted(t_s, forecast, baseline), []) for _ in range(times)]


def test_the_required_lead_is_30_ms_or_half_the_onset_to_peak_time() -> None:
    assert required_lead_s(TRUTH) == pytest.approx(0.03)
    short = dataclasses.replace(TRUTH, t_onset_s=1.96)  # 40 ms from onset to peak
    assert required_lead_s(short) == pytest.approx(0.02)


@pytest.mark.parametrize(
    ("t_s", "speed_mps", "azimuth_deg", "times", "wide", "narrow"),
    [
        (1.96, 10.5, 21.0, 1, True, True),  # 40 ms ahead, +5 %, +1 deg
        (1.96, 11.2, 21.0, 1, True, False),  # +12 %: within 15 %, not 10 %
        (1.96, 10.0, 24.0, 1, True, False),  # +4 deg: within 5, not 3
        (1.96, 8.4, 20.0, 1, False, False),  # -16 %
        (1.96, 10.0, 14.5, 1, False, False),  # -5.5 deg
        (1.975, 10.0, 20.0, 1, False, False),  # 25 ms ahead: late
        (1.96, 10.0, 20.0, 2, False, False),  # detected twice
    ],
)
def test_the_bars(
    t_s: float, speed_mps: float, azimuth_deg: float, times: int, wide: bool, narrow: bool
) -> None:
    judged = judge_family_throw(_found(t_s, speed_mps, azimuth_deg, times), TRUTH)
    assert judged["within_15pct_5deg"] is wide
    assert judged["within_10pct_3deg"] is narrow
    assert judged["forecast"]["lead_s"] == pytest.approx(2.0 - t_s)


def test_a_short_throw_needs_half_its_onset_to_peak_time() -> None:
    short = dataclasses.replace(TRUTH, t_onset_s=1.96)
    assert judge_family_throw(_found(1.978, 10.0, 20.0), short)["within_15pct_5deg"]
    assert not judge_family_throw(_found(1.982, 10.0, 20.0), short)["within_15pct_5deg"]
    assert not judge_family_throw([], short)["within_15pct_5deg"]


class _Profile:
    """A stand-in profile: the given detector settings."""

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config

    def detector_config(self, base: DetectorConfig | None = None) -> DetectorConfig:
        return self.config


def test_rows_with_and_without_calibration() -> None:
    calls: list[int] = []

    def calibrate(recordings):  # type: ignore[no-untyped-def]
        calls.append(len(recordings))
        if len(calls) == 2:
            raise ThrowoptError("only 4 throws found, 5 needed")
        # a detector that cannot start: every throw of the calibrated rows fails
        return _Profile(dataclasses.replace(DetectorConfig(), min_start_speed_mps=99.0))

    figures = evaluate_families(
        DetectorConfig(),
        families=("mixed",),
        n_operators=2,
        n_throws=1,
        practice_throws=3,
        n_non_throws_each=0,
        calibrate=calibrate,
    )
    assert calls == [3, 3]  # each operator's practice recordings
    row = figures["families"]["mixed"]
    plain, tuned = row["uncalibrated"], row["calibrated"]
    assert plain["n_throws"] == tuned["n_throws"] == 2
    assert tuned["within_15pct_5deg"] == 0.0 and tuned["missed"] == 2
    assert len(tuned["calibration_failures"]) == 1
    assert "only 4 throws" in tuned["calibration_failures"][0]
    # the calibrated operator's non-throws, one of each kind, with their own profile
    calibrated_non_throws = figures["non_throws"]["calibrated"]
    assert sum(k["n"] for k in calibrated_non_throws.values()) == 8
    assert all(k["false_detections"] == 0 for k in calibrated_non_throws.values())
    assert figures["all_families"]["uncalibrated"]["n_throws"] == 2
    for r in row["throws"]:
        assert math.isfinite(r["required_lead_s"]) and 0.0 < r["required_lead_s"] <= 0.03


def test_calibrated_rows_say_when_there_is_no_calibration(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(detect_families, "load_calibrate", lambda: None)
    figures = evaluate_families(
        DetectorConfig(), families=("one_clock",), n_operators=1, n_throws=1, n_non_throws_each=0
    )
    assert figures["families"]["one_clock"]["calibrated"] == {
        "skipped": "skipped: calibration not available"
    }
    assert figures["non_throws"]["calibrated"]["skipped"].startswith("skipped")


def test_the_benchmark_refuses_tuning_seeds_and_unknown_families(capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ThrowoptError, match="9000-9999"):
        evaluate_families(DetectorConfig(), seed=2, families=("one_clock",))
    assert main(["bench", "detect", "--family-seed", "12"]) == 2
    assert "--family-seed 12" in capsys.readouterr().err
    assert main(["bench", "detect", "--families", "one_clock,juggler"]) == 2
    assert "juggler" in capsys.readouterr().err


def test_the_real_pitches_wide_bar() -> None:
    from throwopt.benchmarks.detect_real import _within_wide

    def result(lead_s: float, speed_error: float, azimuth_deg: float, n: int = 1) -> dict:
        forecast = {"lead_s": lead_s, "speed_error": speed_error, "azimuth_error_deg": azimuth_deg}
        return {"n_detections": n, "forecast": forecast}

    assert _within_wide(result(0.031, -0.24, 9.5))
    assert not _within_wide(result(0.029, 0.0, 0.0))
    assert not _within_wide(result(0.05, 0.26, 0.0))
    assert not _within_wide(result(0.05, 0.0, -10.5))
    assert not _within_wide(result(0.05, 0.0, 0.0, n=2))
    assert not _within_wide({"n_detections": 0})


def test_the_per_family_cost_counts_the_frames_over_budget_by_fallback() -> None:
    from throwopt.benchmarks import detect_cost
    from throwopt.operator.forecast import forecaster

    originals = (forecaster.line_forecast, forecaster.arm_forecast, forecaster.grid_forecast)
    families = ("straight_line", "curved_path")
    # the numpy reference: its fallbacks run in numpy, 1-2 ms each, far over the budget
    slow = detect_cost.measure_family_cost(
        DetectorConfig(compiled_forecast=False), seed=9001, families=families
    )
    # the counters are taken off again
    assert (forecaster.line_forecast, forecaster.arm_forecast, forecaster.grid_forecast) == (
        originals
    )
    assert set(slow["families"]) == set(families)
    over = [row["over_budget_by_fallback"] for row in slow["families"].values()]
    assert any("hand_path" in key for counts in over for key in counts), (
        over
    )  # the hand path ran on a frame over the budget
    for row in slow["families"].values():
        assert row["n_frames"] > 100
        assert 0.0 < row["cpu_p50_us"] <= row["cpu_p99_us"] <= row["cpu_max_us"]
        assert row["frames_over_budget"] == sum(row["over_budget_by_fallback"].values())
