"""Test doubles and process helpers for the Zenoh service tests (tests only, never shipped).

* :class:`FakePlanner` — a clearly named stand-in for ``throwopt.planner.Planner``: instant,
  deterministic plans of realistic size, and every status on request (see its docstring), so
  the service's mapping and its behaviour under faults and load are tested without depending on
  solver timing. The real planner is exercised end to end in ``test_planner_service.py`` too.
* :func:`cli_popen`, :func:`run_cli` — ``throwopt <args>`` as a subprocess of this interpreter.
* :class:`ServiceProcess` — a ``throwopt`` sub-command run as a subprocess, its stdout lines
  collected by a thread (JSON events parsed), stopped by its own pid. :func:`planner_process` is
  the planner service so; :func:`serve_planner` (the ``planner_service`` fixture) also waits
  until it answers and connects a client session; :func:`in_process_planner` is a
  ``PlannerService`` in this process.
* :func:`free_port`, :func:`endpoint`, :func:`session`, :func:`poll` — loopback Zenoh pieces.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from throwopt.net.planclient import ZenohPlanner
from throwopt.net.transport import SessionSettings, open_session
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Frames, Plan, PlanStatus, Release

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")
FAKE_FACTORY = "service_doubles:FakePlanner"

#: Request values that make :class:`FakePlanner` return a given status.
FAILED_AZIMUTH_DEG = 123.0
INVALID_ELEVATION_DEG = -45.0
TIMEOUT_AZIMUTH_DEG = -123.0
RAISING_AZIMUTH_DEG = 77.0
MAX_FAKE_SPEED_MPS = 8.0


def fake_plan(request: PlanRequest, *, samples: int = 600, frames: int = 60) -> Plan:
    """A deterministic OK plan of realistic size for ``request`` (not physics)."""
    t = np.arange(samples) * 1e-3
    phase = np.outer(t, np.arange(1, 5)) + np.deg2rad(request.azimuth_deg)
    q = 0.5 * np.sin(phase)
    dq = 0.5 * np.cos(phase) * np.arange(1, 5)
    ddq = -0.5 * np.sin(phase) * np.arange(1, 5) ** 2
    tau = 2.0 * np.cos(phase) + request.speed_mps
    k = np.arange(frames)
    release_index = frames // 2
    return Plan(
        status=PlanStatus.OK,
        message="",
        solve_time_ms=1.5,
        request=request,
        joint_names=JOINTS,
        urdf="robot/urdf/agile_arm.urdf",
        ball_frame="ball",
        t_s=t,
        q_rad=q,
        dq_rad_s=dq,
        ddq_rad_s2=ddq,
        tau_nm=tau,
        release=Release(
            t_s=release_index * 0.01,
            q_rad=q[release_index * 10],
            dq_rad_s=dq[release_index * 10],
            ball_position_m=np.array([0.3, -0.1, 0.5]),
            ball_velocity_mps=request.target_velocity_mps(),
        ),
        frames=Frames(
            period_s=0.01,
            t_s=k * 0.01,
            q_rad=q[k * (samples // frames)],
            dq_rad_s=dq[k * (samples // frames)],
            tau_ff_nm=tau[k * (samples // frames)],
            kp_nm_rad=np.full(4, 30.0),
            kd_nm_s_rad=np.full(4, 1.5),
            release_index=release_index,
        ),
        max_speed_mps=MAX_FAKE_SPEED_MPS,
        solver="fake",
        iterations=7,
    )


def _empty(status: PlanStatus, message: str, request: PlanRequest) -> Plan:
    return Plan(
        status=status,
        message=message,
        solve_time_ms=0.1,
        request=request,
        joint_names=JOINTS,
        urdf="robot/urdf/agile_arm.urdf",
        ball_frame="ball",
        max_speed_mps=MAX_FAKE_SPEED_MPS if status is PlanStatus.INFEASIBLE else None,
        solver="fake",
    )


class FakePlanner:
    """Test double of ``throwopt.planner.Planner``.

    ``speed_mps > 8`` -> INFEASIBLE (max 8 m/s); ``azimuth_deg == 123`` -> FAILED;
    ``elevation_deg == -45`` -> INVALID; ``azimuth_deg == -123`` -> TIMEOUT;
    ``azimuth_deg == 77`` -> raises RuntimeError; anything else -> OK (:func:`fake_plan`).
    """

    def __init__(self, model: object | None = None) -> None:
        self.calls = 0

    def solve(self, request: PlanRequest) -> Plan:
        """The plan for ``request``, with the time this call took as its ``solve_time_ms`` (a
        round trip through a service is then never shorter than the solve it reports)."""
        started_s = time.perf_counter()
        plan = self._answer(request)
        return dataclasses.replace(plan, solve_time_ms=1e3 * (time.perf_counter() - started_s))

    def _answer(self, request: PlanRequest) -> Plan:
        self.calls += 1
        if request.azimuth_deg == RAISING_AZIMUTH_DEG:
            raise RuntimeError("fake planner exploded on purpose")
        if request.azimuth_deg == FAILED_AZIMUTH_DEG:
            return _empty(PlanStatus.FAILED, "fake: solver did not converge", request)
        if request.azimuth_deg == TIMEOUT_AZIMUTH_DEG:
            return _empty(PlanStatus.TIMEOUT, "fake: no solution within 5 ms", request)
        if request.elevation_deg == INVALID_ELEVATION_DEG:
            return _empty(PlanStatus.INVALID, "fake: start_q_rad[3]=-0.2 below 0 rad", request)
        if request.speed_mps > MAX_FAKE_SPEED_MPS:
            return _empty(
                PlanStatus.INFEASIBLE,
                f"fake: speed_mps={request.speed_mps} exceeds {MAX_FAKE_SPEED_MPS}",
                request,
            )
        return fake_plan(request)


class BrokenPlanner(FakePlanner):
    """Test double of a planner that answers at once and never has a plan (FAILED)."""

    def solve(self, request: PlanRequest) -> Plan:
        self.calls += 1
        return _empty(PlanStatus.FAILED, "fake: broken on purpose", request)


# --------------------------------------------------------------------------------------------
# processes and sessions


_ISSUED_PORTS: set[tuple[socket.SocketKind, int]] = set()


def free_port(kind: socket.SocketKind = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that is free now (TCP, or UDP with ``socket.SOCK_DGRAM``), and not
    one this function returned before in this test run (the kernel may hand one out twice)."""
    while True:
        with socket.socket(socket.AF_INET, kind) as sock:
            sock.bind(("127.0.0.1", 0))
            port = int(sock.getsockname()[1])
        if (kind, port) not in _ISSUED_PORTS:
            _ISSUED_PORTS.add((kind, port))
            return port


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def session(*, listen: Sequence[str] = (), connect: Sequence[str] = (), mode: str | None = None):
    """A loopback Zenoh session (multicast off); the caller closes it."""
    return open_session(SessionSettings(mode=mode, listen=tuple(listen), connect=tuple(connect)))


