"""throwopt.operator.handpeak: the causal peak meter against the judged estimator on whole
recordings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from throwopt.errors import ConfigError
from throwopt.operator.events import ThrowStarted
from throwopt.operator.handpeak import (
    HAND_SPEED_HALF_WINDOW_S,
    PeakMeter,
    PeakMeterConfig,
    centred_speed_at,
    hand_motion,
)
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.synthetic import random_operator, random_throw, synthesize_throw

#: Operators no one tuned the meter on.
SEEDS = tuple(range(8401, 8409))


def _recording(seed: int):
    rng = np.random.default_rng(seed)
    return synthesize_throw(random_throw(rng), random_operator(rng), rng).recording


def _measure(recording, meter: PeakMeter | None = None):
    """Feed a recording through the detector and the meter as the client does: the reports,
    and when the throw started."""
    meter = meter or PeakMeter()
    detector = ThrowDetector()
    reports, started = [], math.nan
    for frame in recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted) and math.isnan(started):
                started = event.t_s
                meter.start(event.t_detected_s)
        report = meter.update(frame.t_s, frame.hand_m)
        if report is not None:
            reports.append(report)
    return reports, started


@pytest.mark.parametrize("seed", SEEDS)
def test_the_meter_measures_the_peak_the_judge_reads_off_the_whole_recording(seed) -> None:
    recording = _recording(seed)
    truth = hand_motion(recording)
    reports, started = _measure(recording)
    assert math.isfinite(started)
    assert len(reports) == 1, reports
    peak = reports[0]
    # the same estimator on the same samples: the same number, not just close to it
    assert peak.peak_speed_mps == pytest.approx(truth.peak_speed_mps, rel=1e-12)
    assert peak.t_peak_s == pytest.approx(truth.t_peak_s, abs=1e-9)
    # causal: reported only once the peak's whole window had arrived, and soon after
    assert peak.t_s >= peak.t_peak_s + HAND_SPEED_HALF_WINDOW_S - 1e-9
    assert peak.t_s <= peak.t_peak_s + 0.08


def test_occluded_frames_are_skipped_as_the_judge_skips_them() -> None:
    recording = _recording(SEEDS[0])
    truth = hand_motion(recording)
    hand = recording.hand_m.copy()
    near = np.flatnonzero(np.abs(recording.t_s - truth.t_peak_s - 0.01) < 0.012)
    hand[near] = np.nan  # an occlusion burst just after the peak
    meter = PeakMeter()
    detector = ThrowDetector()
    reports = []
    for k, frame in enumerate(recording.frames()):
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                meter.start(event.t_detected_s)
        report = meter.update(frame.t_s, hand[k])
        if report is not None:
            reports.append(report)
    # the reference: the judge's estimator on the samples that were seen
    seen = ~np.isnan(hand[:, 0])
    t, pos = recording.t_s[seen], hand[seen]
    reference = max(
        centred_speed_at(t, pos, k, HAND_SPEED_HALF_WINDOW_S, 3)
        for k in np.flatnonzero(np.abs(t - truth.t_peak_s) < 0.03)
    )
    assert len(reports) == 1
    assert reports[0].peak_speed_mps == pytest.approx(reference, rel=1e-12)
    assert reports[0].peak_speed_mps != pytest.approx(truth.peak_speed_mps, rel=1e-9)


def test_a_still_or_slow_hand_reports_no_peak_and_the_meter_gives_up() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1.0, 1 / 240)
    meter = PeakMeter(PeakMeterConfig(max_span_s=0.3))
    meter.start(0.1)
    # marker noise on a hand at rest, then a slow bell of 2 m/s peak: below min_peak_speed
    wave = 0.1 * (1 - np.cos(2 * np.pi * np.clip((t - 0.2) / 0.3, 0, 1)))[:, None]
    hand = wave * np.array([1.0, 0.0, 0.0]) + rng.normal(0.0, 0.001, (t.size, 3))
    assert all(meter.update(ti, hi) is None for ti, hi in zip(t, hand, strict=True))
    assert not meter.is_armed  # gave up after max_span_s


def test_bad_samples_are_ignored_and_settings_refused_by_name() -> None:
    meter = PeakMeter()
    meter.start(0.0)
    assert meter.update(math.nan, np.zeros(3)) is None
    assert meter.update(0.1, np.array([0.0, math.inf, 0.0])) is None
    assert meter.update(0.1, np.zeros(2)) is None
    assert meter.update(0.2, np.zeros(3)) is None
    assert meter.update(0.1, np.zeros(3)) is None  # not after the last one
    for name, value in (
        ("drop_fraction", 0.0),
        ("drop_fraction", 1.0),
        ("half_window_s", math.nan),
        ("degree", 0),
        ("min_peak_speed_mps", -1.0),
        ("max_span_s", math.inf),
    ):
        with pytest.raises(ConfigError, match=name):
            PeakMeterConfig(**{name: value})
