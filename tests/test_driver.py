"""AK80Driver against simulated AK80 motors on two python-can virtual buses on one channel.

Lock-step throughout (the driver sends, the motors answer what is queued, the driver collects),
so nothing waits on a sleep; the timeout outcome waits on a short real deadline or a fake clock.
"""

from __future__ import annotations

import itertools
import logging
import time
import uuid
from collections.abc import Callable, Iterator

import can
import can.interfaces.virtual
import numpy as np
import pytest

from throwopt.errors import CodecError, MotorError
from throwopt.motors.ak80 import (
    MotorReply,
    SpecialFrame,
    decode_command,
    encode_command,
    encode_reply,
)
from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import (
    DEFAULT_MODELS,
    AK80Driver,
    DriverUsageError,
    MotorBusError,
    MotorFaultError,
    MotorSendError,
    MotorTimeoutError,
)
from throwopt.sim.motors import SimulatedMotors

OpenBus = Callable[[], can.BusABC]  # the `open_bus` fixture (tests/conftest.py)


class HeldJointsDouble:
    """Test double for the physics: joints that stay where they are put and record commands.

    ``tau_nm`` is the firmware law at the current state, saturated at ``max_tau_nm``.
    """

    def __init__(self, q_rad: list[float], max_tau_nm: list[float]) -> None:
        self.q = np.array(q_rad, dtype=float)
        self.dq = np.zeros_like(self.q)
        self.max_tau = np.array(max_tau_nm, dtype=float)
        self.commands = [MotorCommand()] * len(q_rad)
        self.history: list[tuple[int, MotorCommand]] = []
        self.time_s = 0.0

    def set_command(self, joint_index: int, command: MotorCommand) -> None:
        self.commands[joint_index] = command
        self.history.append((joint_index, command))

    def advance(self, duration_s: float) -> None:
        self.time_s += duration_s

    @property
    def t_s(self) -> float:
        return self.time_s

    @property
    def q_rad(self) -> np.ndarray:
        return self.q

    @property
    def dq_rad_s(self) -> np.ndarray:
        return self.dq

    @property
    def tau_nm(self) -> np.ndarray:
        tau = [
            c.kp * (c.p_rad - q) + c.kd * (c.v_rad_s - dq) + c.tau_ff_nm
            for c, q, dq in zip(self.commands, self.q, self.dq, strict=True)
        ]
        return np.clip(tau, -self.max_tau, self.max_tau)


Q0 = [0.1, -0.2, 0.3, 1.2]
COMMANDS = (
    MotorCommand(0.5, 0.0, 40.0, 1.0, 0.5),
    MotorCommand(-0.25, 1.0, 30.0, 0.8, -1.0),
    MotorCommand(0.0, -2.0, 20.0, 0.5, 0.0),
    MotorCommand(1.5, 3.0, 10.0, 0.2, 2.0),
)


@pytest.fixture
def rig(open_bus: OpenBus) -> Iterator[tuple[AK80Driver, SimulatedMotors, HeldJointsDouble]]:
    host, motor_side = open_bus(), open_bus()
    physics = HeldJointsDouble(Q0, [18.0, 18.0, 18.0, 12.0])
    motors = SimulatedMotors(motor_side, physics)
    driver = AK80Driver(host, timeout_s=0.05)
    try:
        yield driver, motors, physics
    finally:
        motors.stop()
        host.shutdown()
        motor_side.shutdown()


def exchange(driver: AK80Driver, motors: SimulatedMotors, commands=COMMANDS, **kw):
    driver.send_commands(commands)
    motors.poll()
    return driver.collect_replies(**kw)


