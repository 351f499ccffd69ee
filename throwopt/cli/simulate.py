"""``throwopt simulate RECORDING.csv --mode manual|assist --json OUT``: one recording through the
whole client and the simulated robot, in lock-step (:func:`throwopt.sim.lockstep.simulate`, whose
docstring describes the JSON).

``--synthetic SEED`` replaces the recording with a synthetic operator's throw.

A session folder of ``teleop --record DIR`` is replayed from its ``mocap.csv`` on the arm it was
recorded with (``DIR/robot.toml``) unless ``--robot`` names another; the output and the JSON
(``robot_file``) say which file it was.

A recording of several throws (a session: ``throwopt synthesize``, a practice session) is cut
into one window per detected throw (:mod:`throwopt.sim.segments`), each simulated on its own
with the whole recording's segment calibration; the output has a block per throw and a line
of totals, and the JSON, the first throw's payload as for one throw, adds ``throws`` (each
throw's window, intent, plan outcome, ball and counters) and ``summary`` (``throws``,
``detected``, ``planned``: an accepted plan, ``assisted``: thrown with it).

Which clock plans it: by default the **work clock**, as ``throwopt evaluate``: the planner
counts its deadline as a budget of priced work (``PlannerConfig.budget_clock="work"``) and the
plan is counted as arriving ``--planner-latency-ms`` (default: the deadline) after it was asked
for, so a throw is assisted on any machine, loaded or not, with the same plan every run.
``--measured-latency`` plans on the **wall clock** instead: the measured solve time decides
whether the plan is in time, as beside a robot (on a loaded machine a plan can come late and
the arm stays manual). The output and the JSON (``planner_clock``: ``"work"`` or ``"wall"``,
``planner_latency_ms``) say which.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.cli.calibrate import add_profile_argument, load_profile
from throwopt.cli.robot import add_robot_argument, robot_from_args
from throwopt.errors import ConfigError, RecordingError, ThrowoptError
from throwopt.experiment.robotarm import experiment_arm
from throwopt.jsonio import write_json
from throwopt.motors.bringup import check_motor_ranges
from throwopt.operator.recording import Recording, read_recording
from throwopt.operator.retarget import Calibration
from throwopt.options import non_negative_float, non_negative_int, positive_float
from throwopt.planner.reach import ReachableSpeed
from throwopt.robot.model import RobotModel
from throwopt.robot.robotfile import (
    DEFAULT_ROBOT_FILE,
    RobotFile,
    robot_from_options,
)
from throwopt.services.session import MOCAP_FILE, session_robot_file
from throwopt.sim.lockstep import constant_envelope, simulate
from throwopt.sim.segments import ThrowWindow, throw_windows
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.speedmap import SpeedMapping

__all__ = ["MAX_SIMULATED_S", "add_parser", "run"]


def _table_envelope(model: RobotModel) -> ReachableSpeed:
    """The planner's shipped envelope table (7 m/s everywhere if there is none)."""
    from throwopt.planner.envelope import reachable_speed

    return reachable_speed(model.urdf_path) or constant_envelope(7.0)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "simulate", help="run a recording through the client and the simulated robot"
    )
    parser.add_argument(
        "recording",
        nargs="?",
        help="CSV recording, or a session folder of `teleop --record` (or use --synthetic SEED)",
    )
    parser.add_argument("--mode", choices=("manual", "assist"), default="assist")
    parser.add_argument("--json", default=None, metavar="PATH", help="write the result as JSON")
    parser.add_argument(
        "--synthetic",
        type=non_negative_int,
        default=None,
        metavar="SEED",
        help="a synthetic operator's throw",
    )
    parser.add_argument(
        "--agility", choices=("faithful", "enhanced"), default="faithful", help="speed mapping"
    )
    parser.add_argument("--alpha-max", type=float, default=1.0, help="alpha while a plan runs")
    parser.add_argument(
        "--max-speed-mps",
        type=positive_float,
        default=None,
        help="reachable ball speed used as the envelope in every direction [m/s] "
        "(default: the planner's envelope table)",
    )
    parser.add_argument(
        "--deadline-ms",
        type=positive_float,
        default=10.0,
        help="planning deadline [ms] (one period)",
    )
    parser.add_argument(
        "--planner-latency-ms",
        type=non_negative_float,
        default=None,
        help="count this planning latency [ms] (default: the deadline), the planner's deadline "
        "counting priced work as in `throwopt evaluate`",
    )
    parser.add_argument(
        "--measured-latency",
        action="store_true",
        help="plan on the wall clock: count the measured solve time (a plan later than the "
        "deadline leaves the arm manual)",
    )
    add_profile_argument(parser)
    add_robot_argument(parser)
    parser.set_defaults(func=run)


