"""``throwopt watch --connect EP``: a live status of every teleop client on the network
(:mod:`throwopt.services.watch`): one line per client every ``--every-s``, until
``--duration`` or SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import logging
import sys
import threading

from throwopt.net.transport import add_zenoh_arguments, open_session, settings_from_args
from throwopt.options import positive_float
from throwopt.services.signals import stop_on_signals
from throwopt.services.watch import run_watch

__all__ = ["add_parser", "run"]

logger = logging.getLogger(__name__)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("watch", help="a live status of every teleop client")
    add_zenoh_arguments(parser)
    parser.add_argument(
        "--every-s", type=positive_float, default=1.0, help="seconds between lines (1)"
    )
    parser.add_argument(
        "--duration", type=positive_float, default=None, metavar="S", help="stop after S s"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    with stop_on_signals(threading.Event(), logger=logger) as stop:
        session = open_session(settings)
        try:
            run_watch(
                session,
                duration_s=args.duration,
                every_s=args.every_s,
                stop=stop,
                say=lambda line: print(line, flush=True),
            )
        finally:
            session.close()
    sys.stdout.flush()
    return 0
