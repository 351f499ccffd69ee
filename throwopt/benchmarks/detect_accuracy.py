"""``throwopt bench detect``: the detector's accuracy on synthetic throws, judged against the
generator's truth.

* A seeded set (``--seed``) of throws by random operators (arm lengths, 120/240/360 Hz, noise,
  dropouts, jitter) and non-throws: :func:`evaluate_synthetic`. A throw passes the targets
  (``pass_rate_issue``) when it is detected exactly once and the first forecast's speed is
  within 15 % and its azimuth within 5 deg; ``pass_rate`` also asks for a lead >= 30 ms before
  the true peak (as on the real pitches). ``lead_limit`` counts the throws whose hand, 30 ms
  before its peak, is still slower than the start-speed threshold: no detector with these
  rules can forecast them 30 ms ahead.
* Re-forecasting: the errors of each refit (k = 1, 2, ...: ``refit_interval_s`` apart) beside
  the first forecast's (k = 0), with their lead.
* Model mismatch (:func:`evaluate_sequenced`): the default generator moves all four joints on
  one clock, the model of the default forecast; the same operators with the yaw and elbow
  starting later than the shoulder (``ThrowSpec.distal_lag_s``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from throwopt.operator.config import DetectorConfig
from throwopt.operator.events import ForecastUpdated, ThrowStarted
from throwopt.operator.forecast import Forecast
from throwopt.operator.handpeak import _centred_speed
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import Recording
from throwopt.operator.synthetic import (
    ThrowTruth,
    random_operator,
    random_throw,
    synthesize_throw,
    synthetic_set,
)

__all__ = [
    "SYNTHETIC_MAX_SPEED_ERROR",
    "Detection",
    "error_stats",
    "evaluate_sequenced",
    "evaluate_synthetic",
    "judge",
    "judge_synthetic",
    "lead_stats",
    "run_detector",
    "wrap_deg",
]


def wrap_deg(angle: float) -> float:
    return (angle + 180.0) % 360.0 - 180.0


@dataclasses.dataclass
class Detection:
    """One ThrowStarted and the refined forecasts that followed it."""

    start: ThrowStarted
    refits: list[Forecast]
    chain_fit_rms_deg: float = math.nan  # of the first forecast's chain fit (NaN: none)


def run_detector(recording: Recording, config: DetectorConfig) -> list[Detection]:
    detector = ThrowDetector(config)
    found: list[Detection] = []
    for frame in recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                rms = detector.chain_fit_rms_deg if config.forecast_method == "chain" else math.nan
                found.append(Detection(event, [], rms))
            elif isinstance(event, ForecastUpdated) and found:
                found[-1].refits.append(event.forecast)
    return found


def _errors(forecast: Forecast, peak_mps: float, t_peak_s: float, azimuth_deg: float) -> dict:
    return {
        "lead_s": t_peak_s - forecast.t_s,
        "speed_error": forecast.peak_speed_mps / peak_mps - 1.0,
        "azimuth_error_deg": wrap_deg(forecast.azimuth_deg - azimuth_deg),
        "forecast_peak_speed_mps": forecast.peak_speed_mps,
        "forecast_azimuth_deg": forecast.azimuth_deg,
        "forecast_elevation_deg": forecast.elevation_deg,
    }


#: The speed error a synthetic operator's first forecast may have (the target: 15 %, and 5 deg).
SYNTHETIC_MAX_SPEED_ERROR = 0.15


def judge_synthetic(found: list[Detection], truth: ThrowTruth) -> dict[str, Any]:
    """:func:`judge` against a synthetic throw's truth, with the synthetic bar."""
    return judge(
        found,
        truth.peak_speed_mps,
        truth.t_peak_s,
        truth.azimuth_deg,
        truth.elevation_deg,
        max_speed_error=SYNTHETIC_MAX_SPEED_ERROR,
    )