#: The longest recording ``throwopt simulate`` runs [s] (about 10 minutes of computing here).
MAX_SIMULATED_S = 600.0


def _synthetic_recording(seed: int) -> Recording:
    from throwopt.operator.synthetic import random_operator, random_throw, synthesize_throw

    rng = np.random.default_rng(seed)
    operator = random_operator(rng)
    return synthesize_throw(random_throw(rng), operator, rng).recording


def planner_latency_s(args: argparse.Namespace) -> float | None:
    """The planning latency the run counts [s]: ``--planner-latency-ms``, else the deadline (the
    work clock); ``None`` with ``--measured-latency`` (the wall clock: the measured solve)."""
    if args.measured_latency:
        if args.planner_latency_ms is not None:
            raise ConfigError(
                "--measured-latency counts the measured solve time; drop --planner-latency-ms "
                f"{args.planner_latency_ms:g} or --measured-latency"
            )
        return None
    latency_ms = args.deadline_ms if args.planner_latency_ms is None else args.planner_latency_ms
    return float(latency_ms) * 1e-3


def clock_phrase(payload: dict) -> str:
    """Which clock planned the run, in words, with the solve time the plan reports."""
    plan = payload.get("plan") or {}
    solve_ms = plan.get("solve_time_ms")
    solve = (
        f"; the solve took {solve_ms:.1f} ms of wall time"
        if isinstance(solve_ms, int | float) and np.isfinite(solve_ms)
        else ""
    )
    if payload["planner_clock"] == "wall":
        return f"planned on the wall clock: the measured solve time counted{solve}"
    return (
        f"planned on the work clock: a budget of priced work, "
        f"{payload['planner_latency_ms']:g} ms latency counted{solve}"
    )


def _recording_path(path: str) -> Path:
    """A recording CSV, or a session folder of ``teleop --record`` (its ``mocap.csv``)."""
    folder = Path(path)
    if not folder.is_dir():
        return folder
    mocap = folder / MOCAP_FILE
    if not mocap.is_file():
        raise ThrowoptError(f"{path}: a folder without {MOCAP_FILE} (not a recorded session)")
    return mocap


def _calibration(recording: Recording) -> Calibration:
    """The segment calibration from the recording's still start, else the ideal one."""
    try:
        return Calibration.from_still(recording)
    except RecordingError:
        return Calibration.ideal()


def _print_throw(payload: dict[str, Any]) -> None:
    intent = payload["intent"]
    measured = payload["measured"]
    if intent is None:
        print("  no throw detected")
    else:
        print(
            f"  intent: azimuth {intent['azimuth_deg']:+.1f} deg, elevation "
            f"{intent['elevation_deg']:+.1f} deg, {intent['speed_mps']:.2f} m/s at robot scale"
        )
    if payload["plan"] is not None:
        print(f"  plan: {payload['plan']['outcome']} ({clock_phrase(payload)})")
    if measured is None:
        print("  ball: not thrown")
    else:
        print(
            f"  ball: azimuth {measured['azimuth_deg']:+.1f} deg, {measured['speed_mps']:.2f} m/s"
            f" (launch {measured['launch_speed_mps']:.2f} m/s)"
        )
    print(f"  seamless: peak hand-over jerk {payload['seamless']['max_jerk_rad_s3']:.0f} rad/s^3")


def _throw_summary(window: ThrowWindow, payload: dict[str, Any]) -> dict[str, Any]:
    """One throw of a session: its window, intent, plan outcome and ball."""
    plan = payload["plan"]
    return {
        "window_s": [window.start_s, window.stop_s],
        "t_rules_s": window.t_rules_s if np.isfinite(window.t_rules_s) else None,
        "intent": payload["intent"],
        "plan": None
        if plan is None
        else {
            "outcome": plan["outcome"],
            "attempts": plan["attempts"],
            "solve_time_ms": plan.get("solve_time_ms"),
            "message": plan["message"],
        },
        "measured": payload["measured"],
        "counters": payload["counters"],
    }


