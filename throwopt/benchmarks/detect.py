"""``throwopt bench detect``: the throw detector's per-frame cost and accuracy.

* Cost: ``ThrowDetector.update`` timed per frame with ``time.perf_counter_ns`` on a synthetic
  240 Hz recording (p50/p99/max over all frames, over the frames without a forecast, and the
  cost of the frames that ran a forecast, which are few: the first forecast and
  ``max_refits`` refits per throw, also split into first-forecast and refit frames, and the
  frames that warmed the kernel just before a first forecast), with the
  compiled forecast kernel (``cost``, the default) and with the numpy reference
  (``cost_reference``, ``compiled_forecast=False``), in wall and thread CPU time; and the
  thread CPU time on one throw of each operator family (``cost_families``: other rates and
  forecast paths, with the frames over the budget counted by the numpy fallback they ran).
* Synthetic accuracy: a seeded set (``--seed``, default 2) of throws by random operators (arm
  lengths, 120/240/360 Hz, noise, dropouts, jitter) and non-throws, plus the same figures on
  ``--validation-seeds`` (default 11,12,13; the defaults were tuned on seeds 1, 5 and 6 only).
  A throw passes the targets (``pass_rate_issue``) when it is detected exactly once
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
* The other forecasts (``"arm"``, the chain's fallback; ``"grid"``, the fallback of both) side
  by side (cost, synthetic, real), and a rotation check: each real pitch turned 40 deg about z
  with the forward axis turned to match; the first forecast's azimuth must turn by 40 deg (a
  method leaning on the frame fails).
* Model mismatch: the default generator moves all four joints on one clock, the model of the
  default forecast. ``model_mismatch`` repeats the seed's operators with the yaw and elbow
  starting 10 or 20 ms after the shoulder (``ThrowSpec.distal_lag_s``), for the one-clock
  chain, the chain that picks one or two clocks, and the swing-twist arm forecast.
* Operator families (``operator_families`` in the JSON,
  :mod:`throwopt.benchmarks.detect_families`): per family of
  :mod:`throwopt.operator.synthetic_families` and over all of them, without and with each
  operator's calibration from their practice throws: the share detected once with a first
  forecast within 15 % / 5 deg and within 10 % / 3 deg at least 30 ms before the hand's peak
  (half the onset-to-peak time when that is shorter), the lead (median, p10), and false
  detections on each kind of non-throw. Operators from ``--family-seed`` (9000-9999: nothing is
  tuned on these).
* ``--also-body-frame`` also runs ``csv/`` (throws go sideways, +77..+144 deg) with the default
  +x forward axis and with the forward axis learned at calibration
  (:func:`throwopt.operator.retarget.learn_forward_azimuth_deg`, the first still second).

The pieces: :mod:`throwopt.benchmarks.detect_cost`, :mod:`throwopt.benchmarks.detect_accuracy`
(synthetic), :mod:`throwopt.benchmarks.detect_real` (real pitches, rotation check) and
:mod:`throwopt.benchmarks.detect_families` (operator families) and
:mod:`throwopt.benchmarks.detect_report` (the printout).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path
from typing import Any

from throwopt.benchmarks.detect_accuracy import evaluate_sequenced, evaluate_synthetic
from throwopt.benchmarks.detect_cost import measure_cost, measure_family_cost
from throwopt.benchmarks.detect_families import FAMILY_SEEDS, evaluate_families
from throwopt.benchmarks.detect_real import evaluate_real, rotation_check
from throwopt.benchmarks.detect_report import print_families, print_report
from throwopt.errors import ThrowoptError
from throwopt.jsonio import write_json
from throwopt.operator.config import FORECAST_METHODS, DetectorConfig
from throwopt.operator.recording import DEFAULT_MOCAP_DIR
from throwopt.operator.synthetic_families import FAMILIES
from throwopt.options import non_negative_int, positive_int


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
        help="folder with csv_throwaligned/ and csv/ (default: the shared data folder beside the checkout, shared/data/mocap)",
    )
    parser.add_argument(
        "--also-body-frame", action="store_true", help="also run the sideways csv/ pitches"
    )
    parser.add_argument(
        "--families",
        default=",".join(FAMILIES),
        help="operator families of the per-family table, comma-separated ('' for none)",
    )
    parser.add_argument(
        "--family-seed",
        type=non_negative_int,
        default=FAMILY_SEEDS.start,
        help=f"seed of the family operators ({FAMILY_SEEDS.start}-{FAMILY_SEEDS.stop - 1}; "
        f"tuning uses seeds below {FAMILY_SEEDS.start})",
    )
    parser.add_argument(
        "--family-operators", type=positive_int, default=5, help="operators per family"
    )
    parser.add_argument(
        "--family-throws", type=positive_int, default=5, help="judged throws per operator"
    )
    parser.add_argument(
        "--practice-throws",
        type=positive_int,
        default=5,
        help="practice throws per operator, for the calibration",
    )
    parser.add_argument(
        "--family-non-throws",
        type=non_negative_int,
        default=3,
        help="non-throws of each kind by mixed-family operators",
    )
    parser.add_argument("--no-calibration", action="store_true", help="skip the calibrated rows")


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


def _parse_families(text: str) -> list[str]:
    families = [x.strip() for x in text.split(",") if x.strip()]
    unknown = [f for f in families if f not in FAMILIES]
    if unknown:
        raise ThrowoptError(
            f"--families {text!r}: unknown {', '.join(unknown)}; expected some of "
            f"{', '.join(FAMILIES)}"
        )
    return families


def run(args: argparse.Namespace) -> int:
    config = DetectorConfig()
    seeds = _parse_seeds(args.validation_seeds)
    families = _parse_families(args.families)
    if args.family_seed not in FAMILY_SEEDS:
        raise ThrowoptError(
            f"--family-seed {args.family_seed}: expected {FAMILY_SEEDS.start}-"
            f"{FAMILY_SEEDS.stop - 1} (tuning uses seeds below {FAMILY_SEEDS.start})"
        )
    payload: dict[str, Any] = {"config": {k: getattr(config, k) for k in config.__slots__}}
    payload["cost"] = measure_cost(config)
    payload["cost_reference"] = measure_cost(dataclasses.replace(config, compiled_forecast=False))
    payload["cost_families"] = measure_family_cost(config, seed=args.family_seed)
    payload["synthetic"] = evaluate_synthetic(config, args.seed, args.n_throws, args.n_non_throws)
    payload["synthetic_validation"] = [
        _summary(evaluate_synthetic(config, seed, args.n_throws, args.n_non_throws))
        for seed in seeds
    ]
    mocap_dir = Path(args.mocap_dir)
    payload["real_throwaligned"] = evaluate_real(config, mocap_dir, "csv_throwaligned")
    others = {}
    for method in [m for m in FORECAST_METHODS if m != config.forecast_method]:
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
    if families:
        payload["operator_families"] = evaluate_families(
            config,
            seed=args.family_seed,
            families=families,
            n_operators=args.family_operators,
            n_throws=args.family_throws,
            practice_throws=args.practice_throws,
            n_non_throws_each=args.family_non_throws,
            use_calibration=not args.no_calibration,
        )
    print_report(payload, config, args.seed)
    if families:
        print_families(payload["operator_families"])
    write_json(args.json, payload)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m throwopt.benchmarks.detect``: the same as ``throwopt bench detect``."""
    parser = argparse.ArgumentParser(prog="throwopt bench detect", description=__doc__)
    add_arguments(parser)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