def poll(predicate: Callable[[], Any], *, timeout_s: float, interval_s: float = 0.02) -> Any:
    """Call ``predicate`` until it returns a truthy value or ``timeout_s`` passes (then None)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            return None
        time.sleep(interval_s)


def cli_popen(
    args: Sequence[str],
    *,
    env: dict[str, str] | None = None,
    merge_stderr: bool = False,
    preexec_fn: Callable[[], None] | None = None,
) -> subprocess.Popen[str]:
    """``throwopt <args>`` started as a subprocess of this interpreter, in the repository, with
    ``tests/`` on its ``PYTHONPATH`` (for ``--planner-factory service_doubles:...``), unbuffered,
    stdout and stderr piped as text (``merge_stderr``: stderr into stdout); ``env`` is added to
    this process's environment. The caller waits for it or kills it."""
    full_env = dict(os.environ)
    full_env["PYTHONPATH"] = os.pathsep.join(
        [str(TESTS), str(ROOT), full_env.get("PYTHONPATH", "")]
    )
    full_env["PYTHONUNBUFFERED"] = "1"
    full_env.update(env or {})
    return subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from throwopt.cli import main; sys.exit(main())",
            *args,
        ],
        cwd=ROOT,
        env=full_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT if merge_stderr else subprocess.PIPE,
        text=True,
        preexec_fn=preexec_fn,
    )


