"""The demo's child processes: ``throwopt`` programs started here and stopped by their own pid.

:class:`ChildProcess` runs ``throwopt <args>`` with this interpreter, collects its JSON stdout
lines as events (:meth:`~ChildProcess.wait_event`) and keeps the tail of its stderr for the
error that says why it did not answer. It is stopped through its own pid only: SIGTERM, then
SIGKILL when it does not exit in time. :func:`free_port` and :func:`endpoint` give the loopback
endpoints the children listen on; :func:`process_cpu_s` reads a child's CPU time from
``/proc``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from throwopt.errors import ThrowoptError

__all__ = [
    "LOOPBACK",
    "ChildProcess",
    "DemoError",
    "cpu_used_s",
    "endpoint",
    "free_port",
    "process_cpu_s",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

LOOPBACK = "127.0.0.1"


class DemoError(ThrowoptError):
    """A part of the demo failed to start or to answer."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOOPBACK, 0))
        return int(sock.getsockname()[1])


def endpoint(port: int) -> str:
    """``tcp/127.0.0.1:PORT``, a Zenoh endpoint on loopback."""
    return f"tcp/{LOOPBACK}:{port}"


class ChildProcess:
    """``throwopt <args>`` as a child process; its JSON stdout lines are collected as events.

    Stopped only through its own pid: SIGTERM, then SIGKILL if it does not exit in time.
    """

    def __init__(self, args: Sequence[str], *, name: str, env: dict[str, str] | None = None):
        full_env = dict(os.environ)
        full_env["PYTHONUNBUFFERED"] = "1"
        full_env.update(env or {})
        self.name = name
        self.args = list(args)
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import sys; from throwopt.cli import main; sys.exit(main())",
                *self.args,
            ],
            env=full_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.seen: list[dict[str, Any]] = []
        self.stderr: list[str] = []
        self._threads = [
            threading.Thread(target=self._pump_stdout, daemon=True),
            threading.Thread(target=self._pump_stderr, daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        logger.info("%s started, pid %d: throwopt %s", name, self.pid, " ".join(self.args))

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    @property
    def is_running(self) -> bool:
        return self.process.poll() is None

    def _pump_stdout(self) -> None:
        assert self.process.stdout is not None  # set by Popen(stdout=PIPE)
        for line in self.process.stdout:
            with contextlib.suppress(ValueError):
                event = json.loads(line)
                if isinstance(event, dict):
                    self.events.put(event)

    def _pump_stderr(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.stderr.append(line)
            del self.stderr[:-200]

    def wait_event(self, name: str, timeout_s: float) -> dict[str, Any]:
        """The first event ``{"event": name}``; raises :class:`DemoError` after ``timeout_s``."""
        for event in self.seen:
            if event.get("event") == name:
                return event
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                event = self.events.get(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                if not self.is_running and self.events.empty():
                    break
                continue
            self.seen.append(event)
            if event.get("event") == name:
                return event
        tail = "".join(self.stderr[-15:])
        raise DemoError(
            f"{self.name} (pid {self.pid}) gave no {name!r} within {timeout_s:.0f} s "
            f"(exit code {self.process.poll()}); its last error output:\n{tail}"
        )

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGTERM this pid, wait; SIGKILL this pid if needed. Returns the exit code."""
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                logger.warning("%s pid %d ignored SIGTERM: SIGKILL", self.name, self.pid)
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGKILL)
                self.process.wait(timeout_s)
        for thread in self._threads:
            thread.join(2.0)
        return self.process.returncode


def cpu_used_s(start_s: float | None, end_s: float | None) -> float | None:
    """The CPU time between two readings of :func:`process_cpu_s` [s] (``None``: one missing)."""
    return None if start_s is None or end_s is None else end_s - start_s


def process_cpu_s(pid: int) -> float | None:
    """The CPU time the process ``pid`` has used so far (user + system, its threads) [s], from
    ``/proc/PID/stat``; ``None`` where that cannot be read."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None