def test_enter_send_exit_lock_step(rig) -> None:
    driver, motors, physics = rig
    driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
    assert motors.poll() == 4
    entered = driver.collect_replies()
    assert [r.motor_id for r in entered] == [1, 2, 3, 4]
    for reply, q in zip(entered, Q0, strict=True):
        assert reply.position_rad == pytest.approx(q, abs=25 / 65535)
        assert (reply.temperature_c, reply.error_code) == (25, 0)
    assert all(motors.is_in_motor_mode(i) for i in (1, 2, 3, 4))

    replies = exchange(driver, motors)
    for index, (reply, command) in enumerate(zip(replies, COMMANDS, strict=True)):
        model = DEFAULT_MODELS[index]
        # The physics got exactly what the firmware decodes from the frame (quantised) ...
        frame = encode_command(
            model, command.p_rad, command.v_rad_s, command.kp, command.kd, command.tau_ff_nm
        )
        assert physics.commands[index] == decode_command(model, frame)
        # ... and the reply carries the torque the law gives (within the 12-bit torque LSB).
        t_lsb = (36.0 if model == "AK80-9" else 24.0) / 4095
        assert reply.torque_nm == pytest.approx(physics.tau_nm[index], abs=t_lsb)
    assert driver.stats.replies == 8 and driver.stats.frames_sent == 8

    driver.send_special(SpecialFrame.EXIT_MOTOR_MODE)
    motors.poll()
    driver.collect_replies(check_faults=False)
    assert not any(motors.is_in_motor_mode(i) for i in (1, 2, 3, 4))
    assert physics.commands == [MotorCommand()] * 4  # limp


def test_commands_outside_motor_mode_are_not_applied(rig) -> None:
    driver, motors, physics = rig
    replies = exchange(driver, motors)  # never entered motor mode
    assert len(replies) == 4  # the motors still answer with their state
    assert physics.history == []
    assert motors.stats.commands_ignored == 4


def test_timeout_names_the_silent_motor(rig) -> None:
    driver, motors, _ = rig
    motors.set_silent(3)
    started = time.monotonic()
    with pytest.raises(MotorTimeoutError) as info:
        exchange(driver, motors, timeout_s=0.02)
    waited_s = time.monotonic() - started
    assert info.value.motor_id == 3 and info.value.missing_ids == (3,)
    assert sorted(info.value.replies) == [1, 2, 4]
    assert isinstance(info.value, MotorError)
    assert 0.02 <= waited_s < 1.0, waited_s
    assert driver.stats.timeouts == 1
    # The motor comes back: the next request works and nothing stale is mistaken for it.
    motors.set_silent(3, False)
    assert [r.motor_id for r in exchange(driver, motors)] == [1, 2, 3, 4]


def test_failed_requests_are_raised_and_counted_not_logged_above_debug(
    rig, open_bus: OpenBus, caplog: pytest.LogCaptureFixture
) -> None:
    """A motor that stays silent or faulted is asked every tick: the driver raised *and*
    logged an ERROR for each request, so that a client holding through a fault (which logs
    the failure itself, once) still filled the log with a line per tick."""
    driver, motors, _ = rig
    driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
    motors.poll()
    driver.collect_replies()
    with open_bus() as host:
        ticks = itertools.count(0.0, 10.0)  # a fake clock: every deadline has passed
        quick = AK80Driver(host, timeout_s=1.0, clock=lambda: next(ticks))
        with caplog.at_level(logging.DEBUG, logger="throwopt.motors.driver"):
            motors.set_silent(2)
            for _ in range(5):
                with pytest.raises(MotorTimeoutError):
                    exchange(quick, motors)
            motors.set_silent(2, False)
            motors.set_error(4, 1)
            for _ in range(5):
                with pytest.raises(MotorFaultError):
                    exchange(quick, motors, timeout_s=0.05)
    assert (quick.stats.timeouts, quick.stats.faults) == (5, 5)
    loud = [
        r
        for r in caplog.records
        if r.name == "throwopt.motors.driver" and r.levelno > logging.DEBUG
    ]
    assert loud == [], [r.getMessage() for r in loud]
    assert sum("no reply from motor id(s) [2]" in m for m in caplog.messages) == 5  # at DEBUG


def test_timeout_with_a_fake_clock_does_not_wait(rig, open_bus: OpenBus) -> None:
    _, motors, _ = rig
    with open_bus() as host:
        ticks = itertools.count(0.0, 10.0)  # every reading is 10 s later: the deadline has passed
        driver = AK80Driver(host, timeout_s=1.0, clock=lambda: next(ticks))
        motors.set_silent(2)
        started = time.monotonic()
        with pytest.raises(MotorTimeoutError) as info:
            exchange(driver, motors)
        assert time.monotonic() - started < 0.5
        # What had already arrived was still taken.
        assert info.value.missing_ids == (2,) and sorted(info.value.replies) == [1, 3, 4]


