"""``throwopt detect RECORDING.csv``: retargeting and the throw detector over one recording.

Writes (``--json OUT``) exactly::

    {"throws": [{"t_start_s", "t_end_s",
                 "forecast": {"t_s", "peak_speed_mps", "azimuth_deg", "elevation_deg"},
                 "actual": {"peak_speed_mps", "t_peak_s", "azimuth_deg", "elevation_deg"},
                 "forecast_t_peak_s", "refinements": [...], "baseline": {...},
                 "end_reason"}]}

``t_start_s`` is when the four start rules held; ``forecast`` is the first forecast (the one a
plan would be made from), made at ``forecast.t_s`` (at or shortly after the start: it waits up to
``first_forecast_max_delay_s`` for the elbow to begin extending); ``refinements`` lists the
later ones and ``baseline`` the constant-acceleration forecast made at the same moment as the
first. ``actual`` is what the hand really did around the throw, read from the whole recording
afterwards (:func:`throwopt.operator.handpeak.hand_motion`): its peak speed between the start and
the end, and the direction of its displacement over the fast phase (the contiguous interval
around the peak with speed >= half the peak).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any

from throwopt.cli.calibrate import add_profile_argument, load_profile
from throwopt.jsonio import write_json
from throwopt.operator.config import FORECAST_METHODS, DetectorConfig
from throwopt.operator.events import ThrowEnded, ThrowStarted
from throwopt.operator.forecast import Forecast
from throwopt.operator.handpeak import hand_motion
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import Recording, read_recording
from throwopt.operator.retarget import learn_forward_azimuth_deg
from throwopt.options import finite_float


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("detect", help="detect throws and forecast them in a recording")
    parser.add_argument(
        "recording", help="CSV recording (the recording format: the README's Contracts)"
    )
    parser.add_argument("--json", default=None, metavar="PATH", help="write the result as JSON")
    parser.add_argument(
        "--forward-azimuth-deg",
        type=finite_float,
        default=None,
        help="the operator's forward direction in the recording frame [deg] (default 0 = +x)",
    )
    parser.add_argument(
        "--learn-forward",
        action="store_true",
        help="learn the forward direction from the first still second (arm hanging)",
    )
    parser.add_argument(
        "--min-start-speed-mps", type=float, default=None, help="start rule 2 threshold [m/s]"
    )
    parser.add_argument(
        "--forecast-method",
        choices=FORECAST_METHODS,
        default=None,
        help=f"forecast variant (default {DetectorConfig().forecast_method})",
    )
    add_profile_argument(parser)
    parser.set_defaults(func=run)


def _forecast_json(forecast: Forecast, *, with_peak_time: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {
        "t_s": forecast.t_s,
        "peak_speed_mps": forecast.peak_speed_mps,
        "azimuth_deg": forecast.azimuth_deg,
        "elevation_deg": forecast.elevation_deg,
    }
    if with_peak_time:
        out["t_peak_s"] = forecast.t_peak_s
    return out


def detect_throws(recording: Recording, config: DetectorConfig | None = None) -> list[dict]:
    """Run the detector over ``recording``; one dict per throw (the CLI's JSON entries)."""
    detector = ThrowDetector(config or DetectorConfig())
    throws: list[dict] = []
    current: dict | None = None
    for frame in recording.frames():
        for event in detector.update(frame):
            if isinstance(event, ThrowStarted):
                current = {
                    "t_start_s": event.t_detected_s,
                    "t_end_s": math.nan,
                    "forecast": _forecast_json(event.forecast, with_peak_time=False),
                    "forecast_t_peak_s": event.forecast.t_peak_s,
                    "baseline": _forecast_json(event.baseline),
                    "refinements": [],
                }
                throws.append(current)
            elif isinstance(event, ThrowEnded):
                if current is not None:
                    current["t_end_s"] = event.t_s
                    current["end_reason"] = event.reason
                current = None
            elif current is not None:
                current["refinements"].append(_forecast_json(event.forecast))
    for index, throw in enumerate(throws):
        start = throw["t_start_s"]
        stop = throw["t_end_s"] if math.isfinite(throw["t_end_s"]) else float(recording.t_s[-1])
        # the peak lies after the start; look a little before it for the fast-phase start
        if index + 1 < len(throws):
            stop = min(stop, throws[index + 1]["t_start_s"])
        actual = hand_motion(recording, start, stop)
        throw["actual"] = {
            "peak_speed_mps": actual.peak_speed_mps,
            "t_peak_s": actual.t_peak_s,
            "azimuth_deg": actual.azimuth_deg,
            "elevation_deg": actual.elevation_deg,
        }
    return throws


def run(args: argparse.Namespace) -> int:
    recording = read_recording(args.recording)
    profile = load_profile(args)
    config = DetectorConfig() if profile is None else profile.detector_config()
    if args.learn_forward:
        config = dataclasses.replace(
            config, forward_azimuth_deg=learn_forward_azimuth_deg(recording)
        )
    if args.forward_azimuth_deg is not None:
        config = dataclasses.replace(config, forward_azimuth_deg=args.forward_azimuth_deg)
    if args.min_start_speed_mps is not None:
        config = dataclasses.replace(config, min_start_speed_mps=args.min_start_speed_mps)
    if args.forecast_method is not None:
        config = dataclasses.replace(config, forecast_method=args.forecast_method)
    throws = detect_throws(recording, config)
    print(
        f"{args.recording}: {len(recording)} frames, {recording.rate_hz:.0f} Hz, "
        f"{recording.duration_s:.2f} s, {len(throws)} throw(s)"
    )
    for i, throw in enumerate(throws):
        f, a = throw["forecast"], throw["actual"]
        print(
            f"  throw {i}: {throw['t_start_s']:.3f}-{throw['t_end_s']:.3f} s; forecast at "
            f"{f['t_s']:.3f} s: {f['peak_speed_mps']:.1f} m/s az {f['azimuth_deg']:+.1f} deg "
            f"el {f['elevation_deg']:+.1f} deg; actual: {a['peak_speed_mps']:.1f} m/s at "
            f"{a['t_peak_s']:.3f} s az {a['azimuth_deg']:+.1f} deg el {a['elevation_deg']:+.1f} deg"
        )
    write_json(args.json, {"throws": throws})
    return 0