def run_cli(
    args: Sequence[str], *, timeout_s: float, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """``throwopt <args>`` run to its end (:func:`cli_popen`): its exit code, stdout and stderr.
    Fails the test, with what the process wrote, if it is not done within ``timeout_s`` [s]
    (it is killed then)."""
    process = cli_popen(args, env=env)
    try:
        stdout, stderr = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        stdout, stderr = process.communicate()
        raise AssertionError(
            f"throwopt {' '.join(args)} did not end within {timeout_s} s; stdout:\n"
            f"{stdout[-3000:]}\nstderr:\n{stderr[-3000:]}"
        ) from None
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


class ServiceProcess:
    """``throwopt <args>`` as a subprocess; stdout lines are collected, JSON ones parsed."""

    def __init__(self, args: Sequence[str], *, env: dict[str, str] | None = None) -> None:
        self.args = list(args)
        self.process = cli_popen(self.args, env=env)
        self.lines: queue.Queue[str] = queue.Queue()
        self.stderr: list[str] = []
        self._threads = [
            threading.Thread(target=self._pump, args=(self.process.stdout, True), daemon=True),
            threading.Thread(target=self._pump, args=(self.process.stderr, False), daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        self.events: list[dict[str, Any]] = []

    @property
    def pid(self) -> int:
        return self.process.pid

    def _pump(self, stream: Any, is_stdout: bool) -> None:
        for line in stream:
            if is_stdout:
                self.lines.put(line)
            else:
                self.stderr.append(line)

    def wait_event(self, name: str, timeout_s: float) -> dict[str, Any]:
        """The first stdout JSON line with ``"event": name``; fails after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        for event in self.events:
            if event.get("event") == name:
                return event
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(0.0, min(0.1, deadline - time.monotonic())))
            except queue.Empty:
                if self.process.poll() is not None and self.lines.empty():
                    break
                continue
            try:
                event = json.loads(line)
            except ValueError:
                continue
            if isinstance(event, dict):
                self.events.append(event)
                if event.get("event") == name:
                    return event
        raise AssertionError(
            f"no {name!r} event from throwopt {' '.join(self.args)} within {timeout_s} s "
            f"(exit code {self.process.poll()}); stderr:\n{''.join(self.stderr[-40:])}"
        )

    def terminate(self, timeout_s: float = 20.0) -> int:
        """SIGTERM, wait; SIGKILL if it does not exit. Returns the exit code.

        A process still there after ``timeout_s`` is first asked for its threads' stacks
        (SIGUSR1: ``throwopt.cli.main`` registers faulthandler for it); they are printed with
        its stderr, so the test's failure says where it hung.
        """
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.send_signal(signal.SIGUSR1)
                time.sleep(1.0)
                self.process.kill()
                self.process.wait(timeout_s)
                for thread in self._threads:
                    thread.join(2.0)
                print(
                    f"throwopt {' '.join(self.args)} did not exit within {timeout_s} s of "
                    f"SIGTERM; its stderr:\n{''.join(self.stderr[-120:])}"
                )
        for thread in self._threads:
            thread.join(2.0)
        return int(self.process.returncode)

    def kill(self) -> None:
        """SIGKILL (a crash), wait."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10.0)
        for thread in self._threads:
            thread.join(2.0)

    def __enter__(self) -> ServiceProcess:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.kill()


def planner_process(port: int, *extra: str, factory: str | None = FAKE_FACTORY) -> ServiceProcess:
    """``throwopt serve planner --listen tcp/127.0.0.1:<port>`` with the fake planner."""
    args = ["serve", "planner", "--listen", endpoint(port), *extra]
    if factory is not None:
        args += ["--planner-factory", factory]
    return ServiceProcess(args)


#: A request the fake planner answers OK: a service answering it is serving.
SERVED_REQUEST = PlanRequest(azimuth_deg=10.0, elevation_deg=25.0, speed_mps=4.0)


def wait_until_served(planner: ZenohPlanner, timeout_s: float = 20.0) -> None:
    """Poll ``planner`` with :data:`SERVED_REQUEST` until a usable plan comes back; fail after
    ``timeout_s`` [s] (Zenoh may route the first queries nowhere)."""
    ok = poll(
        lambda: planner.plan(SERVED_REQUEST, timeout_s=0.5).status.is_usable, timeout_s=timeout_s
    )
    assert ok, "the planner service never answered a valid request"


@dataclass(frozen=True, slots=True)
class ServedPlanner:
    """A planner service process that answers, and a client session connected to it.

    Attributes:
        process: ``throwopt serve planner ...``.
        port: Its listen port on 127.0.0.1.
        session: The client session (connected to :attr:`port`).
    """

    process: ServiceProcess
    port: int
    session: zenoh.Session


@contextlib.contextmanager
def serve_planner(
    *extra: str, factory: str | None = FAKE_FACTORY, ready_timeout_s: float = 60.0
) -> Iterator[ServedPlanner]:
    """:func:`planner_process` on a free port, once it has said ``ready`` and answered
    :data:`SERVED_REQUEST` through a client session; at exit the session is closed and the
    process killed."""
    port = free_port()
    process = planner_process(port, *extra, factory=factory)
    try:
        process.wait_event("ready", ready_timeout_s)
        zsession = session(connect=[endpoint(port)])
        try:
            wait_until_served(ZenohPlanner(zsession, timeout_s=0.5))
            yield ServedPlanner(process, port, zsession)
        finally:
            zsession.close()
    finally:
        process.kill()


@contextlib.contextmanager
def in_process_planner(
    factory: Callable[[], object], **options: object
) -> Iterator[tuple[Any, zenoh.Session]]:
    """A ``PlannerService`` of ``factory``'s planners (no warm-up) in this process, on a
    loopback session of its own, and a client session connected to it; stopped and closed
    after (``stop`` may have been called already)."""
    from throwopt.services.planner import PlannerService

    port = free_port()
    server = session(listen=[endpoint(port)])
    try:
        client = session(connect=[endpoint(port)])
        try:
            service = PlannerService(server, factory, warm_up=False, **options)  # type: ignore[arg-type]
            service.start()
            try:
                yield service, client
            finally:
                service.stop()
        finally:
            client.close()
    finally:
        server.close()
