"""``throwopt bench detect``: the throw detector's per-frame cost and accuracy.

* Cost: ``ThrowDetector.update`` timed per frame with ``time.perf_counter_ns`` on a synthetic
  240 Hz recording (p50/p99/max over all frames, over the frames without a forecast, and the
  cost of the frames that ran a forecast, which are few: the first forecast and
  ``max_refits`` refits per throw, also split into first-forecast and refit frames, and the
  frames that warmed the kernel just before a first forecast), with the
  compiled forecast kernel (``cost``, the default) and with the numpy reference
  (``cost_reference``, ``compiled_forecast=False``).
* Synthetic accuracy: a seeded set (``--seed``, default 2) of throws by random operators (arm
  lengths, 120/240/360 Hz, noise, dropouts, jitter) and non-throws, plus the same figures on
  ``--validation-seeds`` (default 11,12,13; the defaults were tuned on seeds 1, 5 and 6 only).
  A throw passes the issue's criteria (``pass_rate_issue``) when it is detected exactly once
  and the first forecast's speed is within 15 % and its azimuth within 5 deg; ``pass_rate``
  also asks for a lead >= 30 ms before the true peak (as on the real pitches).
  ``lead_limit`` counts the throws whose hand, 30 ms before its peak, is still slower than the
  start-speed threshold: no detector with these rules can forecast them 30 ms ahead.
* Re-forecasting: the errors of each refit (k = 1, 2, ...: ``refit_interval_s`` apart) beside
  the first forecast's (k = 0), with their lead, to show how the forecast improves.
* Real pitches: ``<mocap-dir>/csv_throwaligned/*.csv`` against the truth in ``csv/*.json``
  (skipped, saying why, when absent). Pass: detected once, lead >= 30 ms, speed within 10 %,
  azimuth within 5 deg. Each failing recording says why, with what the hand and elbow were
  doing 30 ms before the peak (read from the whole recording: the latest admissible moment).
* The other forecasts (``"arm"``, the previous default; ``"grid"``, the one before; the
  closed form and the joint-space forecast) side by side (cost, synthetic, real), and a rotation check: each real pitch turned
  40 deg about z with the forward axis turned to match; the first forecast's azimuth must turn
  by 40 deg (a method leaning on the frame fails).
* Model mismatch: the default generator moves all four joints on one clock, the model of the
  default forecast. ``model_mismatch`` repeats the seed's operators with the yaw and elbow
  starting 10 or 20 ms after the shoulder (``ThrowSpec.distal_lag_s``), for the one-clock
  chain, the chain that picks one or two clocks, and the swing-twist arm forecast.
* ``--also-body-frame`` also runs ``csv/`` (throws go sideways, +77..+144 deg) with the default
  +x forward axis and with the forward axis learned at calibration
  (:func:`throwopt.operator.intent.learn_forward_azimuth_deg`, the first still second).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.errors import ThrowoptError
from throwopt.jsonio import write_json
from throwopt.operator.intent import (
    DetectorConfig,
    Forecast,
    ForecastUpdated,
    ThrowDetector,
    ThrowStarted,
    hand_motion,
    learn_forward_azimuth_deg,
)
from throwopt.operator.recording import Recording, read_recording
from throwopt.operator.synthetic import (
    OperatorSpec,
    ThrowSpec,
    ThrowTruth,
    random_operator,
    random_throw,
    synthesize_throw,
    synthetic_set,
)
from throwopt.options import non_negative_int, positive_int
from throwopt.robot.config import REPO_ROOT

logger = logging.getLogger(__name__)

DEFAULT_MOCAP_DIR = REPO_ROOT.parent / "shared" / "data" / "mocap"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", default=None, metavar="PATH", help="write the figures as JSON")
    parser.add_argument(
        "--seed", type=non_negative_int, default=2, help="seed of the evaluation set"
    )
    parser.add_argument(
        "--validation-seeds",
        default="11,12,13",
        help="further evaluation seeds, comma-separated ('' for none)",
    )
    parser.add_argument("--n-throws", type=positive_int, default=40, help="synthetic throws")
    parser.add_argument("--n-non-throws", type=int, default=3, help="non-throws of each kind")
    parser.add_argument(
        "--mocap-dir",
        default=str(DEFAULT_MOCAP_DIR),
        help="folder with csv_throwaligned/ and csv/ (default <repo>/../shared/data/mocap)",
    )
    parser.add_argument(
        "--also-body-frame", action="store_true", help="also run the sideways csv/ pitches"
    )


def _wrap_deg(angle: float) -> float:
    return (angle + 180.0) % 360.0 - 180.0


@dataclasses.dataclass
class _Detection:
    """One ThrowStarted and the refined forecasts that followed it."""

    start: ThrowStarted
    refits: list[Forecast]
    chain_fit_rms_deg: float = math.nan  # of the first forecast's chain fit (NaN: none)


def _run(recording: Recording, config: DetectorConfig) -> list[_Detection]:
    detector = ThrowDetector(config)
    found: list[_Detection] = []
    for frame in recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                rms = detector.chain_fit_rms_deg if config.forecast_method == "chain" else math.nan
                found.append(_Detection(event, [], rms))
            elif isinstance(event, ForecastUpdated) and found:
                found[-1].refits.append(event.forecast)
    return found


def _errors(forecast: Forecast, peak_mps: float, t_peak_s: float, azimuth_deg: float) -> dict:
    return {
        "lead_s": t_peak_s - forecast.t_s,
        "speed_error": forecast.peak_speed_mps / peak_mps - 1.0,
        "azimuth_error_deg": _wrap_deg(forecast.azimuth_deg - azimuth_deg),
        "forecast_peak_speed_mps": forecast.peak_speed_mps,
        "forecast_azimuth_deg": forecast.azimuth_deg,
        "forecast_elevation_deg": forecast.elevation_deg,
    }


#: The speed error a synthetic operator's first forecast may have (issue #4: 15 %, and 5 deg).
SYNTHETIC_MAX_SPEED_ERROR = 0.15


def _judge_synthetic(found: list[_Detection], truth: ThrowTruth) -> dict[str, Any]:
    """:func:`_judge` against a synthetic throw's truth, with the synthetic bar."""
    return _judge(
        found,
        truth.peak_speed_mps,
        truth.t_peak_s,
        truth.azimuth_deg,
        truth.elevation_deg,
        max_speed_error=SYNTHETIC_MAX_SPEED_ERROR,
    )


