"""``throwopt replay-can FILE [--json OUT]``: a CAN log (``teleop --can-log``) decoded with the
AK80 codec (:func:`throwopt.motors.canlog.read_can_log`).

It prints one row per motor (commands, special frames, replies, replies with an error code and
their codes, frames that did not decode, the commanded position range) and the log's span;
``--json`` writes that table and every frame decoded (``records``: time, direction, CAN id,
motor, kind, values, and the raw bytes). The motors are the robot file's (``--robot``: CAN ids,
AK80 models and firmware tables; the values are the motors' own, before each joint's direction
and zero offset).
"""

from __future__ import annotations

import argparse

from throwopt.cli.robot import add_robot_argument, robot_from_args
from throwopt.jsonio import write_json
from throwopt.motors.canlog import read_can_log, summarize_can_log

__all__ = ["add_parser", "run"]

_COMMAND = "replay-can"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(_COMMAND, help="decode a CAN log of teleop --can-log")
    parser.add_argument("log", metavar="FILE", help="the CAN log (.blf, .asc, .log, .csv)")
    parser.add_argument("--json", default=None, metavar="OUT", help="the table and every frame")
    add_robot_argument(parser)  # the motors' ids, models and firmware tables
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    robot = robot_from_args(args)
    ids = robot.can_ids
    models = {j.motor_id: j.model for j in robot.joints}
    records = read_can_log(args.log, models, {j.motor_id: j.firmware for j in robot.joints})
    summary = summarize_can_log(records, ids)
    span = (
        f"{summary['last_s'] - summary['first_s']:.2f} s"
        if summary["first_s"] is not None
        else "empty"
    )
    print(f"{args.log}: {len(records)} frames, {span}")
    print(
        f"{'motor':>5} {'commands':>9} {'special':>8} {'replies':>8} {'errors':>7} "
        f"{'undecoded':>9}  p range [rad]"
    )
    for motor_id, row in summary["motors"].items():
        p_range = row.get("p_rad_range")
        span_p = "-" if p_range is None else f"{p_range[0]:+.3f} .. {p_range[1]:+.3f}"
        codes = f" (codes {','.join(map(str, row['error_codes']))})" if row["error_codes"] else ""
        print(
            f"{motor_id:>5} {row['commands']:>9} {row['special']:>8} {row['replies']:>8} "
            f"{row['errors']:>7} {row['undecoded']:>9}  {span_p}{codes}"
        )
    if summary["other_frames"]:
        print(f"  {summary['other_frames']} frame(s) of no known motor")
    write_json(args.json, summary | {"records": [r.to_json() for r in records]})
    return 0
