"""The simulated robot in its own process, on a python-can bus that crosses processes.

Why: in one process the simulated motors' physics thread (2 kHz of Pinocchio) and the 100 Hz
control loop share the GIL, and the loop's period jitter reached 20 ms. Here the simulated AK80s
(:class:`throwopt.sim.motors.SimulatedMotors`) and the arm (:class:`throwopt.sim.physics.ArmSimulator`)
run in a child process (``multiprocessing`` with ``spawn``) and answer MIT frames in real time, on
a :class:`throwopt.sim.loopback.LoopbackBus` (TCP on 127.0.0.1).

:class:`SimulatedRobotProcess` starts the child, which opens the hub on a free port, starts the
motors' real-time thread and reports its channel; :meth:`~SimulatedRobotProcess.open_bus` gives
the parent a connected bus. The parent talks to the child on a pipe (state snapshots, fault
injection, stop). :meth:`~SimulatedRobotProcess.stop` asks the child to stop, waits for it, and
only if it does not end escalates to SIGTERM then SIGKILL of *that* pid. A child whose parent dies
sees its pipe close and stops by itself.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from throwopt.errors import ThrowoptError
from throwopt.sim.loopback import LOOPBACK_HOST, LoopbackBus

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["RobotSnapshot", "SimulatedRobotError", "SimulatedRobotProcess"]


class SimulatedRobotError(ThrowoptError):
    """The simulated robot's process failed to start, answer or stop."""


@dataclass(frozen=True, slots=True)
class RobotSnapshot:
    """The simulated robot's state as the child process saw it.

    Attributes:
        t_s: Simulation time [s] (the child's monotonic clock mapped onto it).
        q_rad, dq_rad_s, tau_nm: Joint state and applied torque (URDF order) [rad], [rad/s],
            [N m].
        ball: The ball (``None`` without one): ``is_held``, ``has_landed``, ``position_m``,
            ``velocity_mps``, and ``release`` (``t_s``, ``position_m``, ``velocity_mps``,
            ``cause``) once released.
        motors: :class:`throwopt.sim.motors.SimulatedMotorsStats` as a dict.
        pid: The child's process id.
    """

    t_s: float
    q_rad: np.ndarray = field(repr=False)
    dq_rad_s: np.ndarray = field(repr=False)
    tau_nm: np.ndarray = field(repr=False)
    ball: dict[str, Any] | None
    motors: dict[str, int]
    pid: int


def _snapshot(simulator: Any, motors: Any) -> dict[str, Any]:
    with motors.lock:
        ball = simulator.ball
        state: dict[str, Any] = {
            "t_s": float(simulator.t_s),
            "q_rad": simulator.q_rad.tolist(),
            "dq_rad_s": simulator.dq_rad_s.tolist(),
            "tau_nm": simulator.tau_nm.tolist(),
            "ball": None,
        }
        if ball is not None:
            release = ball.release
            state["ball"] = {
                "is_held": bool(ball.is_held),
                "has_landed": bool(ball.has_landed),
                "position_m": ball.position_m.tolist(),
                "velocity_mps": ball.velocity_mps.tolist(),
                "release": None
                if release is None
                else {
                    "t_s": release.t_s,
                    "position_m": release.position_m.tolist(),
                    "velocity_mps": release.velocity_mps.tolist(),
                    "cause": release.cause,
                },
            }
    state["motors"] = asdict(motors.stats)
    state["pid"] = os.getpid()
    return state


