"""``throwopt view``: the arm, the operator, the plan and the ball in 3D, in a web page.

``throwopt view DIR`` plays a recorded session (``teleop --record DIR``) with a time slider;
``throwopt view --connect EP`` follows a running teleop client live. Open the URL it prints.
``--screenshot PNG`` renders the page once in a headless Chromium (at ``--at`` seconds into the
session, or at the first live tick) and writes it, without serving on.
(:mod:`throwopt.services.viewer`.)
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from pathlib import Path

import numpy as np

from throwopt.cli.robot import add_robot_argument, robot_from_args
from throwopt.errors import ConfigError
from throwopt.jsonio import check_output_path
from throwopt.net.transport import add_zenoh_arguments, open_session, settings_from_args
from throwopt.options import non_negative_float, option_type, parse_floats, positive_float
from throwopt.services.signals import stop_on_signals
from throwopt.sim.scene import DEFAULT_OPERATOR_OFFSET_M

__all__ = ["add_parser", "run"]

logger = logging.getLogger(__name__)

_port = option_type(int, lambda v: 1 <= v <= 65535, "in 1..65535", "a port number")


def _size(text: str) -> tuple[int, int]:
    width, _, height = text.lower().partition("x")
    try:
        w, h = int(width), int(height)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected WIDTHxHEIGHT, e.g. 960x600") from None
    if not (64 <= w <= 4096 and 64 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"{text!r}: each side must lie in 64..4096 pixels")
    return w, h


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view", help="the arm, operator, plan and ball in 3D (web page): a session or live"
    )
    parser.add_argument(
        "session",
        nargs="?",
        default=None,
        metavar="DIR",
        help="a recorded session (teleop --record)",
    )
    add_zenoh_arguments(parser)
    parser.add_argument(
        "--name", default=None, help="live: the teleop client to follow (default: the first heard)"
    )
    add_robot_argument(parser, overrides="--urdf")
    parser.add_argument("--urdf", default=None, help="URDF file (default: the robot file's)")
    parser.add_argument("--host", default="127.0.0.1", help="serve the page on (127.0.0.1)")
    parser.add_argument("--port", type=_port, default=8080, help="serve the page on (8080)")
    parser.add_argument(
        "--speed", type=positive_float, default=1.0, help="playback speed of a session (1)"
    )
    parser.add_argument(
        "--at",
        type=non_negative_float,
        default=None,
        metavar="S",
        help="start at S seconds into the session and take --screenshot there (live: after S s)",
    )
    parser.add_argument(
        "--operator-offset-m",
        default=None,
        metavar="X,Y,Z",
        help="where the operator's shoulder is drawn, base frame [m] (0,0.8,0: to the arm's left)",
    )
    parser.add_argument(
        "--duration", type=positive_float, default=None, metavar="S", help="stop after S s"
    )
    parser.add_argument(
        "--screenshot",
        default=None,
        metavar="PNG",
        help="render the page once in a headless Chromium, write it and exit",
    )
    parser.add_argument(
        "--size", type=_size, default=(960, 600), metavar="WxH", help="screenshot size (960x600)"
    )
    parser.set_defaults(func=run)


def _offset(args: argparse.Namespace) -> tuple[float, float, float]:
    if args.operator_offset_m is None:
        return DEFAULT_OPERATOR_OFFSET_M
    values = parse_floats(args.operator_offset_m, what="--operator-offset-m")
    if len(values) != 3 or not all(abs(v) < 100.0 for v in values):
        raise ConfigError(f"--operator-offset-m {args.operator_offset_m}: give X,Y,Z in metres")
    return values[0], values[1], values[2]


def run(args: argparse.Namespace) -> int:
    from throwopt.services.viewer import ArmViewer, follow_live, play_track
    from throwopt.services.viewsource import LiveTrack, read_session_track

    is_live = args.session is None
    if is_live and not (args.connect or args.listen or args.config):
        raise ConfigError("give a recorded session DIR, or --connect EP to follow a teleop client")
    if args.screenshot is not None:  # checked before anything starts
        if Path(args.screenshot).suffix.lower() != ".png":
            raise ConfigError(f"--screenshot {args.screenshot}: give a .png file")
        check_output_path(args.screenshot, what="--screenshot")
    offset = _offset(args)
    model = robot_from_args(args).model
    track = None
    if not is_live:
        if not Path(args.session).is_dir():
            raise ConfigError(f"{args.session}: no such folder")
        track = read_session_track(args.session, model, operator_offset_m=offset)
    viewer = ArmViewer(model, host=args.host, port=args.port)
    session = None
    live = None
    try:
        if is_live:
            session = open_session(settings_from_args(args))
            live = LiveTrack(session, model, client=args.name, operator_offset_m=offset)
        if args.screenshot is not None:
            return _screenshot(args, viewer, track, live)
        with stop_on_signals(threading.Event(), logger=logger) as stop:
            print(f"throwopt view: open {viewer.url}", flush=True)
            timer = None
            if args.duration is not None:
                timer = threading.Timer(args.duration, stop.set)
                timer.daemon = True
                timer.start()
            try:
                if track is not None:
                    start = None if args.at is None else float(track.t_s[0]) + args.at
                    play_track(viewer, track, stop=stop, speed=args.speed, start_s=start)
                else:
                    follow_live(viewer, live, stop=stop)
            finally:
                if timer is not None:
                    timer.cancel()
        return 0
    finally:
        if live is not None:
            live.close()
        if session is not None:
            session.close()
        viewer.close()


def _screenshot(args: argparse.Namespace, viewer, track, live) -> int:  # type: ignore[no-untyped-def]
    from matplotlib import image

    from throwopt.services.browser import HeadlessBrowser

    if track is None:  # live: once --at seconds of ticks were heard (or the first)
        wait_s = args.duration or 30.0
        deadline = time.monotonic() + wait_s
        while (
            (track := live.snapshot()) is None
            or track.duration_s < (args.at or 0.0)
            or not np.all(np.isfinite(track.q_rad[-1]))  # no joint position yet
        ):
            if time.monotonic() > deadline:
                raise ConfigError(
                    f"--screenshot: no {args.at or 0:g} s of telemetry from a teleop client "
                    f"within {wait_s:g} s"
                )
            time.sleep(0.05)
        t = float(track.t_s[-1])
    else:
        t = float(track.t_s[0]) + (args.at or 0.0)
    viewer.show(track.frame_at(viewer.geometry, t))
    width, height = args.size
    with HeadlessBrowser(viewer.url, width=width, height=height):
        client = viewer.wait_for_browser(60.0)
        if client is None:
            raise ConfigError("--screenshot: the headless Chromium did not open the page in 60 s")
        try:
            picture = viewer.render(client, width=width, height=height)
        except (TimeoutError, RuntimeError) as exc:  # viser's: no frame came back
            raise ConfigError(
                f"--screenshot: the headless Chromium gave no picture ({exc})"
            ) from exc
    out = Path(args.screenshot)
    try:
        image.imsave(out, picture)
    except OSError as exc:
        raise ConfigError(f"--screenshot {out}: cannot be written ({exc})") from exc
    print(f"throwopt view: {out} ({width}x{height}, t {t - float(track.t_s[0]):.2f} s)")
    sys.stdout.flush()
    return 0
