"""``throwopt synthesize --family FAMILY --out RECORDING.csv``: one synthetic operator's throws
as a recording, for the programs that read recordings (``teleop --source recording``,
``simulate``, ``detect``, ``calibrate``, ``bridge``).

The operator is operator ``--operator`` of ``--family`` in the set of ``--seed``
(:func:`throwopt.operator.synthetic_families.session_recording`; the families and their
parameters: ``docs/forecast.md``). Seeds 9000-9999 are the ones ``throwopt bench detect``
judges on: an operator the detector was not tuned on. ``--json`` writes what the hand did in
each throw (peak speed, its time, direction), to judge a run against.
"""

from __future__ import annotations

import argparse
import dataclasses

from throwopt.errors import ConfigError
from throwopt.jsonio import check_output_path, write_json
from throwopt.operator.recording import write_recording
from throwopt.operator.synthetic_families import FAMILIES, session_recording
from throwopt.options import option_type, positive_int

__all__ = ["add_parser", "run"]

_non_negative_int = option_type(int, lambda v: v >= 0, ">= 0", "an integer")
_still_s = option_type(float, lambda v: 0.0 <= v <= 10.0, "0-10 s", "a time [s]")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "synthesize", help="a synthetic operator's throws as a recording CSV"
    )
    parser.add_argument(
        "--family",
        default="mixed",
        help=f"operator family, one of {', '.join(FAMILIES)} (default mixed)",
    )
    parser.add_argument(
        "--seed", type=_non_negative_int, default=9000, help="the family set's seed (9000)"
    )
    parser.add_argument(
        "--operator", type=_non_negative_int, default=0, help="which operator of the set (0)"
    )
    parser.add_argument("--throws", type=positive_int, default=6, help="throws (default 6)")
    parser.add_argument(
        "--still-s",
        type=_still_s,
        default=None,
        help="the hanging arm before the first throw [s] (default: the operator's, 1 s)",
    )
    parser.add_argument("--out", required=True, metavar="RECORDING.csv", help="the recording")
    parser.add_argument(
        "--json", default=None, metavar="TRUTH.json", help="write each throw's truth"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.family not in FAMILIES:
        raise ConfigError(f"--family {args.family!r}: expected one of {', '.join(FAMILIES)}")
    check_output_path(args.out, what="--out")
    session = session_recording(
        args.family, args.seed, args.operator, args.throws, first_still_s=args.still_s
    )
    write_recording(args.out, session.recording)
    person = session.person
    low, high = person.speed_range_mps
    print(
        f"{args.family} operator {args.operator} of seed {args.seed}: upper arm "
        f"{person.operator.upper_arm_m:.3f} m, forearm {person.operator.forearm_m:.3f} m, "
        f"{session.recording.rate_hz:.0f} Hz, {low:.1f}-{high:.1f} m/s"
    )
    for k, truth in enumerate(session.truths):
        print(
            f"  throw {k + 1}: peak {truth.peak_speed_mps:5.2f} m/s at {truth.t_peak_s:6.3f} s, "
            f"azimuth {truth.azimuth_deg:+6.1f} deg, elevation {truth.elevation_deg:+6.1f} deg"
        )
    print(f"  {len(session.recording)} frames, {session.recording.duration_s:.1f} s: {args.out}")
    write_json(
        args.json,
        {
            "family": args.family,
            "seed": args.seed,
            "operator": args.operator,
            "operator_spec": dataclasses.asdict(person.operator),
            "style": dataclasses.asdict(person.style),
            "speed_range_mps": list(person.speed_range_mps),
            "throws": [dataclasses.asdict(t) for t in session.truths],
        },
    )
    return 0
