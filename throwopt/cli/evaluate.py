"""``throwopt evaluate --json OUT [--out DIR] [--trials N] [--seed S] [--session DIR ...]``: the
manual-versus-assist experiment in simulation (see :mod:`throwopt.experiment.evaluate`).

The trials are synthetic operators (``--trials``), the real pitches (``--recorded``,
``--mocap-dir``) and the throws of recorded teleop sessions (``--session DIR ...``, folders of
``teleop --record``: each throw detected in a session's mocap is a trial). ``--robot ROBOT.toml``
runs the file's arm (:func:`throwopt.experiment.robotarm.experiment_arm`). With ``--session``
the other two sources are used only when asked for. A source that cannot be used is left out
and named (``skipped`` in the JSON); when nothing is left, the run ends with that message
(exit 2).

The JSON holds ``{"settings", "summary", "skipped", "trials": [...]}`` (per trial: the hand's
intent, the forecast, where the plan aimed, the target, and per mode the measured direction,
speed, launch speed, landing point, target distance and plan outcome). ``--out DIR`` also writes
``DIR/report.md`` and its figures, its arm drawn as the experiment ran it (the ``--robot``
file's).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from throwopt.cli.calibrate import add_profile_argument, load_profile
from throwopt.cli.robot import add_robot_argument, robot_from_args
from throwopt.jsonio import write_json
from throwopt.options import non_negative_int

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "evaluate", help="the manual-versus-assist experiment in simulation"
    )
    add_arguments(parser)
    parser.add_argument(
        "--measured-latency",
        action="store_true",
        help="count the planner's measured latency (a plan later than the deadline leaves the "
        "arm manual)",
    )
    parser.set_defaults(func=run)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from throwopt.experiment.trials import DEFAULT_SEED, DEFAULT_TRIALS

    parser.add_argument("--json", default=None, metavar="OUT", help="write the result as JSON")
    parser.add_argument("--out", default=None, metavar="DIR", help="write report.md and figures")
    parser.add_argument(
        "--trials",
        type=non_negative_int,
        default=None,
        help=f"synthetic operators (default {DEFAULT_TRIALS}; 0 with --session)",
    )
    parser.add_argument(
        "--seed", type=non_negative_int, default=DEFAULT_SEED, help="synthetic operators' seed"
    )
    parser.add_argument(
        "--recorded",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="use at most N real recordings (default: all found, none with --session; 0: none)",
    )
    parser.add_argument(
        "--session",
        nargs="+",
        default=None,
        metavar="DIR",
        help="recorded teleop sessions (`teleop --record DIR`): each throw in one is a trial",
    )
    parser.add_argument(
        "--mocap-dir",
        default=None,
        help="folder holding csv_throwaligned/ (default: the project's shared data folder beside "
        "the checkout, shared/data/mocap)",
    )
    parser.add_argument(
        "--max-speed-mps",
        type=float,
        default=None,
        help="reachable speed in every direction [m/s] (default: the planner's envelope table)",
    )
    parser.add_argument(
        "--agility", choices=("faithful", "enhanced"), default="faithful", help="speed mapping"
    )
    parser.add_argument(
        "--planner-latency-ms",
        type=float,
        default=10.0,
        help="count this planning latency [ms] (default: the 10 ms budget; the planner honours "
        "it as its own deadline either way); --measured-latency counts the measured solve time",
    )
    add_profile_argument(parser)
    add_robot_argument(parser)


def _progress(index: int, count: int, result: object) -> None:
    from throwopt.experiment.result import TrialResult
    from throwopt.sim.lockstep import LOAD_POCKET_UP

    if not isinstance(result, TrialResult):
        return
    a, m = result.assist, result.manual
    fate = a.plan_outcome if a is not None and a.plan_outcome else "no plan"
    if a is not None and a.plan_outcome and a.plan_outcome != "accepted" and a.plan_message:
        why = a.plan_message
        fate += f": {why if len(why) <= 70 else why[:67] + '...'}"
    if a is not None and a.replan_outcome:
        fate += f", re-planned {a.replan_change_pct:+.1f} %"
        if a.replan_outcome != "accepted":
            fate += f" ({a.replan_outcome}: the first plan threw)"
    if result.ball_lost_before_assist:
        fate += "; the ball left the head in the wind-up, before the assistance: left out"
    if result.ball_never_loaded:
        up = m.pocket_up_max if m is not None else float("nan")
        fate += (
            f"; the ball never went into the head: the pocket faced up at most {up:.2f}"
            f" (it goes in at {LOAD_POCKET_UP:.2f}): left out"
        )
    print(
        f"  [{index + 1}/{count}] {result.trial.name:12s} "
        f"hand {result.trial.hand.azimuth_deg:+6.1f}"
        f" deg | manual {m.azimuth_deg if m else float('nan'):+6.1f} deg "
        f"{m.speed_mps if m else float('nan'):5.2f} m/s | assist "
        f"{a.azimuth_deg if a else float('nan'):+6.1f} deg "
        f"{a.speed_mps if a else float('nan'):5.2f} m/s ({fate})",
        flush=True,
    )


def print_summary(summary: dict) -> None:
    """The experiment's headline figures, one line each."""

    def line(name: str, stats: dict, unit: str) -> None:
        print(
            f"  {name:34s} median {stats['median']:7.2f} {unit}  worst {stats['worst']:7.2f}"
            f" {unit}  (n={stats['count']})"
        )

    line("assisted vs plan, direction", summary["assist_vs_plan"]["direction_deg"], "deg")
    line("assisted vs plan, speed", summary["assist_vs_plan"]["speed_pct"], "%  ")
    line("assisted vs hand, direction", summary["assist_vs_hand"]["direction_deg"], "deg")
    line("manual vs hand, direction", summary["manual_vs_hand"]["direction_deg"], "deg")
    line("assisted, distance to target", summary["target_distance_m"]["assist"], "m  ")
    line("manual, distance to target", summary["target_distance_m"]["manual"], "m  ")
    stages = summary["speed_rank_correlation_stages"]
    print(
        f"  speed rank correlation (Spearman)  {summary['speed_rank_correlation']:.3f}"
        f"  (hand -> intended {stages['hand_to_intended']:.3f},"
        f" intended -> assisted {stages['intended_to_assisted']:.3f};"
        f" by launch speed {stages['hand_to_launch']:.3f})"
    )
    lost = summary.get("ball_lost_before_assist") or []
    if lost:
        print(
            f"  left out: {len(lost)} trial(s) whose ball left the head in the wind-up, before"
            f" any assistance, in both modes ({', '.join(lost)})"
        )
    empty = summary.get("ball_never_loaded") or []
    if empty:
        print(
            f"  left out: {len(empty)} trial(s) whose ball never went into the head (the copied"
            f" posture never turned the pocket up) ({', '.join(empty)})"
        )
    failed = [k for k, c in summary["checks"].items() if not c["holds"]]
    print("  checks: all hold" if not failed else f"  checks not holding: {', '.join(failed)}")


