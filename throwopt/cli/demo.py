"""``throwopt demo [--out DIR] [--robot ROBOT.toml]``: the whole system on the embedded agile arm
or a robot file's (see :mod:`throwopt.experiment.demo`). Leaves ``DIR/report.md`` (default
``./demo-out``) with its figures.

The headline starts with the live run (``live run: N of M detected throws assisted``), then the
experiment's figures and one line on the checks, the live run's among them
(:mod:`throwopt.experiment.live`): ``checks: all hold`` only when the live run's check holds too.
Exit status 0 once the demo ran, whether or not every check holds; 2 for bad options or a part
that did not start."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path
from types import FrameType

from throwopt.options import non_negative_int

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="the main job end to end: planner and teleop processes, experiment, report"
    )
    parser.add_argument("--out", default="demo-out", metavar="DIR", help="report folder")
    parser.add_argument("--live-s", type=float, default=8.0, help="live teleop run time [s]")
    parser.add_argument("--trials", type=non_negative_int, default=8, help="synthetic operators")
    parser.add_argument(
        "--recorded", type=non_negative_int, default=4, help="real recordings at most"
    )
    parser.add_argument(
        "--seed", type=non_negative_int, default=20240607, help="synthetic operators' seed"
    )
    parser.add_argument(
        "--planner-factory", default=None, help="module:callable for the planner service"
    )
    parser.add_argument(
        "--planner-latency-ms",
        type=float,
        default=10.0,
        help="in the lock-step experiment, count this planning latency [ms] (default: the 10 ms "
        "budget; the planner honours it as its own deadline either way); "
        "--measured-latency counts the real round trip",
    )
    parser.add_argument(
        "--measured-latency",
        action="store_true",
        help="count the planner's measured latency (a plan later than the deadline leaves the arm "
        "manual), and let the experiment's planner service count its deadlines by the wall clock",
    )
    parser.add_argument(
        "--secure",
        action="store_true",
        help="run the live part over mutual TLS and access control: throwaway keys of "
        "`throwopt security init` and the shipped role configurations",
    )
    parser.add_argument(
        "--robot",
        default=None,
        metavar="ROBOT.toml",
        help="the robot configuration file (docs/real-arm.md; default: the embedded agile arm): "
        "the arm of the lock-step experiment (on ideal simulated motors, with the file's gains) "
        "and of its report, and --robot of the teleop client and both planner services",
    )
    parser.set_defaults(func=run)


def _robot_path(path: str) -> Path:
    """``--robot`` as an absolute path (the children run elsewhere); the demo reads and checks
    the file (one line, exit 2) before any child starts."""
    return Path(path).resolve()


def run(args: argparse.Namespace) -> int:
    from throwopt.cli.evaluate import print_summary
    from throwopt.experiment.demo import DemoSettings, run_demo
    from throwopt.experiment.live import live_headline

    if not args.verbose:  # per-frame clamp and plan-rejection warnings drown the progress
        logging.getLogger("throwopt").setLevel(logging.ERROR)

    def on_term(signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt  # unwinds run_demo's finally: every child is stopped

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        result = run_demo(
            DemoSettings(
                out_dir=Path(args.out),
                live_s=args.live_s,
                synthetic_trials=args.trials,
                recorded_trials=args.recorded,
                seed=args.seed,
                planner_factory=args.planner_factory,
                planner_latency_s=None
                if args.planner_latency_ms is None or args.measured_latency
                else args.planner_latency_ms * 1e-3,
                experiment_budget_clock="wall" if args.measured_latency else "work",
                secure=args.secure,
                robot=None if args.robot is None else _robot_path(args.robot),
            ),
            say=lambda line: print(line, flush=True),
        )
    finally:
        signal.signal(signal.SIGTERM, previous)
    print("summary")
    print(f"  {live_headline(result.live['counters'])}")
    print_summary(result.summary)  # its checks line counts the live run's check
    print(f"  live run telemetry: {result.live['telemetry']}")
    print(f"  report: {result.report_path} ({len(result.figures)} figures)")
    print(f"  done in {result.timings_s.get('total', 0.0):.1f} s", file=sys.stdout)
    return 0