def _child_main(conn: multiprocessing.connection.Connection, settings: dict[str, Any]) -> None:
    """The child process: hub bus, arm, motors' real-time thread; serves the pipe until told to
    stop or until the parent is gone."""
    from throwopt.robot.model import load_model
    from throwopt.sim.motors import SimulatedMotors
    from throwopt.sim.physics import ArmSimulator

    bus: LoopbackBus | None = None
    motors: SimulatedMotors | None = None
    try:
        model = load_model(settings["urdf"])
        simulator = ArmSimulator(
            model, settings["q0_rad"], with_ball=settings["with_ball"], dt_s=settings["dt_s"]
        )
        bus = LoopbackBus(f"tcp:{LOOPBACK_HOST}:0", listen=True)
        motors = SimulatedMotors(
            bus,
            simulator,
            can_ids=settings["can_ids"] or model.arm.can_ids,
            models=settings["models"] or [a or "AK80-9" for a in model.actuators],
            reply_dlc=settings["reply_dlc"],
            step_s=settings["dt_s"],
            clock=time.perf_counter,
        )
        # The physics makes no reference cycles: the cyclic collector's pauses (tens of ms
        # with the model loaded) would only stall the motors' replies.
        gc.collect()
        gc.freeze()
        gc.disable()
        motors.start()
        conn.send(("ready", bus.channel, os.getpid()))
        load_ball_s = settings.get("ball_load_s")
        load_ball_at_s = None if load_ball_s is None else time.monotonic() + load_ball_s
        while True:
            try:
                if load_ball_at_s is not None:
                    # the ball goes into the head once the motors hold the arm
                    wait_s = load_ball_at_s - time.monotonic()
                    if wait_s <= 0.0:
                        with motors.lock:
                            simulator.load_ball()
                        load_ball_at_s = None
                        continue
                    if not conn.poll(wait_s):
                        continue
                request = conn.recv()
            except (EOFError, OSError):
                logger.info("simulated robot: the parent is gone, stopping")
                break
            kind = request[0]
            if kind == "stop":
                break
            try:
                if kind == "snapshot":
                    conn.send(("ok", _snapshot(simulator, motors)))
                elif kind == "set_silent":
                    motors.set_silent(request[1], request[2])
                    conn.send(("ok", None))
                elif kind == "set_error":
                    motors.set_error(request[1], request[2])
                    conn.send(("ok", None))
                else:
                    conn.send(("error", f"unknown request {kind!r}"))
            except ThrowoptError as exc:
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
        motors.stop()
        final = _snapshot(simulator, motors)
        with contextlib.suppress(OSError, BrokenPipeError):
            conn.send(("stopped", final))
    except Exception as exc:  # reported to the parent; the child must not die mute
        logger.exception("simulated robot process failed")
        with contextlib.suppress(OSError, BrokenPipeError):
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        if motors is not None and motors.is_running:
            with contextlib.suppress(ThrowoptError):
                motors.stop()
        if bus is not None:
            bus.shutdown()
        conn.close()


