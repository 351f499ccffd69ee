"""The AK80 driver: MIT frames to a set of motors on an injected python-can bus.

One MIT frame per motor per call, then the replies are collected until a deadline. Replies are
matched on D0, the motor id inside the payload, not on the arbitration id (spec pitfall 9).
Each outcome is defined:

- a reply that does not come by the deadline: :class:`MotorTimeoutError` (``motor_id``,
  ``missing_ids``);
- a reply with a non-zero error code: :class:`MotorFaultError` (``motor_id``, ``error_code``,
  ``reply``); it takes precedence over a timeout of another motor;
- a reply whose D0 is not one of the expected motors (or a second reply from one motor, or a
  payload of the wrong length): logged, counted in :attr:`AK80Driver.stats`, ignored;
- frames that were already waiting before a request (late replies of an earlier one) are
  drained and counted as stale, so that they are never taken for the new replies.

Each motor's mounting (:class:`~throwopt.motors.mounting.Mounting`: direction and zero offset)
is applied where joint angles meet the motors: commands are given and replies returned in joint
space, the frames on the bus are in motor space.

A request that ends in an error raises it and is counted in :attr:`AK80Driver.stats`; the driver
logs it only at DEBUG. The caller knows what the failure means and says so once: a motor that
stays silent or faulted is asked every tick, and a log line per request from the driver (the
teleop client's HOLD safe state sent 100 a second) buried everything else.

The bus and the clock are injected; the driver never opens or closes the bus.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Final

import can

from throwopt.errors import CodecError, MotorError, ThrowoptError
from throwopt.motors.ak80 import (
    MOTOR_MODELS,
    MotorReply,
    ParameterTable,
    SpecialFrame,
    decode_reply,
    encode_command,
    error_code_name,
)
from throwopt.motors.command import MotorCommand
from throwopt.motors.mounting import Mounting, mountings

if TYPE_CHECKING:
    from throwopt.robot.model import RobotModel

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "DEFAULT_CAN_IDS",
    "DEFAULT_MODELS",
    "AK80Driver",
    "DriverStats",
    "DriverUsageError",
    "MotorBusError",
    "MotorFaultError",
    "MotorSendError",
    "MotorTimeoutError",
]

#: CAN ids of the arm's motors, in joint order (``throwopt.robot.config.ArmConfig.can_ids``).
DEFAULT_CAN_IDS: Final = (1, 2, 3, 4)
#: Motor models of the arm, in joint order (``RobotModel.actuators`` of the default URDF).
DEFAULT_MODELS: Final = ("AK80-9", "AK80-9", "AK80-9", "AK80-6")
#: Default deadline for the replies to one request [s] (four replies at 1 Mbit/s take < 1 ms).
DEFAULT_TIMEOUT_S: Final = 0.005
#: Default deadline after "set zero position" [s] (TMCC: about a second of silence; DFKI: 1.5 s).
DEFAULT_ZERO_TIMEOUT_S: Final = 2.0


class MotorTimeoutError(MotorError):
    """One or more motors did not reply by the deadline.

    Attributes:
        motor_id: The first missing motor's CAN id.
        missing_ids: Every missing motor's CAN id.
        replies: The replies that did arrive, by CAN id.
        timeout_s: The deadline that passed [s].
    """

    def __init__(
        self,
        missing_ids: Sequence[int],
        *,
        replies: dict[int, MotorReply],
        timeout_s: float,
    ):
        ids = tuple(missing_ids)
        super().__init__(
            f"no reply from motor id(s) {', '.join(map(str, ids))} within "
            f"timeout_s={timeout_s:g} s",
            motor_id=ids[0],
        )
        self.missing_ids = ids
        self.replies = dict(replies)
        self.timeout_s = timeout_s


class MotorFaultError(MotorError):
    """A motor replied with a non-zero error code.

    Attributes:
        motor_id, error_code: The faulted motor and its code (name: ``error_name``).
        reply: That motor's reply.
        replies: Every reply that arrived, by CAN id.
    """

    def __init__(self, reply: MotorReply, *, replies: dict[int, MotorReply]):
        code = reply.error_code if reply.error_code is not None else 0
        super().__init__(
            f"motor id {reply.motor_id} reports error code {code} ({error_code_name(code)})",
            motor_id=reply.motor_id,
            error_code=code,
        )
        self.reply = reply
        self.replies = dict(replies)
        self.error_name = error_code_name(code)


class MotorBusError(MotorError):
    """The bus failed (closed, adapter error) while reading replies; the cause is chained."""


class MotorSendError(MotorBusError):
    """The bus refused a frame to a motor (``motor_id``); the cause is chained."""


class DriverUsageError(ThrowoptError, ValueError):
    """The driver was called wrongly (wrong number of commands, bad configuration...)."""


@dataclass(frozen=True, slots=True)
class DriverStats:
    """Counters since the driver was made.

    Attributes:
        frames_sent: Frames handed to the bus.
        replies: Replies accepted (matched to an expected motor).
        unexpected_id: Replies whose D0 was not an expected motor.
        duplicates: Second and later replies from one motor to one request.
        malformed: Frames that could not be decoded as a reply (wrong length...).
        stale: Frames drained before a request (late replies to an earlier one).
        timeouts: Requests that ended with a :class:`MotorTimeoutError`.
        faults: Requests that ended with a :class:`MotorFaultError`.
    """

    frames_sent: int = 0
    replies: int = 0
    unexpected_id: int = 0
    duplicates: int = 0
    malformed: int = 0
    stale: int = 0
    timeouts: int = 0
    faults: int = 0


class AK80Driver:
    """MIT-mode driver for AK80 motors sharing one CAN bus.

    Args:
        bus: An open python-can bus (real adapter or ``virtual``); not owned.
        can_ids: Each motor's CAN id (1..0x7FF, distinct; replies carry it in D0, so <= 255).
        models: Each motor's model, ``"AK80-6"`` or ``"AK80-9"``.
        table: Parameter table(s): ``None`` (V1.0.8 default), a firmware label, or one
            :class:`ParameterTable` / label per motor.
        timeout_s: Default deadline for the replies to one request [s].
        clock: Monotonic clock [s] used for the deadline.
        mountings: Each motor's direction and zero offset on its joint (``None``: +1 and 0
            for all): :meth:`send_commands` takes joint-space commands, the replies are
            returned in joint space.

    Use :meth:`send` (commands and replies in one call), or, for a single-threaded lock-step
    simulation, :meth:`send_commands`, then let the motors answer, then :meth:`collect_replies`.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        can_ids: Sequence[int] = DEFAULT_CAN_IDS,
        models: Sequence[str] = DEFAULT_MODELS,
        table: ParameterTable | str | Sequence[ParameterTable | str] | None = None,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
        mountings: Sequence[Mounting] | None = None,
    ):
        ids = tuple(int(i) for i in can_ids)
        names = tuple(models)
        if not ids:
            raise DriverUsageError("can_ids is empty: the driver needs at least one motor")
        if len(names) != len(ids):
            raise DriverUsageError(f"{len(ids)} can_ids but {len(names)} models")
        if len(set(ids)) != len(ids):
            raise DriverUsageError(f"can_ids={ids} are not distinct")
        for index, can_id in enumerate(ids):
            if not 1 <= can_id <= 0xFF:
                raise DriverUsageError(f"can_ids[{index}]={can_id} is outside 1..255")
        for index, name in enumerate(names):
            if name not in MOTOR_MODELS:
                raise DriverUsageError(
                    f"models[{index}]={name!r} is unknown; known: {', '.join(MOTOR_MODELS)}"
                )
        if not timeout_s > 0.0:
            raise DriverUsageError(f"timeout_s={timeout_s} must be > 0 s")
        if table is None or isinstance(table, str | ParameterTable):
            tables: tuple[ParameterTable | str | None, ...] = (table,) * len(ids)
        else:
            tables = tuple(table)
            if len(tables) != len(ids):
                raise DriverUsageError(f"{len(ids)} motors but {len(tables)} parameter tables")
        # Validate the tables now (CodecError for an unknown one), not on the first frame.
        for name, tab in zip(names, tables, strict=True):
            encode_command(name, 0.0, 0.0, 0.0, 0.0, 0.0, table=tab)
        self._bus = bus
        self._can_ids = ids
        self._models = names
        self._tables = tables
        self._mountings = tuple(mountings) if mountings is not None else (Mounting(),) * len(ids)
        if len(self._mountings) != len(ids):
            raise DriverUsageError(f"{len(ids)} motors but {len(self._mountings)} mountings")
        self._index_by_id = {can_id: index for index, can_id in enumerate(ids)}
        self._timeout_s = float(timeout_s)
        self._clock = clock
        self._stats = DriverStats()
        self._pending: tuple[int, ...] | None = None

    @classmethod
    def for_robot(
        cls,
        bus: can.BusABC,
        model: RobotModel,
        *,
        table: ParameterTable | str | Sequence[ParameterTable | str] | None = None,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
        is_mounted: bool = True,
    ) -> AK80Driver:
        """A driver for ``model``'s motors: CAN ids from ``model.arm.can_ids``, models from
        ``model.actuators`` (each must be known), firmware tables from ``model.arm.firmware``
        (unless ``table`` is given) and, with ``is_mounted``, each motor's direction and zero
        offset from ``model.arm`` (without: motor and joint taken as the same); the other
        arguments as in the constructor.
        """
        actuators = tuple(model.actuators)
        for index, name in enumerate(actuators):
            if name is None:
                raise DriverUsageError(
                    f"joint {index} ({model.joint_names[index]}) has no actuator in the URDF"
                )
        arm = model.arm
        if table is None and arm.firmware is not None:
            table = list(arm.firmware)
        try:
            mounted = mountings(arm.motor_directions, arm.zero_offsets_rad, len(arm.can_ids))
        except ThrowoptError as exc:
            raise DriverUsageError(f"the arm's motor mountings: {exc}") from exc
        return cls(
            bus,
            can_ids=arm.can_ids,
            models=[str(name) for name in actuators],
            table=table,
            timeout_s=timeout_s,
            clock=clock,
            mountings=mounted if is_mounted else None,
        )

    # ------------------------------------------------------------------ properties
    @property
    def can_ids(self) -> tuple[int, ...]:
        """Each motor's CAN id, in command order."""
        return self._can_ids

    @property
    def models(self) -> tuple[str, ...]:
        """Each motor's model, in command order."""
        return self._models

    @property
    def mountings(self) -> tuple[Mounting, ...]:
        """Each motor's direction and zero offset on its joint, in command order."""
        return self._mountings

    @property
    def timeout_s(self) -> float:
        """Default reply deadline [s]."""
        return self._timeout_s

    @property
    def stats(self) -> DriverStats:
        """A snapshot of the counters."""
        return self._stats

    # ------------------------------------------------------------------ requests
    def send(
        self, commands: Sequence[MotorCommand], *, timeout_s: float | None = None
    ) -> tuple[MotorReply, ...]:
        """Send one MIT command per motor (in :attr:`can_ids` order) and return their replies.

        Raises:
            DriverUsageError: not one command per motor.
            CodecError: a non-finite command value.
            MotorSendError: the bus refused a frame.
            MotorFaultError: a reply carries a non-zero error code.
            MotorTimeoutError: a reply did not come within ``timeout_s`` (default
                :attr:`timeout_s`).
        """
        self.send_commands(commands)
        return self.collect_replies(timeout_s=timeout_s)

    def send_commands(self, commands: Sequence[MotorCommand]) -> None:
        """First half of :meth:`send`: drain stale frames, encode and send, do not wait.
        ``commands`` are in joint space, one per motor (each motor's mounting applied here)."""
        if len(commands) != len(self._can_ids):
            raise DriverUsageError(
                f"{len(commands)} commands for {len(self._can_ids)} motors {self._can_ids}"
            )
        frames = []
        for index, joint_command in enumerate(commands):
            command = self._mountings[index].command_to_motor(joint_command)
            frames.append(
                encode_command(
                    self._models[index],
                    command.p_rad,
                    command.v_rad_s,
                    command.kp,
                    command.kd,
                    command.tau_ff_nm,
                    table=self._tables[index],
                )
            )
        self._transmit(frames)

    def send_special(self, frame: SpecialFrame) -> None:
        """Send one special frame to every motor, do not wait (see :meth:`collect_replies`)."""
        self._transmit([frame.value] * len(self._can_ids))

    def collect_replies(
        self, *, timeout_s: float | None = None, check_faults: bool = True
    ) -> tuple[MotorReply, ...]:
        """Second half of a request: wait for one reply per motor until the deadline.

        Returns the replies in :attr:`can_ids` order, in joint space (:attr:`mountings`).

        Raises:
            DriverUsageError: nothing was sent since the last collection.
            MotorFaultError: (``check_faults``) a reply carries a non-zero error code.
            MotorTimeoutError: a reply did not come within ``timeout_s``.
        """
        if self._pending is None:
            raise DriverUsageError("collect_replies() without a request sent before it")
        wait_s = self._timeout_s if timeout_s is None else float(timeout_s)
        expected = set(self._pending)
        self._pending = None
        replies: dict[int, MotorReply] = {}
        deadline_s = self._clock() + wait_s
        while len(replies) < len(expected):
            remaining_s = max(0.0, deadline_s - self._clock())
            message = self._recv(remaining_s)
            if message is None:
                # recv waited out the remaining time (or nothing was queued at the deadline).
                break
            self._accept(message, expected, replies)
        ordered = [replies[i] for i in self._can_ids if i in replies]
        if check_faults:
            for reply in ordered:
                if reply.has_error:
                    self._count(faults=1)
                    logger.debug(  # raised: the caller logs it (module docstring)
                        "motor %d fault: error code %s (%s)",
                        reply.motor_id,
                        reply.error_code,
                        reply.error_name,
                    )
                    raise MotorFaultError(reply, replies=replies)
        missing = [i for i in self._can_ids if i in expected and i not in replies]
        if missing:
            self._count(timeouts=1)
            logger.debug("no reply from motor id(s) %s within %g s", missing, wait_s)
            raise MotorTimeoutError(missing, replies=replies, timeout_s=wait_s)
        return tuple(ordered)

    def enter_motor_mode(self, *, timeout_s: float | None = None) -> tuple[MotorReply, ...]:
        """Put every motor in MIT mode; returns the state each one replies with."""
        self.send_special(SpecialFrame.ENTER_MOTOR_MODE)
        replies = self.collect_replies(timeout_s=timeout_s)
        logger.info("motors %s in motor mode", self._can_ids)
        return replies

    def exit_motor_mode(self, *, timeout_s: float | None = None) -> tuple[MotorReply, ...]:
        """Take every motor out of MIT mode (limp). Error codes do not raise here."""
        self.send_special(SpecialFrame.EXIT_MOTOR_MODE)
        replies = self.collect_replies(timeout_s=timeout_s, check_faults=False)
        logger.info("motors %s out of motor mode", self._can_ids)
        return replies

    def set_zero_position(
        self, *, timeout_s: float = DEFAULT_ZERO_TIMEOUT_S
    ) -> tuple[MotorReply, ...]:
        """Make every motor's current position its zero; waits up to ``timeout_s`` (the motors
        may go silent for about a second while zeroing)."""
        self.send_special(SpecialFrame.SET_ZERO_POSITION)
        return self.collect_replies(timeout_s=timeout_s)

    def safe_stop(self) -> tuple[int, ...]:
        """Best effort: send "exit motor mode" to every motor, never raise.

        Returns the CAN ids the frame was sent to; failures are logged. Replies are not waited
        for (they are drained as stale by the next request).
        """
        sent: list[int] = []
        for can_id in self._can_ids:
            message = can.Message(
                arbitration_id=can_id, data=SpecialFrame.EXIT_MOTOR_MODE.value, is_extended_id=False
            )
            try:
                self._bus.send(message)
            except (can.CanError, OSError, ValueError) as exc:
                logger.error("safe_stop: exit-motor-mode to motor %d failed: %s", can_id, exc)
                continue
            sent.append(can_id)
            self._count(frames_sent=1)
        self._pending = None
        if len(sent) == len(self._can_ids):
            logger.warning("safe_stop: exit-motor-mode sent to motors %s", tuple(sent))
        else:
            logger.error("safe_stop: exit-motor-mode reached only motors %s", tuple(sent))
        return tuple(sent)

    # ------------------------------------------------------------------ internals
    def _count(self, **increments: int) -> None:
        stats = self._stats
        self._stats = replace(
            stats, **{name: getattr(stats, name) + value for name, value in increments.items()}
        )

    def _recv(self, timeout_s: float) -> can.Message | None:
        try:
            return self._bus.recv(timeout=timeout_s)
        except can.CanError as exc:
            raise MotorBusError(f"reading replies from the bus failed: {exc}") from exc

    def _drain(self) -> None:
        while (message := self._recv(0.0)) is not None:
            self._count(stale=1)
            logger.debug("drained a stale frame: id 0x%X %s", message.arbitration_id, message.data)

    def _transmit(self, frames: Sequence[bytes]) -> None:
        self._drain()
        self._pending = None
        for can_id, data in zip(self._can_ids, frames, strict=True):
            message = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
            try:
                self._bus.send(message)
            except can.CanError as exc:
                raise MotorSendError(
                    f"sending to motor id {can_id} failed: {exc}", motor_id=can_id
                ) from exc
            self._count(frames_sent=1)
        self._pending = self._can_ids

    def _accept(
        self, message: can.Message, expected: set[int], replies: dict[int, MotorReply]
    ) -> None:
        data = bytes(message.data)
        if message.is_error_frame or message.is_remote_frame or not data:
            self._count(malformed=1)
            logger.warning("ignored a non-data frame: %s", message)
            return
        motor_id = data[0]
        if motor_id not in expected:
            self._count(unexpected_id=1)
            logger.warning(
                "ignored a reply from unexpected motor id %d (arbitration id 0x%X, data %s); "
                "expected %s",
                motor_id,
                message.arbitration_id,
                data.hex().upper(),
                sorted(expected),
            )
            return
        if motor_id in replies:
            self._count(duplicates=1)
            logger.warning("ignored a second reply from motor id %d", motor_id)
            return
        index = self._index_by_id[motor_id]
        try:
            reply = decode_reply(self._models[index], data, table=self._tables[index])
        except CodecError as exc:
            self._count(malformed=1)
            logger.warning("ignored a malformed reply from motor id %d: %s", motor_id, exc)
            return
        replies[motor_id] = self._mountings[index].reply_to_joint(reply)
        self._count(replies=1)
