"""``throwopt calibrate RECORDING.csv [RECORDING.csv ...] --out PROFILE.json [--json REPORT.json]``:
one operator's profile from their recordings (:mod:`throwopt.operator.calibrate`; the profile
format: ``docs/calibration.md``).

The first recording starts with the arm hanging still; together the recordings hold at least
``--min-throws`` practice throws. ``--json`` writes what the profile was fitted on: the still
arm's length, each recording's segment lengths, each practice throw's measurements and the
motions left out. :func:`add_profile_argument` and :func:`load_profile` give the other commands
their ``--profile PROFILE.json``.
"""

from __future__ import annotations

import argparse

from throwopt.jsonio import check_output_path, write_json
from throwopt.operator.calibrate import CalibrationSettings, fit
from throwopt.operator.profile import OperatorProfile, read_profile, write_profile
from throwopt.operator.recording import read_recording
from throwopt.options import positive_int

__all__ = ["add_parser", "add_profile_argument", "load_profile", "run"]


def add_profile_argument(parser: argparse.ArgumentParser) -> None:
    """``--profile PROFILE.json``: an operator's profile from ``throwopt calibrate``."""
    parser.add_argument(
        "--profile",
        default=None,
        metavar="PROFILE.json",
        help="the operator's profile (throwopt calibrate): their forward direction, detector "
        "settings and speed range (default: none, the defaults)",
    )


def load_profile(args: argparse.Namespace) -> OperatorProfile | None:
    """The ``--profile`` of ``args`` read, or None without one."""
    path = getattr(args, "profile", None)
    return None if path is None else read_profile(path)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate", help="fit one operator's profile to their practice throws"
    )
    parser.add_argument(
        "recordings",
        nargs="+",
        metavar="RECORDING.csv",
        help="one person's recordings; the first starts with the arm hanging still",
    )
    parser.add_argument("--out", required=True, metavar="PROFILE.json", help="the profile")
    parser.add_argument(
        "--json", default=None, metavar="REPORT.json", help="write what it was fitted on"
    )
    parser.add_argument(
        "--min-throws",
        type=positive_int,
        default=CalibrationSettings().min_throws,
        help=f"fewest practice throws (default {CalibrationSettings().min_throws})",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_output_path(args.out, what="--out")
    recordings = [read_recording(path) for path in args.recordings]
    result = fit(recordings, settings=CalibrationSettings(min_throws=args.min_throws))
    profile = result.profile
    write_profile(args.out, profile)
    print(
        f"{len(recordings)} recording(s), still arm {result.still_s:.2f} s: upper arm "
        f"{profile.upper_arm_m:.3f} m, forearm {profile.forearm_m:.3f} m, forward "
        f"{profile.forward_azimuth_deg:+.1f} deg"
    )
    print(
        f"  {profile.throw_count} practice throws, {profile.min_hand_speed_mps:.1f}-"
        f"{profile.max_hand_speed_mps:.1f} m/s; {len(result.rejected)} other motion(s) left out"
    )
    if result.model is not None:
        kept = next(t for t in result.model.trials if t[3])
        print(f"  forecast model: {kept[0]} (held-out practice score {kept[1]:.2f})")
    for key, value in profile.detector.items():
        print(
            f"  detector.{key} = {value:.4g}"
            if isinstance(value, float)
            else f"  detector.{key} = {value}"
        )
    print(f"  profile: {args.out}")
    write_json(args.json, result.to_json())
    return 0
