"""Simulated AK80 motors answering MIT frames on a python-can bus (normally ``virtual``).

Each simulated motor does what the firmware does with a frame (spec section 3):

- a command frame is decoded with the firmware decoder (:func:`throwopt.motors.ak80.decode_command`),
  so the physics sees the quantised values a real motor would apply, and is handed to the
  physics as the joint's held command (``simulator.set_command(joint_index, command)``); the
  physics runs the PD law ``tau = kp (p* - q) + kd (v* - dq) + tau_ff`` saturated at peak torque;
- "enter motor mode" arms the motor (limp until its first command), "exit motor mode" makes it
  limp (zero command) and "set zero" makes the current position its zero (and makes it limp);
- a motor outside motor mode, or with an error code set, does not apply commands;
- every frame is answered with the encoded current state (position, velocity, applied torque,
  temperature, error code), from ``reply_can_id`` with the motor id in D0.

Two ways to run:

- lock-step: :meth:`SimulatedMotors.poll` answers the frames that are waiting; the owner advances
  the physics (``simulator.advance(dt)``) between polls;
- real time: :meth:`SimulatedMotors.start` runs a thread that advances the physics (from the first
  enter-motor-mode frame on: until then the arm rests at its start pose) on a monotonic clock in steps of about ``step_s`` and answers frames as they come;
  :meth:`SimulatedMotors.stop` ends it. While it runs the thread owns the simulator: hold
  :attr:`SimulatedMotors.lock` to read it.

Fault injection for tests: :meth:`SimulatedMotors.set_silent`, :meth:`SimulatedMotors.set_error`.
The bus is injected and not owned.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Final, Protocol

import can
import numpy as np
import numpy.typing as npt

from throwopt.errors import CodecError, ThrowoptError
from throwopt.motors.ak80 import (
    MOTOR_MODELS,
    REPLY_LENGTHS,
    ParameterTable,
    SpecialFrame,
    decode_command,
    encode_reply,
    special_frame,
)
from throwopt.motors.command import MotorCommand

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The real-time thread lets go of the time it is behind the clock beyond this [s]
#: (``SimulatedMotorsStats.lag_drops``): a machine too busy for the physics slows the simulated
#: arm down instead of starving its replies.
MAX_BEHIND_S = 0.05
#: The real-time thread advances the physics at most this much between two frames [s], so
#: that a catch-up does not hold a reply back by more than a few steps.
MAX_SLICE_S = 0.002

__all__ = [
    "MAX_BEHIND_S",
    "MAX_SLICE_S",
    "JointSimulator",
    "SimulatedMotors",
    "SimulatedMotorsError",
    "SimulatedMotorsStats",
]

_DEFAULT_CAN_IDS: Final = (1, 2, 3, 4)
_DEFAULT_MODELS: Final = ("AK80-9", "AK80-9", "AK80-9", "AK80-6")
_LIMP: Final = MotorCommand()


class JointSimulator(Protocol):
    """What the simulated motors need from the physics (``throwopt.sim.physics.ArmSimulator``)."""

    def set_command(self, joint_index: int, command: MotorCommand) -> None:
        """Hold ``command`` on joint ``joint_index`` until the next one."""
        ...

    def advance(self, duration_s: float) -> None:
        """Integrate the dynamics for ``duration_s`` [s]."""
        ...

    @property
    def t_s(self) -> float:
        """Simulated time [s]."""
        ...

    @property
    def q_rad(self) -> npt.ArrayLike:
        """Joint positions [rad]."""
        ...

    @property
    def dq_rad_s(self) -> npt.ArrayLike:
        """Joint velocities [rad/s]."""
        ...

    @property
    def tau_nm(self) -> npt.ArrayLike:
        """Last applied (saturated) torque per joint [N m]."""
        ...


class SimulatedMotorsError(ThrowoptError):
    """The simulated motors were misconfigured or misused, or their thread failed."""


@dataclass(frozen=True, slots=True)
class SimulatedMotorsStats:
    """Counters since the motors were made.

    Attributes:
        frames_received: Frames addressed to one of the motors.
        replies_sent: Replies sent.
        commands_applied: Command frames handed to the physics.
        commands_ignored: Command frames not applied (outside motor mode or faulted).
        frames_ignored: Frames not addressed to a motor (other ids, extended, remote, error).
        malformed: Frames to a motor that are neither a command nor a special frame, and
            states that could not be encoded (non-finite).
        silent_drops: Frames a silent motor ignored.
        lag_drops: Times the real-time thread fell more than :data:`MAX_BEHIND_S` behind the
            clock (a machine too busy to run the physics in real time) and let that time go
            instead of chasing it.
    """

    frames_received: int = 0
    replies_sent: int = 0
    commands_applied: int = 0
    commands_ignored: int = 0
    frames_ignored: int = 0
    malformed: int = 0
    silent_drops: int = 0
    lag_drops: int = 0


@dataclass(slots=True)
class _Motor:
    can_id: int
    model: str
    joint_index: int
    table: ParameterTable | str | None
    in_motor_mode: bool = False
    is_silent: bool = False
    error_code: int = 0
    zero_offset_rad: float = 0.0
    command: MotorCommand = _LIMP


class SimulatedMotors:
    """AK80 motors on ``bus`` driving the joints of ``simulator``.

    Args:
        bus: An open python-can bus (not owned).
        simulator: The physics (see :class:`JointSimulator`); motor ``k`` drives joint ``k``.
        can_ids: Each motor's CAN id (commands arrive on it; replies carry it in D0).
        models: Each motor's model, ``"AK80-6"`` or ``"AK80-9"``.
        table: Parameter table(s) as in :class:`throwopt.motors.driver.AK80Driver`.
        reply_dlc: Reply length, 6, 7 or 8 (8: with temperature and error code).
        reply_can_id: Arbitration id of the replies (Katz firmware: CAN_MASTER = 0).
        temperature_c: Temperature the motors report [deg C].
        step_s: Physics step of the real-time thread [s].
        clock: Monotonic clock [s] of the real-time thread.
    """

    def __init__(
        self,
        bus: can.BusABC,
        simulator: JointSimulator,
        *,
        can_ids: Sequence[int] = _DEFAULT_CAN_IDS,
        models: Sequence[str] = _DEFAULT_MODELS,
        table: ParameterTable | str | Sequence[ParameterTable | str] | None = None,
        reply_dlc: int = 8,
        reply_can_id: int = 0,
        temperature_c: float = 25.0,
        step_s: float = 5e-4,
        clock: Callable[[], float] = time.monotonic,
    ):
        ids = tuple(int(i) for i in can_ids)
        names = tuple(models)
        if len(ids) != len(names):
            raise SimulatedMotorsError(f"{len(ids)} can_ids but {len(names)} models")
        if len(set(ids)) != len(ids):
            raise SimulatedMotorsError(f"can_ids={ids} are not distinct")
        for index, can_id in enumerate(ids):
            if not 1 <= can_id <= 0xFF:
                raise SimulatedMotorsError(f"can_ids[{index}]={can_id} is outside 1..255")
        if reply_can_id in ids:
            raise SimulatedMotorsError(
                f"reply_can_id={reply_can_id} is also a motor id: replies would read as commands"
            )
        for index, name in enumerate(names):
            if name not in MOTOR_MODELS:
                raise SimulatedMotorsError(
                    f"models[{index}]={name!r} is unknown; known: {', '.join(MOTOR_MODELS)}"
                )
        if reply_dlc not in REPLY_LENGTHS:
            raise SimulatedMotorsError(f"reply_dlc={reply_dlc} is not one of 6, 7, 8")
        if not step_s > 0.0:
            raise SimulatedMotorsError(f"step_s={step_s} must be > 0 s")
        if table is None or isinstance(table, str | ParameterTable):
            tables: tuple[ParameterTable | str | None, ...] = (table,) * len(ids)
        else:
            tables = tuple(table)
            if len(tables) != len(ids):
                raise SimulatedMotorsError(f"{len(ids)} motors but {len(tables)} tables")
        self._bus = bus
        self._simulator = simulator
        self._motors = {
            can_id: _Motor(can_id, name, index, tab)
            for index, (can_id, name, tab) in enumerate(zip(ids, names, tables, strict=True))
        }
        for motor in self._motors.values():  # validates every table once
            encode_reply(motor.model, motor.can_id, 0.0, 0.0, 0.0, table=motor.table)
        self._reply_dlc = reply_dlc
        self._reply_can_id = int(reply_can_id)
        self._temperature_c = float(temperature_c)
        self._step_s = float(step_s)
        self._clock = clock
        self._stats: dict[str, int] = dict.fromkeys(
            (f.name for f in fields(SimulatedMotorsStats)), 0
        )
        self.lock = threading.RLock()
        """Held while a frame is handled or the physics advances; hold it to read the
        simulator while the real-time thread runs."""
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._thread_error: BaseException | None = None

    # ------------------------------------------------------------------ inspection
    @property
    def can_ids(self) -> tuple[int, ...]:
        """Each motor's CAN id, in joint order."""
        return tuple(self._motors)

    @property
    def stats(self) -> SimulatedMotorsStats:
        """A snapshot of the counters."""
        with self.lock:
            return SimulatedMotorsStats(**self._stats)

    @property
    def is_running(self) -> bool:
        """Whether the real-time thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def is_in_motor_mode(self, motor_id: int) -> bool:
        """Whether motor ``motor_id`` is in motor (MIT) mode."""
        return self._motor(motor_id).in_motor_mode

    def held_command(self, motor_id: int) -> MotorCommand:
        """The command motor ``motor_id`` holds, as decoded (motor frame; limp = all zero)."""
        return self._motor(motor_id).command

    # ------------------------------------------------------------------ fault injection
    def set_silent(self, motor_id: int, is_silent: bool = True) -> None:
        """Make a motor ignore every frame and never reply (as if unplugged), or undo it."""
        with self.lock:
            self._motor(motor_id).is_silent = bool(is_silent)

    def set_error(self, motor_id: int, error_code: int) -> None:
        """Report ``error_code`` (0..255) from now on; non-zero makes the motor limp and deaf to
        commands until it is set back to 0 (the firmware's reaction to a fault is not public)."""
        if not 0 <= int(error_code) <= 0xFF:
            raise SimulatedMotorsError(f"error_code={error_code} is outside 0..255")
        with self.lock:
            motor = self._motor(motor_id)
            motor.error_code = int(error_code)
            if motor.error_code:
                self._apply(motor, _LIMP)

    # ------------------------------------------------------------------ lock-step
    def poll(self, timeout_s: float = 0.0) -> int:
        """Answer the frames waiting on the bus; wait up to ``timeout_s`` [s] for the first.

        Returns the number of frames handled. The physics does not advance here.

        Raises:
            SimulatedMotorsError: the real-time thread runs.
        """
        if self.is_running:
            raise SimulatedMotorsError("poll() while the real-time thread runs; stop() it first")
        handled = 0
        message = self._bus.recv(timeout=max(0.0, float(timeout_s)))
        while message is not None:
            with self.lock:
                self._handle(message)
            handled += 1
            message = self._bus.recv(timeout=0.0)
        return handled

    # ------------------------------------------------------------------ real time
    def start(self) -> None:
        """Start the real-time thread (physics on the clock, frames answered as they come)."""
        if self.is_running:
            raise SimulatedMotorsError("the real-time thread already runs")
        self._stop_event.clear()
        self._thread_error = None
        self._thread = threading.Thread(
            target=self._run, name=f"SimulatedMotors{self.can_ids}", daemon=True
        )
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the real-time thread and wait for it (at most ``timeout_s`` [s]).

        Raises:
            SimulatedMotorsError: the thread did not end in time, or it had failed (the cause
                is chained).
        """
        thread = self._thread
        if thread is None:
            return
        self._stop_event.set()
        thread.join(timeout_s)
        if thread.is_alive():
            raise SimulatedMotorsError(f"the real-time thread did not stop within {timeout_s} s")
        self._thread = None
        if self._thread_error is not None:
            error, self._thread_error = self._thread_error, None
            raise SimulatedMotorsError(f"the real-time thread failed: {error}") from error

    def __enter__(self) -> SimulatedMotors:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def _run(self) -> None:
        # Until the first motor enters motor mode the arm rests at its start pose (a powered-down
        # arm sits on its stand): the physics starts then, so what the host first reads back does
        # not depend on how long the host took to connect.
        try:
            with self.lock:
                start_sim_s = float(self._simulator.t_s)
            start_s: float | None = None
            while not self._stop_event.is_set():
                message = self._bus.recv(timeout=self._step_s)
                with self.lock:
                    if start_s is None and any(m.in_motor_mode for m in self._motors.values()):
                        start_s = self._clock()
                    if start_s is not None:
                        # Map the clock onto simulated time (no drift from rounding to steps).
                        behind_s = start_sim_s + (self._clock() - start_s) - self._simulator.t_s
                        if behind_s > MAX_BEHIND_S:
                            # the physics cannot keep up (a busy or stalled machine): let the
                            # time go, or each catch-up would hold the lock longer than the last
                            # and no frame would be answered again
                            start_s += behind_s - MAX_BEHIND_S
                            behind_s = MAX_BEHIND_S
                            self._count("lag_drops")
                        if behind_s >= self._step_s:
                            # in slices, with the frames that came meanwhile answered between
                            self._simulator.advance(min(behind_s, MAX_SLICE_S))
                    if message is not None:
                        self._handle(message)
        except Exception as exc:  # recorded and re-raised by stop(); the thread must not die mute
            logger.exception("simulated motors: the real-time thread failed")
            self._thread_error = exc

    # ------------------------------------------------------------------ frames
    def _motor(self, motor_id: int) -> _Motor:
        try:
            return self._motors[int(motor_id)]
        except KeyError:
            raise SimulatedMotorsError(
                f"motor_id={motor_id} is not simulated here; ids: {self.can_ids}"
            ) from None

    def _count(self, name: str) -> None:
        self._stats[name] += 1

    def _apply(self, motor: _Motor, command: MotorCommand) -> None:
        motor.command = command
        physical = MotorCommand(
            p_rad=command.p_rad + motor.zero_offset_rad,
            v_rad_s=command.v_rad_s,
            kp=command.kp,
            kd=command.kd,
            tau_ff_nm=command.tau_ff_nm,
        )
        self._simulator.set_command(motor.joint_index, physical)

    def _handle(self, message: can.Message) -> None:
        if message.is_extended_id or message.is_remote_frame or message.is_error_frame:
            self._count("frames_ignored")
            return
        motor = self._motors.get(message.arbitration_id)
        if motor is None:
            self._count("frames_ignored")
            return
        self._count("frames_received")
        if motor.is_silent:
            self._count("silent_drops")
            return
        data = bytes(message.data)
        kind = special_frame(data)
        if kind is SpecialFrame.ENTER_MOTOR_MODE:
            motor.in_motor_mode = True
            self._apply(motor, _LIMP)
        elif kind is SpecialFrame.EXIT_MOTOR_MODE:
            motor.in_motor_mode = False
            self._apply(motor, _LIMP)
        elif kind is SpecialFrame.SET_ZERO_POSITION:
            motor.zero_offset_rad = float(np.asarray(self._simulator.q_rad)[motor.joint_index])
            self._apply(motor, _LIMP)
        else:
            try:
                command = decode_command(motor.model, data, table=motor.table)
            except CodecError as exc:
                self._count("malformed")
                logger.warning("motor %d ignored a malformed frame: %s", motor.can_id, exc)
                return
            if motor.in_motor_mode and motor.error_code == 0:
                self._apply(motor, command)
                self._count("commands_applied")
            else:
                self._count("commands_ignored")
        self._reply(motor)

    def _reply(self, motor: _Motor) -> None:
        j = motor.joint_index
        try:
            data = encode_reply(
                motor.model,
                motor.can_id,
                float(np.asarray(self._simulator.q_rad)[j]) - motor.zero_offset_rad,
                float(np.asarray(self._simulator.dq_rad_s)[j]),
                float(np.asarray(self._simulator.tau_nm)[j]),
                temperature_c=self._temperature_c,
                error_code=motor.error_code,
                dlc=self._reply_dlc,
                table=motor.table,
            )
        except CodecError as exc:
            self._count("malformed")
            logger.error("motor %d cannot encode its state, not replying: %s", motor.can_id, exc)
            return
        self._bus.send(
            can.Message(arbitration_id=self._reply_can_id, data=data, is_extended_id=False)
        )
        self._count("replies_sent")