def run(args: argparse.Namespace) -> int:
    from throwopt.experiment.evaluate import run_experiment
    from throwopt.experiment.robotarm import experiment_arm
    from throwopt.experiment.trials import (
        DEFAULT_TRIALS,
        EvaluationError,
        recorded_trials,
        session_trials,
        synthetic_trials,
    )
    from throwopt.teleop.speedmap import SpeedMapping

    if not args.verbose:  # per-frame clamp and plan-rejection warnings drown the progress
        logging.getLogger("throwopt").setLevel(logging.ERROR)
    start = time.perf_counter()
    profile = load_profile(args)
    model, config = experiment_arm(robot_from_args(args))
    sessions = args.session or []
    count = args.trials if args.trials is not None else (0 if sessions else DEFAULT_TRIALS)
    trials = synthetic_trials(count, args.seed)
    skipped: list[str] = []
    recorded_limit = args.recorded if args.recorded is not None or not sessions else 0
    if recorded_limit != 0:
        recorded, message = recorded_trials(args.mocap_dir, limit=recorded_limit)
        trials += recorded
        if message:
            skipped.append(message)
            print(message, file=sys.stderr)
    if sessions:
        detector_config = None if profile is None else profile.detector_config()
        thrown, problems = session_trials(sessions, detector_config=detector_config)
        trials += thrown
        if problems and not trials:  # nothing else to run: the sessions' problem ends the run
            raise EvaluationError("; ".join(problems))
        if problems:
            message = f"left out {len(problems)} session(s): " + "; ".join(problems)
            skipped.append(message)
            print(message, file=sys.stderr)
    print(f"throwopt evaluate: {len(trials)} trials, manual and assist each", flush=True)
    latency = (
        None
        if args.planner_latency_ms is None or args.measured_latency
        else args.planner_latency_ms * 1e-3
    )
    experiment = run_experiment(
        trials,
        model=model,
        config=config,
        max_speed_mps=args.max_speed_mps,
        mapping=SpeedMapping(mode=args.agility)
        if profile is None
        else SpeedMapping(mode=args.agility).for_profile(profile),
        detector_config=None if profile is None else profile.detector_config(),
        planner_latency_s=latency,
        skipped=skipped,
        progress=_progress,
    )
    print_summary(experiment.summary)
    write_json(args.json, experiment.to_json())
    if args.out:
        from throwopt.experiment.report import write_report

        report = write_report(experiment, args.out, model=model)  # the arm it ran
        print(f"  report: {report}")
    print(f"  done in {time.perf_counter() - start:.1f} s")
    return 0
