"""The leak check every test runs under: the autouse :func:`leak_check` fixture (a plugin of
``conftest.py``).

While a :class:`LeakCheck` is active it records every python-can bus (``can.BusABC``, any
interface) and every Zenoh session (``zenoh.open``) opened, and every subprocess started
(``subprocess.Popen``); the threads and ``multiprocessing`` children running when it starts are
noted, so that the simulated motor threads and children started after are told apart. At the
end, :meth:`LeakCheck.close_leaks` names what is still open or running -- each with the line that
opened it -- and closes it, so that one leak does not spill into the next test.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import sysconfig
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import FrameType
from typing import Any

import can
import pytest
import zenoh

#: Thread names of ``throwopt.sim.motors.SimulatedMotors``' real-time threads.
MOTOR_THREAD_PREFIX = "SimulatedMotors"

#: Frames in these files are not where a resource was opened: python-can, the standard library
#: (subprocess, multiprocessing, contextlib), the other installed packages, this module.
_LIBRARIES = tuple(
    {
        *(os.path.join(sysconfig.get_paths()[key], "") for key in ("stdlib", "purelib", "platlib")),
        os.path.abspath(__file__),
    }
)


@dataclass(frozen=True, slots=True)
class Opened:
    """One resource opened while a check was active.

    Attributes:
        kind: ``"can bus"``, ``"zenoh session"`` or ``"subprocess"``.
        resource: The bus, session or ``subprocess.Popen``.
        opened_at: ``path:line in function`` of the code that opened it (the innermost frame
            outside the standard library, the installed packages and this module), then the
            test's own frame if that is another one.
    """

    kind: str
    resource: Any
    opened_at: str

    def is_open(self) -> bool:
        if self.kind == "can bus":
            return not self.resource._is_shutdown
        if self.kind == "zenoh session":
            return not self.resource.is_closed()
        return self.resource.poll() is None

    def describe(self) -> str:
        if self.kind == "can bus":
            what = f"{type(self.resource).__name__} on {self.resource.channel_info!r}"
        elif self.kind == "zenoh session":
            what = f"session {self.resource.info.zid()}"
        else:
            what = f"pid {self.resource.pid}: {' '.join(map(str, self.resource.args))[:160]}"
        return f"{self.kind} {what}, opened at {self.opened_at}"

    def close(self) -> None:
        if self.kind == "can bus":
            self.resource.shutdown()
        elif self.kind == "zenoh session":
            self.resource.close()
        else:
            self.resource.kill()
            self.resource.wait(10.0)


def _opened_at(frame: FrameType | None) -> str:
    innermost = ""
    while frame is not None:
        path = frame.f_code.co_filename
        if not path.startswith(_LIBRARIES):
            site = f"{os.path.relpath(path)}:{frame.f_lineno} in {frame.f_code.co_name}"
            innermost = innermost or site
            if os.path.basename(path).startswith("test_"):
                return innermost if site == innermost else f"{innermost} (test {site})"
        frame = frame.f_back
    return innermost or "?"


class LeakCheck:
    """Records what is opened between ``__enter__`` and ``__exit__``; checks nest.

    ``__enter__`` wraps ``can.BusABC.__init__``, ``zenoh.open`` and ``subprocess.Popen.__init__``
    (``__exit__`` puts the originals back).
    """

    def __init__(self) -> None:
        self.opened: list[Opened] = []
        self._restore: list[Callable[[], None]] = []
        self._threads: set[threading.Thread] = set()
        self._children: set[int] = set()

    def __enter__(self) -> LeakCheck:
        self._threads = set(threading.enumerate())
        self._children = {p.pid for p in multiprocessing.active_children() if p.pid is not None}
        self._wrap_init(can.BusABC, "can bus")
        self._wrap_init(subprocess.Popen, "subprocess")
        original_open = zenoh.open

        def open_session(*args: Any, **kwargs: Any) -> zenoh.Session:
            session = original_open(*args, **kwargs)
            self._record("zenoh session", session)
            return session

        zenoh.open = open_session
        self._restore.append(lambda: setattr(zenoh, "open", original_open))
        return self

    def __exit__(self, *exc_info: object) -> None:
        while self._restore:
            self._restore.pop()()

    def _wrap_init(self, cls: type, kind: str) -> None:
        original = cls.__dict__["__init__"]

        def init(instance: Any, *args: Any, **kwargs: Any) -> None:
            original(instance, *args, **kwargs)
            self._record(kind, instance)

        cls.__init__ = init  # type: ignore[misc]
        self._restore.append(lambda: setattr(cls, "__init__", original))

    def _record(self, kind: str, resource: Any) -> None:
        self.opened.append(Opened(kind, resource, _opened_at(sys._getframe(1))))

    def leaks(self) -> list[str]:
        """What is still open or running, one description each (empty: nothing leaked)."""
        found = [opened.describe() for opened in self.opened if opened.is_open()]
        found += [
            f"simulated motor thread {thread.name} still running"
            for thread in threading.enumerate()
            if thread not in self._threads and thread.name.startswith(MOTOR_THREAD_PREFIX)
        ]
        found += [
            f"multiprocessing child {child.name} (pid {child.pid}) still running"
            for child in multiprocessing.active_children()
            if child.pid not in self._children
        ]
        return found

    def close_leaks(self) -> list[str]:
        """:meth:`leaks`, after which the buses, sessions and processes among them are closed
        (shut down, closed, killed) and the ``multiprocessing`` children killed."""
        found = self.leaks()
        for opened in self.opened:
            if opened.is_open():
                opened.close()
        for child in multiprocessing.active_children():
            if child.pid not in self._children:
                child.kill()
                child.join(10.0)
        return found


@pytest.fixture(autouse=True)
def leak_check(request: pytest.FixtureRequest) -> Iterator[LeakCheck]:
    """Records what the test (and its function-scoped fixtures) open; at its end fails it if a
    bus, session, subprocess, motor thread or multiprocessing child is left, after closing it."""
    with LeakCheck() as check:
        yield check
    leaks = check.close_leaks()
    if leaks:
        pytest.fail(
            f"{request.node.nodeid} left {len(leaks)} open:\n  " + "\n  ".join(leaks),
            pytrace=False,
        )