def test_fault_code_raises_with_the_reply(rig) -> None:
    driver, motors, physics = rig
    driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
    motors.poll()
    driver.collect_replies()
    motors.set_error(4, 1)
    with pytest.raises(MotorFaultError) as info:
        exchange(driver, motors)
    error = info.value
    assert (error.motor_id, error.error_code, error.error_name) == (4, 1, "over-temperature")
    assert isinstance(error.reply, MotorReply) and error.reply.motor_id == 4
    assert sorted(error.replies) == [1, 2, 3, 4]
    assert physics.commands[3] == MotorCommand()  # the faulted motor went limp
    assert driver.stats.faults == 1
    # Exit motor mode does not raise on a fault (we are stopping).
    driver.send_special(SpecialFrame.EXIT_MOTOR_MODE)
    motors.poll()
    assert driver.collect_replies(check_faults=False)[3].error_code == 1


def test_fault_takes_precedence_over_a_timeout(rig) -> None:
    driver, motors, _ = rig
    motors.set_silent(1)
    motors.set_error(2, 5)
    with pytest.raises(MotorFaultError) as info:
        exchange(driver, motors, timeout_s=0.01)
    assert (info.value.motor_id, info.value.error_code) == (2, 5)


def test_unexpected_id_is_counted_and_not_mistaken(rig, open_bus: OpenBus) -> None:
    driver, motors, _ = rig
    with open_bus() as rogue:
        motors.set_silent(2)
        driver.send_commands(COMMANDS)
        # A reply on motor 2's arbitration id but with D0 = 7: matched on D0, so not motor 2.
        rogue.send(
            can.Message(
                arbitration_id=2,
                data=encode_reply("AK80-9", 7, 1.0, 0.0, 0.0),
                is_extended_id=False,
            )
        )
        # And a well-formed reply from an id nobody expects, from the reply id 0.
        rogue.send(
            can.Message(
                arbitration_id=0,
                data=encode_reply("AK80-9", 9, 0.0, 0.0, 0.0),
                is_extended_id=False,
            )
        )
        motors.poll()
        with pytest.raises(MotorTimeoutError) as info:
            driver.collect_replies(timeout_s=0.02)
        assert info.value.missing_ids == (2,)
        assert driver.stats.unexpected_id == 2
        # With motor 2 answering again, a stray reply changes nothing.
        motors.set_silent(2, False)
        driver.send_commands(COMMANDS)
        rogue.send(
            can.Message(
                arbitration_id=0,
                data=encode_reply("AK80-6", 11, 0.0, 0.0, 0.0),
                is_extended_id=False,
            )
        )
        motors.poll()
        replies = driver.collect_replies()
        assert [r.motor_id for r in replies] == [1, 2, 3, 4]
        assert driver.stats.unexpected_id == 3


def test_stale_duplicate_and_malformed_frames(rig, open_bus: OpenBus) -> None:
    driver, motors, _ = rig
    with open_bus() as rogue:
        # A late reply waiting before the request is drained, not taken for this one.
        rogue.send(
            can.Message(
                arbitration_id=0,
                data=encode_reply("AK80-9", 1, 9.0, 0.0, 0.0),
                is_extended_id=False,
            )
        )
        driver.send_commands(COMMANDS)
        # After the request: a reply with D0 = 1 (arrives before motor 1's own, which is then
        # the duplicate) and a 3-byte frame with D0 = 3 (malformed; motor 3's own reply counts).
        rogue.send(
            can.Message(
                arbitration_id=0,
                data=encode_reply("AK80-9", 1, -9.0, 0.0, 0.0),
                is_extended_id=False,
            )
        )
        rogue.send(can.Message(arbitration_id=0, data=bytes([3, 2, 3]), is_extended_id=False))
        motors.poll()
        replies = driver.collect_replies()
        stats = driver.stats
        assert stats.stale == 1 and stats.malformed == 1 and stats.duplicates == 1
        # The first reply with D0 = 1 after the request wins (here, the injected one).
        assert replies[0].position_rad == pytest.approx(-9.0, abs=25 / 65535)


