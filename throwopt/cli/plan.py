"""``throwopt plan``: plan one throw, or a batch in one warm process (directly or over Zenoh)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from throwopt.cli.envelope import add_limit_options, model_from_options
from throwopt.cli.robot import add_robot_argument
from throwopt.errors import RequestError
from throwopt.jsonio import write_json
from throwopt.options import parse_floats
from throwopt.planner.io import plan_to_json, request_from_json
from throwopt.planner.request import MAX_TIMEOUT_MS, PlanRequest, timeout_ms_option
from throwopt.planner.result import Plan


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("plan", help="plan a torque-limited throw")
    parser.add_argument(
        "--azimuth-deg", type=float, help="release direction in the xy-plane from +x [deg]"
    )
    parser.add_argument(
        "--elevation-deg", type=float, help="release direction above the xy-plane [deg]"
    )
    parser.add_argument("--speed-mps", type=float, help="ball speed at release [m/s]")
    parser.add_argument("--start-q", default=None, help="start joint positions q1,q2,q3,q4 [rad]")
    parser.add_argument("--start-dq", default=None, help="start joint velocities [rad/s]")
    parser.add_argument("--agility", type=float, default=0.5, help="0 faithful .. 1 aggressive")
    parser.add_argument(
        "--batch", default=None, metavar="REQUESTS.json", help="a JSON list of requests"
    )
    parser.add_argument("--json", default=None, metavar="OUT", help="write the result(s) as JSON")
    parser.add_argument("--via", choices=("direct", "zenoh"), default="direct")
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="planner service endpoint (--via zenoh; repeatable; default tcp/127.0.0.1:7447, "
        "or the --config file's)",
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="ZENOH.json5",
        help="--via zenoh: a Zenoh configuration file, e.g. the teleop role's of `throwopt "
        "security init` (mutual TLS, access control); --connect overrides its endpoints",
    )
    parser.add_argument(
        "--timeout-ms",
        type=timeout_ms_option,
        default=None,
        help=f"solve / query deadline [ms], at most {MAX_TIMEOUT_MS:g}",
    )
    add_limit_options(parser)
    add_robot_argument(parser, overrides="--actuators and --torque-limit-nm")
    parser.set_defaults(func=run)


def _requests(args: argparse.Namespace) -> tuple[list[PlanRequest], bool]:
    if args.batch:
        path = Path(args.batch)
        if not path.is_file():
            raise RequestError(f"--batch {path}: no such file")
        try:
            items = json.loads(path.read_text(encoding="utf-8"))
        except UnicodeDecodeError as exc:
            raise RequestError(f"--batch {path}: not UTF-8 text (byte {exc.start})") from exc
        except RecursionError as exc:
            raise RequestError(f"--batch {path}: nested too deeply") from exc
        except ValueError as exc:  # JSONDecodeError, or an integer of over 4300 digits
            raise RequestError(f"--batch {path}: not JSON ({exc})") from exc
        if not isinstance(items, list):
            raise RequestError(f"--batch {path}: expected a JSON list of requests")
        return [request_from_json(item, i) for i, item in enumerate(items)], True
    missing = [n for n in ("azimuth_deg", "elevation_deg", "speed_mps") if getattr(args, n) is None]
    if missing:
        raise RequestError(
            "give --" + ", --".join(m.replace("_", "-") for m in missing) + " (or --batch)"
        )
    item = {
        "azimuth_deg": args.azimuth_deg,
        "elevation_deg": args.elevation_deg,
        "speed_mps": args.speed_mps,
        "agility": args.agility,
        "timeout_ms": args.timeout_ms,
    }
    if args.start_q is not None:  # "" is a mistake, not "the ready pose"
        item["start_q_rad"] = parse_floats(args.start_q, what="--start-q")
    if args.start_dq is not None:
        item["start_dq_rad_s"] = parse_floats(args.start_dq, what="--start-dq")
    return [request_from_json(item)], False


def run(args: argparse.Namespace) -> int:
    requests, is_batch = _requests(args)
    plans: list[Plan] = []
    if args.via == "zenoh":
        from throwopt.benchmarks.plan_zenoh import plan_via_zenoh

        if args.torque_limit_nm is not None or args.actuators is not None:
            raise RequestError("--torque-limit-nm/--actuators plan directly: drop --via zenoh")
        if args.robot is not None:
            raise RequestError(
                "--robot plans directly: drop --via zenoh (the service has its own --robot)"
            )

        timeout_s = (args.timeout_ms or 2000.0) / 1e3
        connect = args.connect or ([] if args.config else ["tcp/127.0.0.1:7447"])
        plans = [
            plan_via_zenoh(connect, request, timeout_s, config_path=args.config)
            for request in requests
        ]
    else:
        from throwopt.planner.envelope_search import SEED_SPEED_MPS
        from throwopt.planner.factory import default_planner

        planner = default_planner(model_from_options(args))
        planner.warm_up()  # a warm process: solve_time_ms is then the per-request cost
        if planner.config.warmstart is None and requests:
            # limits without their own tables: a slow throw first gives the fast path a start
            first = requests[0]
            planner.solve(PlanRequest(first.azimuth_deg, first.elevation_deg, SEED_SPEED_MPS))
        plans = [planner.solve(request) for request in requests]
    for request, plan in zip(requests, plans, strict=True):
        speed = "" if plan.release is None else f", release at {plan.release.t_s:.3f} s"
        print(
            f"az {request.azimuth_deg:+6.1f} el {request.elevation_deg:+5.1f} speed {request.speed_mps:5.2f}: "
            f"{plan.status.value} in {plan.solve_time_ms:.1f} ms{speed} -- {plan.message}"
        )
    payload = [plan_to_json(p) for p in plans]
    write_json(args.json, payload if is_batch else payload[0])
    return 0 if all(p.status.is_usable for p in plans) or is_batch else 1