def _summary(throws: list[dict[str, Any]]) -> dict[str, int]:
    """How many throws of a session were detected, got a plan and were thrown with it."""
    planned = [t for t in throws if t["plan"] is not None and t["plan"]["outcome"] == "accepted"]
    return {
        "throws": len(throws),
        "detected": sum(1 for t in throws if t["intent"] is not None),
        "planned": len(planned),
        "assisted": sum(1 for t in planned if t["measured"] is not None),
    }


def _robot(args: argparse.Namespace) -> RobotFile:
    """``--robot``'s arm; without it, a recorded session's own (``DIR/robot.toml``), else the
    embedded default."""
    if args.robot is None and args.synthetic is None and args.recording:
        if Path(args.recording).is_dir():
            own = session_robot_file(args.recording)
            if own is not None:
                return check_motor_ranges(robot_from_options(own))
    return robot_from_args(args)


def run(args: argparse.Namespace) -> int:
    profile = load_profile(args)
    robot = _robot(args)
    if args.synthetic is not None:
        recording = _synthetic_recording(int(args.synthetic))
    elif args.recording:
        recording = read_recording(_recording_path(args.recording))
        if recording.duration_s > MAX_SIMULATED_S:
            raise ThrowoptError(
                f"{args.recording}: {recording.duration_s:.4g} s long; simulate takes at most "
                f"{MAX_SIMULATED_S:g} s (the arm is integrated at 0.1 ms: cut the recording)"
            )
    else:
        raise ThrowoptError("give a RECORDING.csv or --synthetic SEED")
    from throwopt.teleop.blend import BlendConfig

    # the simulated motors are mounted as the driver takes them: the file's URDF, motor ids,
    # models, limits and gains count, its mountings are a real arm's
    model, config = experiment_arm(
        robot,
        ClientConfig(
            deadline_s=args.deadline_ms * 1e-3, blend=BlendConfig(alpha_max=args.alpha_max)
        ),
    )
    latency = planner_latency_s(args)
    detector_config = None if profile is None else profile.detector_config()
    windows = throw_windows(recording, detector_config)
    calibration = _calibration(recording)
    envelope = (
        constant_envelope(args.max_speed_mps)
        if args.max_speed_mps is not None
        else _table_envelope(model)
    )
    mapping = SpeedMapping(mode=args.agility)
    if profile is not None:
        mapping = mapping.for_profile(profile)
    payloads = []
    for window in windows:
        part = recording if len(windows) == 1 else recording.between(window.start_s, window.stop_s)
        payload = simulate(
            part,
            mode=args.mode,
            envelope=envelope,
            mapping=mapping,
            config=config,
            detector_config=detector_config,
            planner_latency_s=latency,
            calibration=calibration,
            model=model,
        )
        payload["robot_file"] = None if robot.path is None else str(robot.path)
        payload["planner_clock"] = "wall" if latency is None else "work"
        payload["planner_latency_ms"] = None if latency is None else latency * 1e3
        payloads.append(payload)
    payload = payloads[0]
    print(f"{recording.source or 'recording'}: mode {args.mode}")
    if robot.path != DEFAULT_ROBOT_FILE:
        print(f"  robot: {robot.path}")
    if len(payloads) == 1:
        _print_throw(payload)
    else:
        for k, (window, part_payload) in enumerate(zip(windows, payloads, strict=True)):
            print(
                f" throw {k + 1} of {len(payloads)} ({window.start_s:.2f}-{window.stop_s:.2f} s):"
            )
            _print_throw(part_payload)
        payload = dict(payload)
        payload["throws"] = [
            _throw_summary(window, part_payload)
            for window, part_payload in zip(windows, payloads, strict=True)
        ]
        payload["summary"] = _summary(payload["throws"])
        summary = payload["summary"]
        print(
            f"  {summary['throws']} throws: {summary['detected']} detected, {summary['planned']} "
            f"planned, {summary['assisted']} thrown with their plan"
        )
    write_json(args.json, payload)
    return 0
