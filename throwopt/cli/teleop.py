"""``throwopt teleop``: the headless teleop client (mocap -> core -> CAN, plans over Zenoh).

Exit status: 0, or 3 (``throwopt.services.teleop.EXIT_SAFE_STATE``) when a motor fault brought
the client to its safe state; 2 for bad options (as every ``throwopt`` command)."""

from __future__ import annotations

import argparse

from throwopt.cli.calibrate import add_profile_argument
from throwopt.cli.robot import add_robot_argument
from throwopt.net.planclient import TARGETS
from throwopt.net.transport import add_zenoh_arguments
from throwopt.options import non_negative_float, non_negative_int, option_type, positive_float
from throwopt.services.arm import SIM_ARMS
from throwopt.services.mocap import SOURCES
from throwopt.services.realtime import add_realtime_arguments
from throwopt.teleop.config import FaultPolicy

#: Where the client looks for planners unless told otherwise.
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
#: The longest plan deadline the client accepts [ms]: a throw is over long before.
MAX_DEADLINE_MS = 1000.0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "teleop",
        help="the headless teleop client (plans over Zenoh, CAN via python-can)",
        description="Run the teleop client in real time: a mocap source, the client core with "
        "the Zenoh planner port, CAN output (default: the virtual bus with the simulated arm) "
        "and telemetry on throwopt/v1/telemetry/<name>.",
        epilog="Exit status: 0 after a run to its end; 3 when a motor fault brought the client "
        "to its safe state (HOLD or EXIT); 2 for bad options or input. The status on "
        "throwopt/v1/status/<name> is published at every change and every second.",
    )
    add_arguments(parser)
    parser.set_defaults(func=run)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``throwopt teleop``."""
    add_zenoh_arguments(parser, default_connect=(DEFAULT_CONNECT,))
    parser.add_argument("--source", choices=SOURCES, default="synthetic", help="mocap source")
    parser.add_argument("--recording", default=None, metavar="CSV", help="for --source recording")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="for --source synthetic")
    parser.add_argument("--operator", default="operator", help="for --source zenoh: key segment")
    parser.add_argument("--natnet-server", default="127.0.0.1", help="for --source natnet")
    parser.add_argument(
        "--natnet-port", type=int, default=1510, help="for --source natnet: Motive's command port"
    )
    parser.add_argument(
        "--natnet-local",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="for --source natnet: this machine's address on Motive's network",
    )
    parser.add_argument(
        "--natnet-bodies",
        default="1,2,3",
        metavar="UA,FA,HAND",
        help="for --source natnet: rigid body ids of the upper arm, forearm and hand",
    )
    parser.add_argument(
        "--natnet-up-axis",
        choices=("z", "y"),
        default="z",
        help="for --source natnet: Motive's up axis (y: converted to the recording frame's z-up)",
    )
    parser.add_argument(
        "--duration", type=positive_float, default=None, metavar="S", help="run time [s]"
    )
    parser.add_argument(
        "--mode",
        dest="client_mode",
        choices=("manual", "assist"),
        default="assist",
        help="manual: copy the operator only; assist: plan and blend throws (default)",
    )
    parser.add_argument(
        "--deadline-ms",
        type=option_type(
            float,
            lambda v: 0.0 < v <= MAX_DEADLINE_MS,
            f"in (0, {MAX_DEADLINE_MS:g}] ms",
            "a number",
        ),
        default=10.0,
        help=f"plan deadline [ms] (default 10, at most {MAX_DEADLINE_MS:g})",
    )
    parser.add_argument(
        "--plan-target",
        choices=tuple(TARGETS),
        default="best",
        help="ask one planner (best) or every planner on the key and take the first usable plan "
        "(all: hedged, for two or more planner services)",
    )
    parser.add_argument("--fault-policy", choices=[p.value for p in FaultPolicy], default="hold")
    parser.add_argument(
        "--mocap-timeout-ms",
        type=option_type(
            float,
            lambda v: 10.0 < v <= 1000.0,
            "in (10, 1000] ms (longer than the 10 ms control period)",
            "a number",
        ),
        default=100.0,
        help="the mocap stream counts as lost after this long without a frame: the arm holds, "
        "no new plan starts, telemetry says mocap_lost (default 100; ClientConfig.mocap_timeout_s)",
    )
    parser.add_argument(
        "--record",
        default=None,
        metavar="DIR",
        help="record the session into DIR: the mocap as a recording CSV, every tick, status "
        "and plan query in MCAP, the CAN log (throwopt.services.session); "
        "`throwopt simulate DIR` replays it",
    )
    parser.add_argument(
        "--torque-scale",
        type=option_type(float, lambda v: 0.0 < v <= 1.0, "in (0, 1]", "a number"),
        default=None,
        help="a first test's reduced torque: every command's gains times this, its "
        "feed-forward within this share of the peak torque (default: the robot file's "
        "torque_scale, 1 in the embedded one; throwopt.motors.firsttest)",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="never enable a motor: every command computed and counted, none sent; the motors "
        "only asked for their state (they stay limp)",
    )
    parser.add_argument(
        "--no-park",
        action="store_true",
        help="at the end, leave motor mode where the arm is instead of lowering it to the "
        "hanging pose first (an arm on a support; throwopt.teleop.park)",
    )
    parser.add_argument(
        "--no-replan",
        action="store_true",
        help="do not re-plan the running plan to the hand's measured peak speed "
        "(ClientConfig.replan)",
    )
    parser.add_argument(
        "--max-speed-mps",
        type=positive_float,
        default=None,
        help="robot speed ceiling of the speed map [m/s] (default: the planner's envelope table)",
    )
    add_robot_argument(parser, overrides="--can-interface, --can-channel and --torque-scale")
    parser.add_argument(
        "--can-interface",
        default=None,
        help="python-can interface (virtual: simulated arm; default: the robot file's, "
        "virtual in the embedded one)",
    )
    parser.add_argument(
        "--can-channel", default=None, help="python-can channel (default: the robot file's)"
    )
    parser.add_argument(
        "--can-log",
        default=None,
        metavar="FILE",
        help="write every CAN frame sent and received to FILE, the format by its suffix "
        "(.blf, .asc, .log, .csv: python-can's writers); `throwopt replay-can FILE` decodes it",
    )
    parser.add_argument(
        "--sim-arm",
        choices=SIM_ARMS,
        default="inline",
        help="with --can-interface virtual: run the simulated arm inside the control loop's "
        "ticks (inline, the default) or in a process of its own, as a real robot would be "
        "(process: give it real-time priority on a busy machine, docs/handover.md)",
    )
    parser.add_argument(
        "--warm-up-s",
        type=non_negative_float,
        default=1.0,
        metavar="S",
        help="assist mode: wait up to S seconds at start for one throwaway plan, so that the "
        "first throw's query is not the first (0: none)",
    )
    parser.add_argument(
        "--status-line-s",
        type=non_negative_float,
        default=1.0,
        metavar="S",
        help="print a status line on stderr every S seconds (ticks, throws, plans, the last "
        "solve against its deadline, alpha; default 1; 0: none)",
    )
    add_realtime_arguments(parser, "teleop")
    add_profile_argument(parser)
    parser.add_argument("--name", default=None, help="client name in the telemetry keys")
    parser.add_argument("--summary-json", default=None, metavar="PATH", help="write the counters")


def run(args: argparse.Namespace) -> int:
    from throwopt.services.teleop import run as run_teleop

    return run_teleop(args)