def test_six_byte_replies(open_bus: OpenBus) -> None:
    with open_bus() as host, open_bus() as motor_side:
        physics = HeldJointsDouble(Q0, [18.0, 18.0, 18.0, 12.0])
        motors = SimulatedMotors(motor_side, physics, reply_dlc=6)
        driver = AK80Driver(host)
        replies = exchange(driver, motors)
        assert all(r.temperature_c is None and r.error_code is None for r in replies)
        assert replies[3].position_rad == pytest.approx(Q0[3], abs=25 / 65535)


def test_real_time_thread_enter_send_exit(rig) -> None:
    driver, motors, physics = rig
    motors.start()
    assert motors.is_running
    driver.enter_motor_mode()
    replies = driver.send(COMMANDS)
    assert [r.motor_id for r in replies] == [1, 2, 3, 4]
    driver.exit_motor_mode()
    motors.stop()
    assert not motors.is_running
    assert physics.t_s > 0.0  # the thread advanced the physics on the clock
    assert physics.commands == [MotorCommand()] * 4


def test_set_zero_position(rig) -> None:
    driver, motors, _ = rig
    driver.send_special(SpecialFrame.SET_ZERO_POSITION)
    motors.poll()
    zeroed = driver.collect_replies()
    assert all(abs(r.position_rad) <= 25 / 65535 for r in zeroed)
    motors.start()
    try:
        assert all(abs(r.position_rad) <= 25 / 65535 for r in driver.set_zero_position())
    finally:
        motors.stop()


def test_safe_stop_is_best_effort(rig, open_bus: OpenBus) -> None:
    driver, motors, physics = rig
    driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
    motors.poll()
    driver.collect_replies()
    exchange(driver, motors)
    assert driver.safe_stop() == (1, 2, 3, 4)
    motors.poll()
    assert physics.commands == [MotorCommand()] * 4
    assert not any(motors.is_in_motor_mode(i) for i in (1, 2, 3, 4))
    # On a closed bus it logs and returns what it reached; it never raises.
    with open_bus() as broken:
        broken.shutdown()
        assert AK80Driver(broken).safe_stop() == ()


class TxRefusingBus(can.interfaces.virtual.VirtualBus):
    """A virtual bus whose transmit path fails, as an adapter with a full TX buffer does."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("Transmit buffer full")


def test_bus_failures_are_motor_errors(open_bus: OpenBus) -> None:
    with open_bus() as bus:
        driver = AK80Driver(bus)
        bus.shutdown()
        with pytest.raises(MotorBusError, match="closed bus"):
            driver.send(COMMANDS)
    channel = f"throwopt-driver-tx-{uuid.uuid4().hex}"
    refusing = TxRefusingBus(channel=channel)
    try:
        with pytest.raises(MotorSendError, match="motor id 1") as info:
            AK80Driver(refusing).send(COMMANDS)
        assert info.value.motor_id == 1 and isinstance(info.value.__cause__, can.CanError)
        assert AK80Driver(refusing).safe_stop() == ()  # logged, not raised
    finally:
        refusing.shutdown()
    assert channel not in can.interfaces.virtual.channels


def test_usage_errors(open_bus: OpenBus) -> None:
    with open_bus() as bus:
        driver = AK80Driver(bus)
        with pytest.raises(DriverUsageError, match="3 commands for 4 motors"):
            driver.send(COMMANDS[:3])
        with pytest.raises(DriverUsageError, match="without a request"):
            driver.collect_replies()
        with pytest.raises(CodecError, match="not finite"):
            driver.send([MotorCommand(p_rad=float("nan"))] * 4)
        with pytest.raises(DriverUsageError, match="not distinct"):
            AK80Driver(bus, can_ids=(1, 1, 2, 3))
        with pytest.raises(DriverUsageError, match="AK80-6, AK80-9"):
            AK80Driver(bus, models=("AK80-9", "AK70-10", "AK80-9", "AK80-6"))
        with pytest.raises(DriverUsageError, match="2 can_ids but 4 models"):
            AK80Driver(bus, can_ids=(1, 2))
        with pytest.raises(CodecError, match="V3"):
            AK80Driver(bus, table="V3")


def test_for_robot_uses_the_models_actuators(open_bus: OpenBus) -> None:
    from throwopt.robot.model import load_model

    with open_bus() as bus:
        driver = AK80Driver.for_robot(bus, load_model())
        assert driver.can_ids == (1, 2, 3, 4)
        assert driver.models == ("AK80-9", "AK80-9", "AK80-9", "AK80-6")