def _judge(
    found: list[_Detection],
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


def motion_context(recording: Recording, t_peak_s: float, fast_phase_s: tuple) -> dict:
    """What the hand and elbow were doing 30 ms before the peak (the latest moment a forecast
    may be made), read from the whole recording (centred estimates, not causal): the speed as a
    fraction of the peak, the velocity's azimuth relative to the fast-phase displacement, and
    the elbow extension since its largest flexion of the preceding 0.25 s."""
    from throwopt.operator.intent import _centred_speed  # the truth's own speed estimator

    seen = ~np.isnan(recording.hand_m[:, 0]) & ~np.isnan(recording.elbow_m[:, 0])
    seen &= ~np.isnan(recording.shoulder_m[:, 0])
    t = recording.t_s[seen]
    hand = recording.hand_m[seen]
    upper = recording.elbow_m[seen] - recording.shoulder_m[seen]
    fore = hand - recording.elbow_m[seen]
    near = np.abs(t - t_peak_s) <= 0.3
    t, hand, upper, fore = t[near], hand[near], upper[near], fore[near]
    speed = _centred_speed(t, hand, 0.0125)
    velocity = np.gradient(hand, t, axis=0)
    lo, hi = fast_phase_s
    chord = hand[int(np.argmin(np.abs(t - hi)))] - hand[int(np.argmin(np.abs(t - lo)))]
    chord_az = math.degrees(math.atan2(chord[1], chord[0]))
    flexion = np.degrees(
        np.arccos(
            np.clip(
                np.sum(upper * fore, axis=1)
                / (np.linalg.norm(upper, axis=1) * np.linalg.norm(fore, axis=1)),
                -1.0,
                1.0,
            )
        )
    )
    k = int(np.argmin(np.abs(t - (t_peak_s - 0.03))))
    recent = (t >= t[k] - 0.25) & (t <= t[k])
    peak = float(np.nanmax(np.where(np.abs(t - t_peak_s) <= 0.05, speed, np.nan)))
    v_az = math.degrees(math.atan2(velocity[k, 1], velocity[k, 0]))
    return {
        "t_s": float(t[k]),
        "speed_fraction_of_peak": float(speed[k]) / peak,
        "velocity_azimuth_off_fast_phase_deg": _wrap_deg(v_az - chord_az),
        "elbow_extension_deg": float(np.max(flexion[recent]) - flexion[k]),
        "fast_phase_before_peak_s": t_peak_s - lo,
    }


def _context_text(c: dict) -> str:
    rise = 1.0 / c["speed_fraction_of_peak"] - 1.0 if c["speed_fraction_of_peak"] > 0 else math.nan
    return (
        f"30 ms before the peak (the latest admissible forecast) the hand was at "
        f"{100 * c['speed_fraction_of_peak']:.0f} % of its peak speed (+{100 * rise:.0f} % still to "
        f"come), its velocity {c['velocity_azimuth_off_fast_phase_deg']:+.0f} deg off the "
        f"fast-phase direction (the path still had to turn that far), the elbow "
        f"{c['elbow_extension_deg']:.0f} deg into its extension, the fast phase "
        f"{1000 * c['fast_phase_before_peak_s']:.0f} ms old; a one-clock minimum-jerk model of "
        "the arm must extrapolate the rest, and a pitch's trunk, shoulder and elbow peak in turn"
    )


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    array = np.abs(np.asarray(values, dtype=float))
    return {
        "n": len(values),
        "median_abs": float(np.median(array)),
        "p90_abs": float(np.percentile(array, 90)),
        "max_abs": float(np.max(array)),
    }


def _lead_stats(leads: list[float]) -> dict[str, float]:
    """Median/min of the first forecast's lead [s] and the share with lead >= 30 ms (leads are
    signed: ``median_abs`` is kept for older readers of the JSON and equals the median when all
    leads are positive)."""
    out = _stats(leads)
    if leads:
        array = np.asarray(leads, dtype=float)
        out.update(
            median=float(np.median(array)),
            min=float(np.min(array)),
            share_at_least_30ms=float(np.mean(array >= 0.03)),
        )
    return out


def measure_cost(config: DetectorConfig, *, repeats: int = 5) -> dict[str, Any]:
    """Per-frame cost of ``update`` [µs] at 240 Hz (noise and dropouts on)."""
    operator = OperatorSpec(rate_hz=240.0, noise_m=0.001, noise_deg=0.5, dropout_probability=0.02)
    sample = synthesize_throw(ThrowSpec(peak_speed_mps=15.0), operator, np.random.default_rng(0))
    frames = list(sample.recording.frames())
    all_ns: list[int] = []
    forecast_ns: list[int] = []
    first_ns: list[int] = []
    other_ns: list[int] = []
    warm_ns: list[int] = []
    is_compiled = False
    for _ in range(repeats):
        detector = ThrowDetector(config)
        is_compiled = detector.is_forecast_compiled
        for frame in frames:
            last_warm_s = detector.last_warm_s
            start = time.perf_counter_ns()
            events = detector.update(frame)
            elapsed = time.perf_counter_ns() - start
            all_ns.append(elapsed)
            if any(isinstance(e, (ThrowStarted, ForecastUpdated)) for e in events):
                forecast_ns.append(elapsed)
                if any(isinstance(e, ThrowStarted) for e in events):
                    first_ns.append(elapsed)
            else:
                other_ns.append(elapsed)
                if detector.last_warm_s != last_warm_s:
                    warm_ns.append(elapsed)
    us = np.asarray(all_ns) / 1000.0
    fus = np.asarray(forecast_ns) / 1000.0 if forecast_ns else np.zeros(1)
    first_us = np.asarray(first_ns) / 1000.0 if first_ns else np.zeros(1)
    rule_us = np.asarray(other_ns) / 1000.0
    return {
        "rate_hz": 240.0,
        "forecast_method": config.forecast_method,
        "compiled_forecast": is_compiled,
        "n_frames": int(us.size),
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(np.max(us)),
        "mean_us": float(np.mean(us)),
        "rules_only_p50_us": float(np.percentile(rule_us, 50)) if rule_us.size else math.nan,
        "rules_only_p99_us": float(np.percentile(rule_us, 99)) if rule_us.size else math.nan,
        "rules_only_max_us": float(np.max(rule_us)) if rule_us.size else math.nan,
        "forecast_frames": len(forecast_ns),
        "forecast_frame_share": len(forecast_ns) / max(int(us.size), 1),
        "forecast_frame_p50_us": float(np.percentile(fus, 50)),
        "forecast_frame_p99_us": float(np.percentile(fus, 99)),
        "forecast_frame_max_us": float(np.max(fus)),
        "first_forecast_frame_p50_us": float(np.percentile(first_us, 50)),
        "first_forecast_frame_max_us": float(np.max(first_us)),
        # frames without a forecast that warmed the kernel before a first forecast (among
        # the rules-only frames above)
        "warm_frames": len(warm_ns),
        "warm_frame_p50_us": float(np.percentile(warm_ns, 50)) / 1000.0 if warm_ns else math.nan,
        "warm_frame_max_us": float(np.max(warm_ns)) / 1000.0 if warm_ns else math.nan,
        "budget_us": 50.0,
        "meets_budget_p99": bool(np.percentile(us, 99) <= 50.0),
        "meets_budget_every_frame": bool(np.max(us) <= 50.0),
    }


def _speed_at(recording: Recording, t_s: float) -> float:
    """The hand speed [m/s] at ``t_s`` (centred quadratic fit over +-12.5 ms, as the truth)."""
    from throwopt.operator.intent import _centred_speed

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
        found = _run(sample.recording, config)
        if sample.truth is None:
            n_non_total += 1
            if found:
                false_detections[sample.kind] = false_detections.get(sample.kind, 0) + len(found)
            continue
        truth = sample.truth
        result = _judge_synthetic(found, truth)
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
        "lead_s": _lead_stats([r["forecast"]["lead_s"] for r in detected]),
        "speed_error": {
            "min_jerk": _stats([r["forecast"]["speed_error"] for r in detected]),
            "baseline": _stats([r["baseline"]["speed_error"] for r in detected]),
        },
        "azimuth_error_deg": {
            "min_jerk": _stats([r["forecast"]["azimuth_error_deg"] for r in detected]),
            "baseline": _stats([r["baseline"]["azimuth_error_deg"] for r in detected]),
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
        found = _run(sample.recording, config)
        result = _judge_synthetic(found, truth)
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
        "lead_s": _lead_stats([r["forecast"]["lead_s"] for r in detected]),
        "speed_error": _stats([r["forecast"]["speed_error"] for r in detected]),
        "azimuth_error_deg": _stats([r["forecast"]["azimuth_error_deg"] for r in detected]),
        "methods": methods,
    }


def rotate_recording(recording: Recording, angle_deg: float) -> Recording:
    """``recording`` turned about the vertical through the origin by ``angle_deg`` [deg]
    (positions and segment orientations), for the rotation check."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    w, z = math.cos(0.5 * a), math.sin(0.5 * a)

    def turn_quat(q: np.ndarray) -> np.ndarray:  # (w, 0, 0, z) * q
        qw, qx, qy, qz = q.T
        return np.column_stack([w * qw - z * qz, w * qx - z * qy, w * qy + z * qx, w * qz + z * qw])

    return Recording(
        recording.t_s,
        recording.shoulder_m @ rz.T,
        recording.elbow_m @ rz.T,
        recording.hand_m @ rz.T,
        turn_quat(recording.ua_quat_wxyz),
        turn_quat(recording.fa_quat_wxyz),
        source=f"{recording.source} turned {angle_deg} deg",
    )


def rotation_check(config: DetectorConfig, mocap_dir: Path, angle_deg: float = 40.0) -> dict:
    """Turn each real pitch by ``angle_deg`` about z (and the forward axis with it): the first
    forecast's azimuth must turn by the same angle (a method that leans on the frame fails)."""
    folder = mocap_dir / "csv_throwaligned"
    if not folder.is_dir():
        return {"skipped": True, "why": f"{folder} is absent"}
    turned = dataclasses.replace(config, forward_azimuth_deg=config.forward_azimuth_deg + angle_deg)
    out: dict[str, Any] = {"skipped": False, "angle_deg": angle_deg, "recordings": {}}
    for path in sorted(folder.glob("*.csv")):
        recording = read_recording(path)
        plain = _run(recording, config)
        rotated = _run(rotate_recording(recording, angle_deg), turned)
        if not plain or not rotated:
            out["recordings"][path.stem] = {"why": "not detected in both"}
            continue
        turn = _wrap_deg(
            rotated[0].start.forecast.azimuth_deg - plain[0].start.forecast.azimuth_deg
        )
        out["recordings"][path.stem] = {
            "azimuth_turn_deg": turn,
            "turn_error_deg": _wrap_deg(turn - angle_deg),
            "speed_change": rotated[0].start.forecast.peak_speed_mps
            / plain[0].start.forecast.peak_speed_mps
            - 1.0,
        }
    errors = [abs(r["turn_error_deg"]) for r in out["recordings"].values() if "turn_error_deg" in r]
    out["max_abs_turn_error_deg"] = max(errors) if errors else math.nan
    return out


def evaluate_real(
    config: DetectorConfig, mocap_dir: Path, subdir: str, *, learn_forward: bool = False
) -> dict:
    """The real pitches in ``mocap_dir/subdir`` (``learn_forward``: each recording's forward
    axis learned from its first still second instead of ``config.forward_azimuth_deg``)."""
    folder = mocap_dir / subdir
    if not folder.is_dir():
        why = (
            f"{folder} is absent (real pitches live in ../shared/data/mocap; OBP may not be copied)"
        )
        logger.warning("skipping the real pitches: %s", why)
        return {"skipped": True, "why": why}
    results = {}
    for path in sorted(folder.glob("*.csv")):
        sidecar = mocap_dir / "csv" / f"{path.stem}.json"
        if not sidecar.is_file():
            results[path.stem] = {"skipped": True, "why": f"no truth sidecar {sidecar}"}
            continue
        truth = json.loads(sidecar.read_text())
        azimuth = float(truth["detector_features"][subdir]["throw_direction_xy_deg"])
        recording = read_recording(path)
        used = config
        if learn_forward:
            used = dataclasses.replace(
                config, forward_azimuth_deg=learn_forward_azimuth_deg(recording)
            )
        t_peak = float(truth["time_of_peak_s"])
        context = motion_context(recording, t_peak, tuple(truth["fast_phase_s"]))
        results[path.stem] = _judge(
            _run(recording, used),
            float(truth["peak_hand_speed_mps"]),
            t_peak,
            azimuth,
            float(truth["throw_elevation_deg"]),
            max_speed_error=0.10,
            context=_context_text(context),
        )
        results[path.stem]["rate_hz"] = truth["frame_rate_hz"]
        # the same truth as ``throwopt detect`` reads it (hand_motion: a centred +-25 ms cubic)
        # beside the sidecar's (Savitzky-Golay): the estimators differ by a few %
        cli_truth = hand_motion(recording)
        results[path.stem]["truth_as_detect_reads_it"] = {
            "peak_speed_mps": cli_truth.peak_speed_mps,
            "t_peak_s": cli_truth.t_peak_s,
            "azimuth_deg": cli_truth.azimuth_deg,
            "sidecar_central_difference_peak_mps": truth.get("peak_hand_speed_central_diff_mps"),
            "sidecar_speed_estimator": truth.get("speed_estimator"),
        }
        results[path.stem]["at_30ms_before_peak"] = context
        results[path.stem]["forward_azimuth_deg"] = used.forward_azimuth_deg
    return {
        "skipped": False,
        "folder": str(folder),
        "n_passed": sum(bool(r.get("passed")) for r in results.values()),
        "n": len(results),
        "recordings": results,
    }


def _summary(result: dict) -> dict:
    return {k: v for k, v in result.items() if k != "throws"}


def _parse_seeds(text: str) -> list[int]:
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise ThrowoptError(
            f"--validation-seeds {text!r}: expected comma-separated integers"
        ) from exc
    if any(seed < 0 for seed in seeds):
        raise ThrowoptError(f"--validation-seeds {text!r}: seeds must be >= 0")
    return seeds


def _print_real(key: str, real: dict) -> None:
    if real["skipped"]:
        print(f"{key}: skipped: {real['why']}")
        return
    print(f"{key}: {real['n_passed']}/{real['n']} meet the targets")
    for name, r in real["recordings"].items():
        if r.get("skipped"):
            print(f"  {name}: skipped: {r['why']}")
            continue
        f = r.get("forecast")
        b = r.get("baseline")
        if f is None or b is None:
            print(f"  {name}: {r['why']}")
            continue
        refits = r.get("refinements", [])
        later = ""
        if refits:
            last = refits[-1]
            later = (
                f"; last refit (lead {1000 * last['lead_s']:.0f} ms): speed "
                f"{100 * last['speed_error']:+.0f} %, azimuth {last['azimuth_error_deg']:+.1f} deg"
            )
        print(
            f"  {name}: lead {1000 * f['lead_s']:.0f} ms, speed {100 * f['speed_error']:+.0f} %"
            f" (baseline {100 * b['speed_error']:+.0f} %), azimuth "
            f"{f['azimuth_error_deg']:+.1f} deg (baseline {b['azimuth_error_deg']:+.1f}){later}: "
            f"{r['why']}"
        )


def run(args: argparse.Namespace) -> int:
    config = DetectorConfig()
    seeds = _parse_seeds(args.validation_seeds)
    payload: dict[str, Any] = {"config": {k: getattr(config, k) for k in config.__slots__}}
    payload["cost"] = measure_cost(config)
    payload["cost_reference"] = measure_cost(dataclasses.replace(config, compiled_forecast=False))
    payload["synthetic"] = evaluate_synthetic(config, args.seed, args.n_throws, args.n_non_throws)
    payload["synthetic_validation"] = [
        _summary(evaluate_synthetic(config, seed, args.n_throws, args.n_non_throws))
        for seed in seeds
    ]
    mocap_dir = Path(args.mocap_dir)
    payload["real_throwaligned"] = evaluate_real(config, mocap_dir, "csv_throwaligned")
    others = {}
    for method in [
        m for m in ("chain", "arm", "grid", "closed_form", "joint") if m != config.forecast_method
    ]:
        other = dataclasses.replace(config, forecast_method=method)
        others[method] = {
            "cost": measure_cost(other),
            "synthetic": _summary(
                evaluate_synthetic(other, args.seed, args.n_throws, args.n_non_throws)
            ),
            "real_throwaligned": evaluate_real(other, mocap_dir, "csv_throwaligned"),
        }
    payload["other_methods"] = others
    variants = {
        "chain, one clock": dataclasses.replace(config, forecast_method="chain", chain_clocks=1),
        "chain, better of one/two clocks": dataclasses.replace(
            config, forecast_method="chain", chain_clocks=0
        ),
        "arm": dataclasses.replace(config, forecast_method="arm"),
    }
    payload["model_mismatch"] = {
        name: [
            evaluate_sequenced(variant, args.seed, args.n_throws, lag_s, ratio)
            for lag_s, ratio in ((0.0, 1.0), (0.01, 1.0), (0.02, 0.8))
        ]
        for name, variant in variants.items()
    }
    payload["rotation_check"] = {
        method: rotation_check(dataclasses.replace(config, forecast_method=method), mocap_dir)
        for method in dict.fromkeys((config.forecast_method, "arm", "grid"))
    }
    if args.also_body_frame:
        payload["real_body_frame_default_axis"] = evaluate_real(config, mocap_dir, "csv")
        payload["real_body_frame_learned_axis"] = evaluate_real(
            config, mocap_dir, "csv", learn_forward=True
        )
    for key in ("cost", "cost_reference"):
        cost = payload[key]
        kind = "compiled kernel" if cost["compiled_forecast"] else "numpy reference"
        print(
            f"cost at 240 Hz ({config.forecast_method}, {kind}): p50 {cost['p50_us']:.1f} us, "
            f"p99 {cost['p99_us']:.1f} us, max {cost['max_us']:.0f} us; frames without a "
            f"forecast p99 {cost['rules_only_p99_us']:.1f} us, max "
            f"{cost['rules_only_max_us']:.0f} us; forecast frames "
            f"({100 * cost['forecast_frame_share']:.1f} % of frames) p50 "
            f"{cost['forecast_frame_p50_us']:.0f} us, p99 {cost['forecast_frame_p99_us']:.0f} us, "
            f"max {cost['forecast_frame_max_us']:.0f} us (first forecasts p50 "
            f"{cost['first_forecast_frame_p50_us']:.0f} us, max "
            f"{cost['first_forecast_frame_max_us']:.0f} us; {cost['warm_frames']} warm frames p50 "
            f"{cost['warm_frame_p50_us']:.0f} us, max {cost['warm_frame_max_us']:.0f} us) "
            f"(budget 50 us: "
            f"{'met' if cost['meets_budget_every_frame'] else 'NOT met'} on every frame, "
            f"{'met' if cost['meets_budget_p99'] else 'NOT met'} at p99)"
        )
    for syn in [payload["synthetic"], *payload["synthetic_validation"]]:
        s, a = syn["speed_error"]["min_jerk"], syn["azimuth_error_deg"]["min_jerk"]
        sb, ab = syn["speed_error"]["baseline"], syn["azimuth_error_deg"]["baseline"]
        print(
            f"synthetic seed {syn['seed']}: detected once {100 * syn['detection_rate']:.0f} %, "
            f"pass {100 * syn['pass_rate_issue']:.0f} % (speed 15 %, azimuth 5 deg; target 90 %), "
            f"with lead >= 30 ms {100 * syn['pass_rate']:.0f} % ({syn['lead_limit']['n']}/"
            f"{syn['n_throws']} cannot be detected 30 ms ahead); false detections "
            f"{syn['false_detections'] or 'none'} on {syn['n_non_throws']} non-throws"
        )
        if s.get("n"):
            print(
                f"  lead median {1000 * syn['lead_s']['median']:.0f} ms, min "
                f"{1000 * syn['lead_s']['min']:.0f} ms, >= 30 ms on "
                f"{100 * syn['lead_s']['share_at_least_30ms']:.0f} %; |speed error| median "
                f"{100 * s['median_abs']:.0f} % p90 {100 * s['p90_abs']:.0f} % (baseline "
                f"{100 * sb['median_abs']:.0f} %); |azimuth error| median {a['median_abs']:.1f} "
                f"p90 {a['p90_abs']:.1f} deg (baseline {ab['median_abs']:.1f})"
            )
    print(f"re-forecasting (synthetic seed {payload['synthetic']['seed']}):")
    for row in payload["synthetic"]["refinement"]:
        print(
            f"  k={row['k']}: n {row['n']}, lead median {1000 * row['lead_median_s']:.0f} ms, "
            f"|speed error| median {100 * row['speed_error_median_abs']:.0f} %, |azimuth error| "
            f"median {row['azimuth_error_median_abs_deg']:.1f} deg, within both "
            f"{100 * row['within_targets']:.0f} %"
        )
    for method, figures in others.items():
        oc, osyn = figures["cost"], figures["synthetic"]
        real = figures["real_throwaligned"]
        print(
            f"{method} forecast: forecast frames p50 {oc['forecast_frame_p50_us']:.0f} us, p99 "
            f"{oc['p99_us']:.1f} us; synthetic pass {100 * osyn['pass_rate_issue']:.0f} % (lead "
            f">= 30 ms: {100 * osyn['pass_rate']:.0f} %), |speed error| median "
            f"{100 * osyn['speed_error']['min_jerk'].get('median_abs', math.nan):.0f} %"
            + ("" if real["skipped"] else f"; real {real['n_passed']}/{real['n']}")
        )
    print(
        "model mismatch (yaw and elbow start later than the shoulder; seed "
        f"{args.seed} operators): first forecast within 15 % / 5 deg"
    )
    for name, rows in payload["model_mismatch"].items():
        cells = ", ".join(
            f"lag {1000 * r['distal_lag_s']:.0f} ms x{r['distal_duration_ratio']:g}: "
            f"{100 * r['pass_rate_issue']:.0f} %"
            for r in rows
        )
        print(f"  {name}: {cells}")
    for method, check in payload["rotation_check"].items():
        if not check["skipped"]:
            print(
                f"rotation check ({method}): pitches turned {check['angle_deg']:.0f} deg, forecast "
                f"azimuth turn error max {check['max_abs_turn_error_deg']:.2f} deg"
            )
    for key in (
        "real_throwaligned",
        "real_body_frame_default_axis",
        "real_body_frame_learned_axis",
    ):
        if key in payload:
            _print_real(key, payload[key])
    write_json(args.json, payload)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m throwopt.benchmarks.detect`` (until ``throwopt bench`` dispatches here)."""
    parser = argparse.ArgumentParser(prog="throwopt bench detect", description=__doc__)
    add_arguments(parser)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
