"""``throwopt bench detect``: the detector on families of operators it was not tuned on, without
and with a calibration of each operator, and on everyday motions that must not trigger.

* Operators: for each family of :mod:`throwopt.operator.synthetic_families` (and its ``mixed``
  family: many styles and sizes), ``n_operators`` operators drawn from seeds
  :data:`FAMILY_SEEDS` (default 9000; nothing in the project is tuned on these: tuning uses
  seeds below 9000). Each operator throws ``practice_throws`` practice throws (the first
  recording starting with the still hanging arm), then ``n_throws`` throws that are judged.
* A throw passes a bar when it is detected exactly once and the first forecast is within the
  bar (15 % / 5 deg, or 10 % / 3 deg: peak hand speed relative error, azimuth) and was made at
  least the required lead before the hand's true peak: 30 ms, or half the time from the onset
  to the peak when that is shorter (onset: the last moment before the peak at which the hand's
  speed is at most 10 % of its peak, read from the noise-free path at 2 kHz).
* Without calibration: the detector's defaults. With calibration: the operator's practice
  recordings go to ``throwopt.operator.profile.calibrate`` (or
  ``throwopt.operator.calibrate.calibrate``) and the detector runs with the profile's
  ``detector_config()``; while neither exists the calibrated rows say so and are skipped. An
  operator whose calibration is refused counts as failing on all of their throws (the reason
  is kept).
* Non-throws: every kind (:data:`~throwopt.operator.synthetic_specs.ALL_NON_THROW_KINDS`) by
  ``mixed`` operators with the defaults, and, with calibration, one of each kind by every
  calibrated ``mixed`` operator with their own profile; any detection is a false one.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from throwopt.benchmarks.detect_accuracy import Detection, judge_synthetic, run_detector
from throwopt.errors import ThrowoptError
from throwopt.operator.config import DetectorConfig
from throwopt.operator.recording import Recording
from throwopt.operator.synthetic_families import (
    FAMILIES,
    NON_THROW_STREAM,
    FamilyOperator,
    draw_operator,
    family_non_throws,
    operator_rng,
    practice_session,
    throws_of,
)
from throwopt.operator.synthetic_non_throws import synthesize_non_throw
from throwopt.operator.synthetic_specs import ALL_NON_THROW_KINDS, ThrowTruth

logger = logging.getLogger(__name__)

__all__ = [
    "BARS",
    "FAMILY_SEEDS",
    "evaluate_families",
    "judge_family_throw",
    "load_calibrate",
    "required_lead_s",
]

#: The seeds the benchmark draws its operators from (tuning uses seeds below 9000).
FAMILY_SEEDS = range(9000, 10000)
#: The bars: name -> (largest relative speed error, largest azimuth error [deg]).
BARS = {"within_15pct_5deg": (0.15, 5.0), "within_10pct_3deg": (0.10, 3.0)}
#: The lead a first forecast needs [s] (or half the onset-to-peak time when shorter).
LEAD_S = 0.03
#: Speed bands of the per-band shares [m/s].
SPEED_BANDS = ((3.0, 6.0), (6.0, 10.0), (10.0, 14.0), (14.0, 18.0))

Calibrate = Callable[[Sequence[Recording]], Any]


def load_calibrate() -> Calibrate | None:
    """The calibration, ``calibrate(recordings) -> OperatorProfile``, or None while the project
    has none."""
    try:
        from throwopt.operator.profile import calibrate  # type: ignore[attr-defined]
    except ImportError:
        try:
            from throwopt.operator.calibrate import calibrate
        except ImportError:
            return None
    return calibrate  # type: ignore[no-any-return]


def required_lead_s(truth: ThrowTruth) -> float:
    """The lead [s] a first forecast needs: 30 ms, or half the onset-to-peak time if shorter."""
    return min(LEAD_S, 0.5 * (truth.t_peak_s - truth.t_onset_s))


def judge_family_throw(found: list[Detection], truth: ThrowTruth) -> dict[str, Any]:
    """:func:`~throwopt.benchmarks.detect_accuracy.judge_synthetic`'s errors, and whether the
    throw passes each of :data:`BARS` with the required lead (the module docstring)."""
    out = judge_synthetic(found, truth)
    need = required_lead_s(truth)
    out["required_lead_s"] = need
    out["onset_to_peak_s"] = truth.t_peak_s - truth.t_onset_s
    forecast = out.get("forecast")
    for bar, (max_speed, max_azimuth) in BARS.items():
        out[bar] = bool(
            forecast is not None
            and len(found) == 1
            and forecast["lead_s"] >= need
            and abs(forecast["speed_error"]) <= max_speed
            and abs(forecast["azimuth_error_deg"]) <= max_azimuth
        )
    return out


def _share(values: list[bool]) -> float:
    return float(np.mean(values)) if values else math.nan


def _row(throws: list[dict[str, Any]]) -> dict[str, Any]:
    """One row of the table: shares, lead, errors, per speed band and frame rate."""
    detected = [r for r in throws if "forecast" in r]
    leads = np.asarray([r["forecast"]["lead_s"] for r in detected], dtype=float)
    speed = np.abs([r["forecast"]["speed_error"] for r in detected])
    azimuth = np.abs([r["forecast"]["azimuth_error_deg"] for r in detected])
    row: dict[str, Any] = {
        "n_throws": len(throws),
        "detected_once": _share([r["n_detections"] == 1 for r in throws]),
        "missed": sum(r["n_detections"] == 0 for r in throws),
        "detected_more_than_once": sum(r["n_detections"] > 1 for r in throws),
        **{bar: _share([r[bar] for r in throws]) for bar in BARS},
        "lead_s": {
            "n": int(leads.size),
            "median": float(np.median(leads)) if leads.size else math.nan,
            "p10": float(np.percentile(leads, 10)) if leads.size else math.nan,
        },
        "speed_error_median_abs": float(np.median(speed)) if speed.size else math.nan,
        "azimuth_error_median_abs_deg": float(np.median(azimuth)) if azimuth.size else math.nan,
    }
    row["by_speed_band"] = {
        f"{low:g}-{high:g} m/s": {
            "n": len(band),
            "within_15pct_5deg": _share([r["within_15pct_5deg"] for r in band]),
        }
        for low, high in SPEED_BANDS
        if (band := [r for r in throws if low <= r["requested_speed_mps"] < high + 1e-9])
    }
    row["by_rate_hz"] = {
        f"{rate:g}": _share([r["within_15pct_5deg"] for r in throws if r["rate_hz"] == rate])
        for rate in sorted({r["rate_hz"] for r in throws})
    }
    return row


def _judge_all(person: FamilyOperator, throws: list, config: DetectorConfig) -> list[dict]:
    out = []
    for made in throws:
        result = judge_family_throw(run_detector(made.recording, config), made.truth)
        result.update(
            requested_speed_mps=made.throw.peak_speed_mps,
            rate_hz=person.operator.rate_hz,
            upper_arm_m=person.operator.upper_arm_m,
            forearm_m=person.operator.forearm_m,
        )
        out.append(result)
    return out


def _failed(throws: list, reason: str) -> list[dict]:
    """Throws of an operator whose calibration was refused: each fails every bar."""
    return [
        {
            "n_detections": 0,
            "why": f"calibration refused: {reason}",
            "requested_speed_mps": made.throw.peak_speed_mps,
            "rate_hz": made.operator.rate_hz,
            **dict.fromkeys(BARS, False),
        }
        for made in throws
    ]


def _false_detections(samples: list, configs: list[DetectorConfig]) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for sample, config in zip(samples, configs, strict=True):
        entry = out.setdefault(sample.kind, {"n": 0, "false_detections": 0, "recordings_fired": 0})
        found = run_detector(sample.recording, config)
        entry["n"] += 1
        entry["false_detections"] += len(found)
        entry["recordings_fired"] += bool(found)
    return out


def evaluate_families(
    config: DetectorConfig,
    *,
    seed: int = FAMILY_SEEDS.start,
    families: Sequence[str] = FAMILIES,
    n_operators: int = 5,
    n_throws: int = 5,
    practice_throws: int = 5,
    n_non_throws_each: int = 3,
    calibrate: Calibrate | None = None,
    use_calibration: bool = True,
) -> dict[str, Any]:
    """The per-family table (the module docstring). ``calibrate``: the calibration to use
    (default: :func:`load_calibrate`'s).

    Raises:
        ThrowoptError: ``seed`` outside :data:`FAMILY_SEEDS`, or an unknown family.
    """
    if seed not in FAMILY_SEEDS:
        raise ThrowoptError(
            f"--family-seed {seed}: the benchmark's operators come from seeds "
            f"{FAMILY_SEEDS.start}-{FAMILY_SEEDS.stop - 1} (tuning uses seeds below "
            f"{FAMILY_SEEDS.start})"
        )
    unknown = [f for f in families if f not in FAMILIES]
    if unknown:
        raise ThrowoptError(f"--families: unknown {unknown}; expected some of {FAMILIES}")
    if calibrate is None and use_calibration:
        calibrate = load_calibrate()
    skipped = None
    if not use_calibration:
        skipped = "skipped: calibration not asked for"
    elif calibrate is None:
        skipped = "skipped: calibration not available"
    rows: dict[str, Any] = {}
    calibrated_mixed: list[tuple[FamilyOperator, DetectorConfig]] = []
    all_plain: list[dict] = []
    all_calibrated: list[dict] = []
    for family in families:
        plain: list[dict] = []
        tuned: list[dict] = []
        failures: list[str] = []
        for index in range(n_operators):
            rng = operator_rng(family, seed, index)
            person = draw_operator(family, rng)
            practice = practice_session(person, rng, practice_throws)
            throws = throws_of(person, rng, n_throws)
            plain += _judge_all(person, throws, config)
            if skipped is not None or calibrate is None:
                continue
            try:
                profile = calibrate([p.recording for p in practice])
                own = profile.detector_config(config)
            except Exception as exc:  # refused or crashed: reported, the table goes on
                failures.append(f"operator {index}: {type(exc).__name__}: {exc}")
                tuned += _failed(throws, str(exc))
                continue
            tuned += _judge_all(person, throws, own)
            if family == "mixed":
                calibrated_mixed.append((person, own))
        rows[family] = {"uncalibrated": _row(plain), "throws": plain}
        if skipped is None:
            rows[family]["calibrated"] = {**_row(tuned), "calibration_failures": failures}
            rows[family]["calibrated_throws"] = tuned
        else:
            rows[family]["calibrated"] = {"skipped": skipped}
        all_plain += plain
        all_calibrated += tuned
    non_throws = family_non_throws(seed, n_each=n_non_throws_each)
    out: dict[str, Any] = {
        "seed": seed,
        "seed_range": [FAMILY_SEEDS.start, FAMILY_SEEDS.stop - 1],
        "n_operators": n_operators,
        "n_throws_each": n_throws,
        "practice_throws": practice_throws,
        "required_lead": f"{1000 * LEAD_S:.0f} ms, or half the onset-to-peak time if shorter",
        "bars": {bar: {"speed": s, "azimuth_deg": a} for bar, (s, a) in BARS.items()},
        "target_share": 0.9,
        "families": rows,
        "all_families": {"uncalibrated": _row(all_plain)},
        "non_throws": {
            "uncalibrated": _false_detections(non_throws, [config] * len(non_throws)),
        },
    }
    if skipped is None:
        out["all_families"]["calibrated"] = _row(all_calibrated)
        samples, configs = [], []
        for k, (person, own) in enumerate(calibrated_mixed):
            rng = np.random.default_rng([seed, NON_THROW_STREAM + 1, k])
            for kind in ALL_NON_THROW_KINDS:
                samples.append(synthesize_non_throw(kind, person.operator, rng, style=person.style))
                configs.append(own)
        out["non_throws"]["calibrated"] = (
            _false_detections(samples, configs)
            if samples
            else {"skipped": "no calibrated operator of the mixed family"}
        )
    else:
        out["all_families"]["calibrated"] = {"skipped": skipped}
        out["non_throws"]["calibrated"] = {"skipped": skipped}
    return out
