"""``throwopt bench detect``: the detector on the real pitches, and the rotation check.

* Real pitches: ``<mocap-dir>/csv_throwaligned/*.csv`` against the truth in ``csv/*.json``
  (skipped, saying why, when absent): :func:`evaluate_real`. Pass: detected once, lead >= 30 ms,
  speed within 10 %, azimuth within 5 deg; ``n_within_25pct_10deg_30ms`` counts those within
  25 % and 10 deg with the same lead. Each failing recording says why, with what the hand
  and elbow were doing 30 ms before the peak (read from the whole recording: the latest
  admissible moment, :func:`motion_context`).
* The rotation check (:func:`rotation_check`): each real pitch turned 40 deg about z with the
  forward axis turned to match; the first forecast's azimuth must turn by 40 deg (a method
  leaning on the frame fails).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.benchmarks.detect_accuracy import judge, run_detector, wrap_deg
from throwopt.operator.config import DetectorConfig
from throwopt.operator.handpeak import _centred_speed, hand_motion
from throwopt.operator.recording import Recording, read_recording
from throwopt.operator.retarget import learn_forward_azimuth_deg

logger = logging.getLogger(__name__)

__all__ = ["evaluate_real", "motion_context", "rotate_recording", "rotation_check"]


def motion_context(recording: Recording, t_peak_s: float, fast_phase_s: tuple) -> dict:
    """What the hand and elbow were doing 30 ms before the peak (the latest moment a forecast
    may be made), read from the whole recording (centred estimates, not causal): the speed as a
    fraction of the peak, the velocity's azimuth relative to the fast-phase displacement, and
    the elbow extension since its largest flexion of the preceding 0.25 s."""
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
        "velocity_azimuth_off_fast_phase_deg": wrap_deg(v_az - chord_az),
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
        plain = run_detector(recording, config)
        rotated = run_detector(rotate_recording(recording, angle_deg), turned)
        if not plain or not rotated:
            out["recordings"][path.stem] = {"why": "not detected in both"}
            continue
        turn = wrap_deg(rotated[0].start.forecast.azimuth_deg - plain[0].start.forecast.azimuth_deg)
        out["recordings"][path.stem] = {
            "azimuth_turn_deg": turn,
            "turn_error_deg": wrap_deg(turn - angle_deg),
            "speed_change": rotated[0].start.forecast.peak_speed_mps
            / plain[0].start.forecast.peak_speed_mps
            - 1.0,
        }
    errors = [abs(r["turn_error_deg"]) for r in out["recordings"].values() if "turn_error_deg" in r]
    out["max_abs_turn_error_deg"] = max(errors) if errors else math.nan
    return out


def _within_wide(result: dict) -> bool:
    """Detected once, the first forecast >= 30 ms ahead, within 25 % and 10 deg (the real
    pitches' bar)."""
    forecast = result.get("forecast")
    return bool(
        forecast is not None
        and result.get("n_detections") == 1
        and forecast["lead_s"] >= 0.03
        and abs(forecast["speed_error"]) <= 0.25
        and abs(forecast["azimuth_error_deg"]) <= 10.0
    )


def evaluate_real(
    config: DetectorConfig, mocap_dir: Path, subdir: str, *, learn_forward: bool = False
) -> dict:
    """The real pitches in ``mocap_dir/subdir`` (``learn_forward``: each recording's forward
    axis learned from its first still second instead of ``config.forward_azimuth_deg``)."""
    folder = mocap_dir / subdir
    if not folder.is_dir():
        why = f"{folder} is absent (the real pitches are read in place from the shared data folder, shared/data/mocap, or --mocap-dir; they are not copied into the repository)"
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
        results[path.stem] = judge(
            run_detector(recording, used),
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
        "n_within_25pct_10deg_30ms": sum(_within_wide(r) for r in results.values()),
        "n": len(results),
        "recordings": results,
    }
