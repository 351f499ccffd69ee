"""SIGTERM and SIGINT as a stop request: how every program ends its run cleanly."""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["stop_on_signals"]

#: The signals a program stops on: a supervisor's stop and Ctrl-C.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


@contextmanager
def stop_on_signals(
    stop: threading.Event, *, logger: logging.Logger | None = None
) -> Iterator[threading.Event]:
    """Within the block, SIGTERM and SIGINT set ``stop`` (and are logged at INFO on ``logger``,
    if given) instead of ending the process; the previous handlers are back afterwards."""

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        if logger is not None:
            logger.info("signal %d: stopping", signum)
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