def judge(
    found: list[Detection],
    peak_mps: float,
    t_peak_s: float,
    azimuth_deg: float,
    elevation_deg: float,
    *,
    max_speed_error: float,
    context: str = "",
) -> dict[str, Any]:
    """Errors of the first forecast (and of the refits) against the truth, and why it fails.

    ``context`` is appended to the reasons (what the motion was doing when it failed)."""
    out: dict[str, Any] = {
        "n_detections": len(found),
        "true_peak_speed_mps": peak_mps,
        "true_t_peak_s": t_peak_s,
        "true_azimuth_deg": azimuth_deg,
        "true_elevation_deg": elevation_deg,
    }
    if not found:
        out.update(passed=False, passed_without_lead=False, why="not detected")
        return out
    first = found[0].start
    out["rules_lead_s"] = t_peak_s - first.t_detected_s
    out["forecast_method"] = first.forecast.method
    out["chain_fit_rms_deg"] = found[0].chain_fit_rms_deg
    out["forecast"] = _errors(first.forecast, peak_mps, t_peak_s, azimuth_deg)
    out["baseline"] = _errors(first.baseline, peak_mps, t_peak_s, azimuth_deg)
    out["forecast"]["elevation_error_deg"] = first.forecast.elevation_deg - elevation_deg
    out["refinements"] = [
        {"after_first_s": r.t_s - first.t_s, **_errors(r, peak_mps, t_peak_s, azimuth_deg)}
        for r in found[0].refits
    ]
    why = []
    if len(found) != 1:
        why.append(f"detected {len(found)} times")
    f = out["forecast"]
    lead_ok = f["lead_s"] >= 0.03
    if not lead_ok:
        why.append(
            f"lead {1000 * f['lead_s']:.0f} ms < 30 ms (rules held "
            f"{1000 * out['rules_lead_s']:.0f} ms before the peak"
            + (
                "; the first forecast waited for the elbow to extend)"
                if first.t_s > first.t_detected_s
                else ")"
            )
        )
    speed_ok = abs(f["speed_error"]) <= max_speed_error
    if not speed_ok:
        why.append(f"speed error {100 * f['speed_error']:+.0f} % (> {100 * max_speed_error:.0f} %)")
    azimuth_ok = abs(f["azimuth_error_deg"]) <= 5.0
    if not azimuth_ok:
        why.append(f"azimuth error {f['azimuth_error_deg']:+.1f} deg (> 5)")
    out["passed"] = not why
    out["passed_without_lead"] = len(found) == 1 and speed_ok and azimuth_ok
    rms = found[0].chain_fit_rms_deg
    if why and first.forecast.method == "arm_min_jerk" and math.isfinite(rms):
        why.append(
            f"the joint-chain fit left an RMS residual of {rms:.1f} deg (synthetic one-clock "
            "throws: 0.3-0.6 deg): the arm was not one minimum-jerk movement on one clock, so "
            "the swing-twist arm forecast was used"
        )
    if why and context:
        why.append(context)
    out["why"] = "; ".join(why) if why else "meets the targets"
    return out


def error_stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    array = np.abs(np.asarray(values, dtype=float))
    return {
        "n": len(values),
        "median_abs": float(np.median(array)),
        "p90_abs": float(np.percentile(array, 90)),
        "max_abs": float(np.max(array)),
    }


def lead_stats(leads: list[float]) -> dict[str, float]:
    """Median/min of the first forecast's lead [s] and the share with lead >= 30 ms (leads are
    signed: ``median_abs`` is kept for older readers of the JSON and equals the median when all
    leads are positive)."""
    out = error_stats(leads)
    if leads:
        array = np.asarray(leads, dtype=float)
        out.update(
            median=float(np.median(array)),
            min=float(np.min(array)),
            share_at_least_30ms=float(np.mean(array >= 0.03)),
        )
    return out


def _speed_at(recording: Recording, t_s: float) -> float:
    """The hand speed [m/s] at ``t_s`` (centred quadratic fit over +-12.5 ms, as the truth)."""
    seen = ~np.isnan(recording.hand_m[:, 0]) & (np.abs(recording.t_s - t_s) <= 0.05)
    t = recording.t_s[seen]
    if t.size < 3:
        return math.nan
    speed = _centred_speed(t, recording.hand_m[seen], 0.0125)
    return float(speed[int(np.argmin(np.abs(t - t_s)))])


def _refinement_summary(throws: list[dict]) -> list[dict[str, Any]]:
    """Per refit index k (0 = the first forecast): lead and errors over the detected throws."""
    rows = []
    for k in range(1 + max((len(r.get("refinements", [])) for r in throws), default=0)):
        items = []
        for r in throws:
            if "forecast" not in r:
                continue
            seq = [r["forecast"], *r.get("refinements", [])]
            if k < len(seq):
                items.append(seq[k])
        if not items:
            break
        speed = np.abs([i["speed_error"] for i in items])
        azimuth = np.abs([i["azimuth_error_deg"] for i in items])
        rows.append(
            {
                "k": k,
                "n": len(items),
                "lead_median_s": float(np.median([i["lead_s"] for i in items])),
                "speed_error_median_abs": float(np.median(speed)),
                "azimuth_error_median_abs_deg": float(np.median(azimuth)),
                "within_targets": float(
                    np.mean((speed <= SYNTHETIC_MAX_SPEED_ERROR) & (azimuth <= 5.0))
                ),
            }
        )
    return rows


