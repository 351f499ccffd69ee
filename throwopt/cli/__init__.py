"""The ``throwopt`` command line.

Each sub-command lives in its own module of this package (``throwopt/cli/<name>.py``) and exposes
``add_parser(subparsers)``, which registers the sub-command and sets ``func`` to a
``run(args) -> int``. Errors of throwopt (:class:`~throwopt.errors.ThrowoptError`) are printed as
one line and exit with status 2: bad input never shows a traceback.
"""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import logging
import os
import signal
import sys
from collections.abc import Sequence

from throwopt.errors import ThrowoptError
from throwopt.jsonio import check_output_path
from throwopt.threads import limit_blas_threads

#: Sub-command modules, in the order ``--help`` lists them.
COMMANDS = (
    "model",
    "plan",
    "envelope",
    "detect",
    "calibrate",
    "synthesize",
    "simulate",
    "bench",
    "serve",
    "teleop",
    "replay_can",
    "robot",
    "bridge",
    "watch",
    "view",
    "evaluate",
    "demo",
    "security",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="throwopt",
        description="Assisted teleoperated throwing with a 4-DoF AK80 arm.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"throwopt.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"throwopt.cli.{name}":
                continue  # not built yet
            raise
        module.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    if hasattr(signal, "SIGUSR1"):  # `kill -USR1 PID`: every thread's stack on stderr
        try:
            faulthandler.register(signal.SIGUSR1, all_threads=True)
        except (OSError, ValueError, AttributeError):  # a stderr without a file (captured)
            pass
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2
    # every program runs beside others on few cores: BLAS on one thread (throwopt.threads)
    limit_blas_threads(1)
    try:
        # an output that cannot be written is said before the work, not after it
        check_output_path(getattr(args, "json", None), what="--json")
        return int(args.func(args) or 0)
    except ThrowoptError as exc:
        print(f"throwopt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"throwopt {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (`throwopt ... | head`): stop without a traceback,
        # and keep Python's own flush at exit from raising again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
