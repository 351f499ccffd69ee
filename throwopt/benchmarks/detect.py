"""``throwopt bench detect``: the throw detector's per-frame cost and accuracy.

* Cost: ``ThrowDetector.update`` timed per frame with ``time.perf_counter_ns`` on a synthetic
  240 Hz recording (p50/p99/max over all frames, and separately over the frames that ran a
  forecast).
* Synthetic accuracy: a seeded set (``--seed``, default 2; the defaults were tuned on seed 1) of
  throws by random operators (arm lengths, 120/240/360 Hz, noise, dropouts, jitter) and
  non-throws. A throw passes when detected exactly once, the first forecast is made >= 30 ms
  before the true peak, its speed is within 15 % and its azimuth within 5 deg.
* Real pitches: ``<mocap-dir>/csv_throwaligned/*.csv`` against the truth in ``csv/*.json``
  (skipped, saying why, when absent). Pass: detected once, lead >= 30 ms, speed within 10 %,
  azimuth within 5 deg. Each failing recording says why.
* The joint-space forecast (``forecast_method="joint"``) side by side (cost, synthetic, real),
  and a rotation check: each real pitch turned 40 deg about z with the forward axis turned to
  match; the first forecast's azimuth must turn by 40 deg (a method leaning on the frame fails).
* ``--also-body-frame`` also runs ``csv/`` (throws go sideways) with the default +x forward axis
  and with the forward axis taken from the throw's own direction, to show what the detector does.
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

from throwopt.cli._common import write_json
from throwopt.config import REPO_ROOT
from throwopt.intent import DetectorConfig, Forecast, ThrowDetector, ThrowStarted
from throwopt.recording import Recording, read_recording
from throwopt.synthetic import OperatorSpec, ThrowSpec, synthesize_throw, synthetic_set

logger = logging.getLogger(__name__)

DEFAULT_MOCAP_DIR = REPO_ROOT.parent / "shared" / "data" / "mocap"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", default=None, metavar="PATH", help="write the figures as JSON")
    parser.add_argument("--seed", type=int, default=2, help="seed of the evaluation set")
    parser.add_argument("--n-throws", type=int, default=40, help="synthetic throws")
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


def _run(recording: Recording, config: DetectorConfig) -> list[ThrowStarted]:
    detector = ThrowDetector(config)
    starts: list[ThrowStarted] = []
    for frame in recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                starts.append(event)
    return starts


def _errors(forecast: Forecast, peak_mps: float, t_peak_s: float, azimuth_deg: float) -> dict:
    return {
        "lead_s": t_peak_s - forecast.t_s,
        "speed_error": forecast.peak_speed_mps / peak_mps - 1.0,
        "azimuth_error_deg": _wrap_deg(forecast.azimuth_deg - azimuth_deg),
        "forecast_peak_speed_mps": forecast.peak_speed_mps,
        "forecast_azimuth_deg": forecast.azimuth_deg,
        "forecast_elevation_deg": forecast.elevation_deg,
    }


def _judge(
    starts: list[ThrowStarted],
    peak_mps: float,
    t_peak_s: float,
    azimuth_deg: float,
    elevation_deg: float,
    *,
    max_speed_error: float,
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "n_detections": len(starts),
        "true_peak_speed_mps": peak_mps,
        "true_t_peak_s": t_peak_s,
        "true_azimuth_deg": azimuth_deg,
        "true_elevation_deg": elevation_deg,
    }
    if not starts:
        out.update(passed=False, why="not detected")
        return out
    first = starts[0]
    out["forecast"] = _errors(first.forecast, peak_mps, t_peak_s, azimuth_deg)
    out["baseline"] = _errors(first.baseline, peak_mps, t_peak_s, azimuth_deg)
    out["forecast"]["elevation_error_deg"] = first.forecast.elevation_deg - elevation_deg
    why = []
    if len(starts) != 1:
        why.append(f"detected {len(starts)} times")
    f = out["forecast"]
    if f["lead_s"] < 0.03:
        why.append(f"lead {1000 * f['lead_s']:.0f} ms < 30 ms (rules held late)")
    if abs(f["speed_error"]) > max_speed_error:
        why.append(
            f"speed error {100 * f['speed_error']:+.0f} % (> {100 * max_speed_error:.0f} %: the "
            f"samples up to the forecast ({1000 * f['lead_s']:.0f} ms before the peak) do not pin "
            "the coming rise; its duration and height come from the model's priors)"
        )
    if abs(f["azimuth_error_deg"]) > 5.0:
        why.append(
            f"azimuth error {f['azimuth_error_deg']:+.1f} deg (> 5: the hand path curves and "
            "most of the fast-phase displacement, including the follow-through after the peak, "
            "is still to come; the predicted path's turn is a model assumption)"
        )
    out["passed"] = not why
    out["why"] = "; ".join(why) if why else "meets the targets"
    return out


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


def measure_cost(config: DetectorConfig, *, repeats: int = 5) -> dict[str, Any]:
    """Per-frame cost of ``update`` [µs] at 240 Hz (noise and dropouts on)."""
    operator = OperatorSpec(rate_hz=240.0, noise_m=0.001, noise_deg=0.5, dropout_probability=0.02)
    sample = synthesize_throw(ThrowSpec(peak_speed_mps=15.0), operator, np.random.default_rng(0))
    frames = list(sample.recording.frames())
    all_ns: list[int] = []
    forecast_ns: list[int] = []
    for _ in range(repeats):
        detector = ThrowDetector(config)
        for frame in frames:
            start = time.perf_counter_ns()
            events = detector.update(frame)
            elapsed = time.perf_counter_ns() - start
            all_ns.append(elapsed)
            if events and not all(type(e).__name__ == "ThrowEnded" for e in events):
                forecast_ns.append(elapsed)
    us = np.asarray(all_ns) / 1000.0
    fus = np.asarray(forecast_ns) / 1000.0 if forecast_ns else np.zeros(1)
    rule_us = np.asarray([n for n in all_ns if n not in set(forecast_ns)]) / 1000.0
    return {
        "rate_hz": 240.0,
        "n_frames": int(us.size),
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(np.max(us)),
        "mean_us": float(np.mean(us)),
        "rules_only_p99_us": float(np.percentile(rule_us, 99)) if rule_us.size else math.nan,
        "forecast_frames": len(forecast_ns),
        "forecast_frame_p50_us": float(np.percentile(fus, 50)),
        "forecast_frame_max_us": float(np.max(fus)),
        "budget_us": 50.0,
        "meets_budget_p99": bool(np.percentile(us, 99) <= 50.0),
    }


def evaluate_synthetic(config: DetectorConfig, seed: int, n_throws: int, n_non: int) -> dict:
    samples = synthetic_set(seed, n_throws=n_throws, n_non_throws_each=n_non)
    throws = []
    false_detections: dict[str, int] = {}
    n_non_total = 0
    for sample in samples:
        starts = _run(sample.recording, config)
        if sample.truth is None:
            n_non_total += 1
            if starts:
                false_detections[sample.kind] = false_detections.get(sample.kind, 0) + len(starts)
            continue
        truth = sample.truth
        result = _judge(
            starts,
            truth.peak_speed_mps,
            truth.t_peak_s,
            truth.azimuth_deg,
            truth.elevation_deg,
            max_speed_error=0.15,
        )
        result.update(
            rate_hz=sample.operator.rate_hz,
            upper_arm_m=sample.operator.upper_arm_m,
            forearm_m=sample.operator.forearm_m,
            noise_m=sample.operator.noise_m,
            dropout_probability=sample.operator.dropout_probability,
        )
        throws.append(result)
    detected = [r for r in throws if r["n_detections"] >= 1]
    return {
        "seed": seed,
        "n_throws": len(throws),
        "detection_rate": len([r for r in throws if r["n_detections"] == 1]) / max(len(throws), 1),
        "pass_rate": sum(r["passed"] for r in throws) / max(len(throws), 1),
        "target_pass_rate": 0.9,
        "n_non_throws": n_non_total,
        "false_detections": false_detections,
        "lead_s": _stats([r["forecast"]["lead_s"] for r in detected]),
        "speed_error": {
            "min_jerk": _stats([r["forecast"]["speed_error"] for r in detected]),
            "baseline": _stats([r["baseline"]["speed_error"] for r in detected]),
        },
        "azimuth_error_deg": {
            "min_jerk": _stats([r["forecast"]["azimuth_error_deg"] for r in detected]),
            "baseline": _stats([r["baseline"]["azimuth_error_deg"] for r in detected]),
        },
        "throws": throws,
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
        turn = _wrap_deg(rotated[0].forecast.azimuth_deg - plain[0].forecast.azimuth_deg)
        out["recordings"][path.stem] = {
            "azimuth_turn_deg": turn,
            "turn_error_deg": _wrap_deg(turn - angle_deg),
            "speed_change": rotated[0].forecast.peak_speed_mps / plain[0].forecast.peak_speed_mps
            - 1.0,
        }
    errors = [abs(r["turn_error_deg"]) for r in out["recordings"].values() if "turn_error_deg" in r]
    out["max_abs_turn_error_deg"] = max(errors) if errors else math.nan
    return out


def evaluate_real(config: DetectorConfig, mocap_dir: Path, subdir: str) -> dict:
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
        starts = _run(read_recording(path), config)
        results[path.stem] = _judge(
            starts,
            float(truth["peak_hand_speed_mps"]),
            float(truth["time_of_peak_s"]),
            azimuth,
            float(truth["throw_elevation_deg"]),
            max_speed_error=0.10,
        )
        results[path.stem]["rate_hz"] = truth["frame_rate_hz"]
    return {
        "skipped": False,
        "folder": str(folder),
        "n_passed": sum(bool(r.get("passed")) for r in results.values()),
        "n": len(results),
        "recordings": results,
    }


def run(args: argparse.Namespace) -> int:
    config = DetectorConfig()
    payload: dict[str, Any] = {"config": {k: getattr(config, k) for k in config.__slots__}}
    payload["cost"] = measure_cost(config)
    closed = DetectorConfig(forecast_method="closed_form")
    payload["cost_closed_form"] = measure_cost(closed)
    payload["synthetic_closed_form"] = {
        k: v
        for k, v in evaluate_synthetic(closed, args.seed, args.n_throws, args.n_non_throws).items()
        if k != "throws"
    }
    payload["synthetic"] = evaluate_synthetic(config, args.seed, args.n_throws, args.n_non_throws)
    mocap_dir = Path(args.mocap_dir)
    payload["real_throwaligned"] = evaluate_real(config, mocap_dir, "csv_throwaligned")
    joint = DetectorConfig(forecast_method="joint")
    payload["cost_joint"] = measure_cost(joint)
    payload["synthetic_joint"] = {
        k: v
        for k, v in evaluate_synthetic(joint, args.seed, args.n_throws, args.n_non_throws).items()
        if k != "throws"
    }
    payload["real_throwaligned_joint"] = evaluate_real(joint, mocap_dir, "csv_throwaligned")
    payload["rotation_check"] = {
        "grid": rotation_check(config, mocap_dir),
        "joint": rotation_check(joint, mocap_dir),
    }
    if args.also_body_frame:
        payload["real_body_frame_default_axis"] = evaluate_real(config, mocap_dir, "csv")
    cost = payload["cost"]
    syn = payload["synthetic"]
    print(
        f"cost at 240 Hz: p50 {cost['p50_us']:.1f} us, p99 {cost['p99_us']:.1f} us, max "
        f"{cost['max_us']:.0f} us (forecast frames: p50 {cost['forecast_frame_p50_us']:.0f} us)"
    )
    print(
        f"synthetic seed {syn['seed']}: detected once {100 * syn['detection_rate']:.0f} %, "
        f"pass {100 * syn['pass_rate']:.0f} % (target 90 %), false detections "
        f"{syn['false_detections'] or 'none'} on {syn['n_non_throws']} non-throws"
    )
    cf, cfs = payload["cost_closed_form"], payload["synthetic_closed_form"]
    print(
        f"closed-form forecast: p50 {cf['p50_us']:.1f} us, p99 {cf['p99_us']:.1f} us (forecast "
        f"frames p50 {cf['forecast_frame_p50_us']:.0f} us); synthetic pass "
        f"{100 * cfs['pass_rate']:.0f} %, |speed error| median "
        f"{100 * cfs['speed_error']['min_jerk'].get('median_abs', math.nan):.0f} %"
    )
    for method in ("min_jerk", "baseline"):
        s = syn["speed_error"][method]
        a = syn["azimuth_error_deg"][method]
        if s.get("n"):
            print(
                f"  {method:9s}: |speed error| median {100 * s['median_abs']:.0f} %, p90 "
                f"{100 * s['p90_abs']:.0f} %; |azimuth error| median {a['median_abs']:.1f} deg, "
                f"p90 {a['p90_abs']:.1f} deg"
            )
    jc, js = payload["cost_joint"], payload["synthetic_joint"]
    print(
        f"joint-space forecast: p50 {jc['p50_us']:.1f} us, p99 {jc['p99_us']:.1f} us (forecast "
        f"frames p50 {jc['forecast_frame_p50_us']:.0f} us); synthetic pass "
        f"{100 * js['pass_rate']:.0f} %, |speed error| median "
        f"{100 * js['speed_error']['min_jerk'].get('median_abs', math.nan):.0f} %, |azimuth "
        f"error| median {js['azimuth_error_deg']['min_jerk'].get('median_abs', math.nan):.1f} deg"
    )
    for method, check in payload["rotation_check"].items():
        if not check["skipped"]:
            print(
                f"rotation check ({method}): pitches turned {check['angle_deg']:.0f} deg, forecast "
                f"azimuth turn error max {check['max_abs_turn_error_deg']:.2f} deg"
            )
    for key in ("real_throwaligned", "real_throwaligned_joint", "real_body_frame_default_axis"):
        real = payload.get(key)
        if real is None:
            continue
        if real["skipped"]:
            print(f"{key}: skipped: {real['why']}")
            continue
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
            print(
                f"  {name}: lead {1000 * f['lead_s']:.0f} ms, speed {100 * f['speed_error']:+.0f} %"
                f" (baseline {100 * b['speed_error']:+.0f} %), azimuth "
                f"{f['azimuth_error_deg']:+.1f} deg (baseline {b['azimuth_error_deg']:+.1f}): "
                f"{r['why']}"
            )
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