def evaluate_synthetic(config: DetectorConfig, seed: int, n_throws: int, n_non: int) -> dict:
    samples = synthetic_set(seed, n_throws=n_throws, n_non_throws_each=n_non)
    throws = []
    false_detections: dict[str, int] = {}
    n_non_total = 0
    lead_limit = 0
    for sample in samples:
        found = run_detector(sample.recording, config)
        if sample.truth is None:
            n_non_total += 1
            if found:
                false_detections[sample.kind] = false_detections.get(sample.kind, 0) + len(found)
            continue
        truth = sample.truth
        result = judge_synthetic(found, truth)
        early = _speed_at(sample.recording, truth.t_peak_s - 0.03)
        result["speed_30ms_before_peak_mps"] = early
        if early < config.min_start_speed_mps:
            lead_limit += 1
        result.update(
            rate_hz=sample.operator.rate_hz,
            upper_arm_m=sample.operator.upper_arm_m,
            forearm_m=sample.operator.forearm_m,
            noise_m=sample.operator.noise_m,
            dropout_probability=sample.operator.dropout_probability,
            duration_s=truth.duration_s,
        )
        throws.append(result)
    detected = [r for r in throws if r["n_detections"] >= 1]
    n = max(len(throws), 1)
    return {
        "seed": seed,
        "n_throws": len(throws),
        "detection_rate": len([r for r in throws if r["n_detections"] == 1]) / n,
        "pass_rate": sum(r["passed"] for r in throws) / n,
        "pass_rate_issue": sum(r["passed_without_lead"] for r in throws) / n,
        "target_pass_rate": 0.9,
        "lead_limit": {
            "n": lead_limit,
            "share": lead_limit / n,
            "what": "throws whose hand is still below the start-speed threshold "
            f"({config.min_start_speed_mps} m/s) 30 ms before its peak: the rules cannot hold "
            "in time, whatever the forecast",
        },
        "n_non_throws": n_non_total,
        "false_detections": false_detections,
        "lead_s": lead_stats([r["forecast"]["lead_s"] for r in detected]),
        "speed_error": {
            "min_jerk": error_stats([r["forecast"]["speed_error"] for r in detected]),
            "baseline": error_stats([r["baseline"]["speed_error"] for r in detected]),
        },
        "azimuth_error_deg": {
            "min_jerk": error_stats([r["forecast"]["azimuth_error_deg"] for r in detected]),
            "baseline": error_stats([r["baseline"]["azimuth_error_deg"] for r in detected]),
        },
        "refinement": _refinement_summary(detected),
        "throws": throws,
    }


def evaluate_sequenced(
    config: DetectorConfig, seed: int, n_throws: int, lag_s: float, duration_ratio: float
) -> dict[str, Any]:
    """The model-mismatch check: throws by random operators whose yaw and elbow start
    ``lag_s`` after the shoulder and last ``duration_ratio`` times as long (proximal-to-distal
    sequencing, which the default generator does not have): pass rate (15 % / 5 deg), lead
    and errors of the first forecast, and which forecast made it."""
    rng = np.random.default_rng(seed)
    throws = []
    methods: dict[str, int] = {}
    for _ in range(n_throws):
        operator = random_operator(rng)
        spec = dataclasses.replace(
            random_throw(rng), distal_lag_s=lag_s, distal_duration_ratio=duration_ratio
        )
        sample = synthesize_throw(spec, operator, rng)
        truth = sample.truth
        assert truth is not None  # synthesize_throw always gives one
        found = run_detector(sample.recording, config)
        result = judge_synthetic(found, truth)
        if found:
            method = found[0].start.forecast.method
            methods[method] = methods.get(method, 0) + 1
        throws.append(result)
    detected = [r for r in throws if "forecast" in r]
    n = max(len(throws), 1)
    return {
        "seed": seed,
        "distal_lag_s": lag_s,
        "distal_duration_ratio": duration_ratio,
        "n_throws": len(throws),
        "pass_rate_issue": sum(r["passed_without_lead"] for r in throws) / n,
        "pass_rate": sum(r["passed"] for r in throws) / n,
        "lead_s": lead_stats([r["forecast"]["lead_s"] for r in detected]),
        "speed_error": error_stats([r["forecast"]["speed_error"] for r in detected]),
        "azimuth_error_deg": error_stats([r["forecast"]["azimuth_error_deg"] for r in detected]),
        "methods": methods,
    }