class SimulatedRobotProcess:
    """The simulated AK80s and arm in a child process, reachable on a :class:`LoopbackBus`.

    Args:
        q0_rad: Start joint positions [rad] (URDF order).
        with_ball: Put the ball in the lacrosse head.
        dt_s: Physics step [s].
        urdf: URDF path (default: the package's).
        can_ids, models: The motors' ids and models (default: the model's).
        reply_dlc: Reply length (6, 7 or 8).
        ball_load_s: Without ``with_ball``, put the ball into the head this long after the
            motors start [s] (``None``: never), once they hold the arm.
        start_timeout_s: How long the child may take to import, load the model and open its
            bus [s].

    Use as a context manager or call :meth:`start` / :meth:`stop`. Not thread-safe: one
    thread talks to the child's pipe.
    """

    def __init__(
        self,
        q0_rad: Sequence[float],
        *,
        with_ball: bool = True,
        dt_s: float = 5e-4,
        urdf: str | None = None,
        can_ids: Sequence[int] | None = None,
        models: Sequence[str] | None = None,
        reply_dlc: int = 8,
        ball_load_s: float | None = None,
        start_timeout_s: float = 60.0,
    ) -> None:
        q0 = [float(x) for x in q0_rad]
        if not all(math.isfinite(x) for x in q0):
            raise SimulatedRobotError(f"q0_rad={q0_rad!r} must be finite")
        if not (math.isfinite(start_timeout_s) and start_timeout_s > 0):
            raise SimulatedRobotError(f"start_timeout_s={start_timeout_s} must be > 0 s")
        self._settings: dict[str, Any] = {
            "q0_rad": q0,
            "with_ball": bool(with_ball),
            "dt_s": float(dt_s),
            "urdf": urdf,
            "can_ids": None if can_ids is None else [int(i) for i in can_ids],
            "models": None if models is None else list(models),
            "reply_dlc": int(reply_dlc),
            "ball_load_s": None if with_ball or ball_load_s is None else float(ball_load_s),
        }
        self._start_timeout_s = float(start_timeout_s)
        self._process: multiprocessing.process.BaseProcess | None = None
        self._conn: multiprocessing.connection.Connection | None = None
        self._channel: str | None = None
        self._pid: int | None = None
        self._buses: list[LoopbackBus] = []
        self.final_snapshot: RobotSnapshot | None = None

    # ------------------------------------------------------------------ state
    @property
    def channel(self) -> str:
        """The hub's channel (``"tcp:127.0.0.1:PORT"``) once started."""
        if self._channel is None:
            raise SimulatedRobotError("the simulated robot is not started")
        return self._channel

    @property
    def pid(self) -> int | None:
        """The child's process id (``None`` before start)."""
        return self._pid

    @property
    def is_alive(self) -> bool:
        return self._process is not None and self._process.is_alive()

    # ------------------------------------------------------------------ life cycle
    def start(self) -> str:
        """Start the child and wait until its motors answer; returns the channel."""
        if self._process is not None:
            raise SimulatedRobotError("the simulated robot was already started")
        context = multiprocessing.get_context("spawn")
        parent_conn, child_conn = context.Pipe(duplex=True)
        process = context.Process(
            target=_child_main,
            args=(child_conn, self._settings),
            name="throwopt-simulated-robot",
            daemon=True,
        )
        process.start()
        child_conn.close()
        pid = process.pid
        self._process, self._conn, self._pid = process, parent_conn, pid
        try:
            if not parent_conn.poll(self._start_timeout_s):
                raise SimulatedRobotError(
                    f"the simulated robot (pid {pid}) did not start within "
                    f"{self._start_timeout_s} s"
                )
            reply = parent_conn.recv()
        except (EOFError, OSError, SimulatedRobotError) as exc:
            self._end_child(timeout_s=2.0)
            if isinstance(exc, SimulatedRobotError):
                raise
            raise SimulatedRobotError(
                f"the simulated robot (pid {pid}) died while starting (with the spawn start "
                "method the main module must guard its code with if __name__ == '__main__')"
            ) from exc
        if reply[0] != "ready":
            self._end_child(timeout_s=2.0)
            raise SimulatedRobotError(f"the simulated robot failed to start: {reply[1]}")
        self._channel = str(reply[1])
        logger.info("simulated robot pid %s on %s", pid, self._channel)
        return self._channel

    def open_bus(self, **kwargs: Any) -> LoopbackBus:
        """A bus connected to the robot's hub (closed by :meth:`stop` if still open)."""
        bus = LoopbackBus(self.channel, **kwargs)
        self._buses.append(bus)
        return bus

    def stop(self, timeout_s: float = 5.0) -> RobotSnapshot | None:
        """Stop the child (politely, then SIGTERM, then SIGKILL of its pid) and close the
        buses opened here. Returns the child's last snapshot if it stopped cleanly."""
        for bus in self._buses:
            bus.shutdown()
        self._buses.clear()
        if self._process is None:
            return self.final_snapshot
        conn = self._conn
        if conn is not None and self._process.is_alive():
            with contextlib.suppress(OSError, BrokenPipeError):
                conn.send(("stop",))
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                try:
                    if not conn.poll(max(0.0, deadline - time.monotonic())):
                        break
                    reply = conn.recv()
                except (EOFError, OSError):
                    break
                if reply[0] == "stopped":
                    self.final_snapshot = _as_snapshot(reply[1])
                    break
        self._end_child(timeout_s=timeout_s)
        return self.final_snapshot

    def _end_child(self, timeout_s: float) -> None:
        process = self._process
        if process is not None:
            process.join(timeout_s)
            if process.is_alive():
                logger.warning("simulated robot pid %s did not stop: SIGTERM", process.pid)
                process.terminate()  # SIGTERM to this child's own pid
                process.join(2.0)
            if process.is_alive():
                logger.warning("simulated robot pid %s ignored SIGTERM: SIGKILL", process.pid)
                process.kill()
                process.join(2.0)
            process.close()
        if self._conn is not None:
            self._conn.close()
        self._process = None
        self._conn = None

    def close(self) -> None:
        """:meth:`stop`, for owners that close what they hold (a service's closers)."""
        self.stop()

    def __enter__(self) -> SimulatedRobotProcess:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ requests
    def _ask(self, request: tuple[Any, ...], timeout_s: float) -> Any:
        conn = self._conn
        if conn is None or not self.is_alive:
            raise SimulatedRobotError("the simulated robot is not running")
        conn.send(request)
        if not conn.poll(timeout_s):
            raise SimulatedRobotError(f"no answer to {request[0]!r} within {timeout_s} s")
        kind, payload = conn.recv()
        if kind != "ok":
            raise SimulatedRobotError(f"{request[0]}: {payload}")
        return payload

    def snapshot(self, timeout_s: float = 2.0) -> RobotSnapshot:
        """The robot's state now."""
        return _as_snapshot(self._ask(("snapshot",), timeout_s))

    def set_silent(self, motor_id: int, is_silent: bool = True, timeout_s: float = 2.0) -> None:
        """Make a motor ignore every frame (as if unplugged), or undo it."""
        self._ask(("set_silent", int(motor_id), bool(is_silent)), timeout_s)

    def set_error(self, motor_id: int, error_code: int, timeout_s: float = 2.0) -> None:
        """Make a motor report ``error_code`` (non-zero: limp and deaf to commands)."""
        self._ask(("set_error", int(motor_id), int(error_code)), timeout_s)


def _as_snapshot(state: dict[str, Any]) -> RobotSnapshot:
    arrays = {}
    for name in ("q_rad", "dq_rad_s", "tau_nm"):
        array = np.asarray(state[name], dtype=float)
        array.setflags(write=False)
        arrays[name] = array
    return RobotSnapshot(
        t_s=float(state["t_s"]),
        ball=state["ball"],
        motors=dict(state["motors"]),
        pid=int(state["pid"]),
        **arrays,
    )
