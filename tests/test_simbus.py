"""Simulated AK80 motors driving the real arm physics (throwopt.sim.physics.ArmSimulator) through
MIT frames on two python-can virtual buses on one channel."""

from __future__ import annotations

import time
from collections.abc import Callable

import can
import can.interfaces.virtual
import numpy as np
import pytest

from throwopt.motors.ak80 import SpecialFrame, decode_command, encode_command
from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import DEFAULT_MODELS, AK80Driver, MotorTimeoutError
from throwopt.robot.model import RobotModel
from throwopt.sim.motors import SimulatedMotors, SimulatedMotorsError
from throwopt.sim.physics import ArmSimulator

OpenBus = Callable[[], can.BusABC]  # the `open_bus` fixture (tests/conftest.py)
P_LSB = 25.0 / 65535
V_LSB = {"AK80-9": 100.0 / 4095, "AK80-6": 152.0 / 4095}
T_LSB = {"AK80-9": 36.0 / 4095, "AK80-6": 24.0 / 4095}
Q0 = [0.2, 0.1, -0.1, 0.6]
TARGET = [0.6, 0.3, 0.2, 1.2]


def hold(target: list[float], kp: float = 60.0, kd: float = 2.0) -> list[MotorCommand]:
    return [MotorCommand(p_rad=p, kp=kp, kd=kd) for p in target]


def lock_step(driver: AK80Driver, motors: SimulatedMotors, commands, **kw):
    driver.send_commands(commands)
    motors.poll()
    return driver.collect_replies(**kw)


def enter(driver: AK80Driver, motors: SimulatedMotors):
    driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
    motors.poll()
    return driver.collect_replies()


def test_lock_step_100hz_holds_a_pose_on_the_real_arm(model: RobotModel, open_bus: OpenBus) -> None:
    with open_bus() as host, open_bus() as motor_side:
        arm = ArmSimulator(model, Q0, with_ball=False)
        motors = SimulatedMotors(motor_side, arm)
        driver = AK80Driver(host)
        first = enter(driver, motors)
        np.testing.assert_allclose([r.position_rad for r in first], Q0, atol=P_LSB)
        commands = hold(TARGET)
        for _ in range(150):  # 1.5 s at 100 Hz, each frame held for 10 ms
            replies = lock_step(driver, motors, commands)
            arm.advance(0.01)
        # The physics holds exactly what the firmware decodes (the quantised command).
        for index, command in enumerate(commands):
            frame = encode_command(
                DEFAULT_MODELS[index], command.p_rad, 0.0, command.kp, command.kd, 0.0
            )
            assert arm.commands[index] == decode_command(DEFAULT_MODELS[index], frame)
        # PD with gravity: settles near the target, off by about gravity torque / kp.
        offset = np.abs(arm.q_rad - np.array(TARGET))
        assert np.all(offset < 0.1), offset
        assert np.all(np.abs(arm.dq_rad_s) < 0.05), arm.dq_rad_s
        # The last replies carry the state of the physics when they were sent (before the
        # last advance): compare one more exchange with the current state, field by field.
        replies = lock_step(driver, motors, commands)
        for index, reply in enumerate(replies):
            name = DEFAULT_MODELS[index]
            assert reply.position_rad == pytest.approx(arm.q_rad[index], abs=P_LSB)
            assert reply.velocity_rad_s == pytest.approx(arm.dq_rad_s[index], abs=V_LSB[name])
            assert reply.torque_nm == pytest.approx(arm.tau_nm[index], abs=T_LSB[name])
            assert (reply.temperature_c, reply.error_code) == (25, 0)


def test_outside_motor_mode_nothing_is_applied(model: RobotModel, open_bus: OpenBus) -> None:
    with open_bus() as host, open_bus() as motor_side:
        arm = ArmSimulator(model, Q0, with_ball=False)
        motors = SimulatedMotors(motor_side, arm)
        driver = AK80Driver(host)
        replies = lock_step(driver, motors, hold(TARGET))
        assert len(replies) == 4
        assert arm.commands == (MotorCommand(),) * 4
        enter(driver, motors)
        lock_step(driver, motors, hold(TARGET))
        assert all(c.kp > 0 for c in arm.commands)
        driver.send_special(SpecialFrame.EXIT_MOTOR_MODE)
        motors.poll()
        driver.collect_replies(check_faults=False)
        assert arm.commands == (MotorCommand(),) * 4  # limp
        lock_step(driver, motors, hold(TARGET))
        assert arm.commands == (MotorCommand(),) * 4
        assert motors.stats.commands_ignored == 2 * 4 and motors.stats.commands_applied == 4


def test_zero_position_shifts_the_motor_frame(model: RobotModel, open_bus: OpenBus) -> None:
    with open_bus() as host, open_bus() as motor_side:
        arm = ArmSimulator(model, Q0, with_ball=False)
        motors = SimulatedMotors(motor_side, arm)
        driver = AK80Driver(host)
        driver.send_special(SpecialFrame.SET_ZERO_POSITION)
        motors.poll()
        zeroed = driver.collect_replies()
        assert all(abs(r.position_rad) <= P_LSB for r in zeroed)
        enter(driver, motors)
        lock_step(driver, motors, hold([0.0] * 4))
        # p* = 0 in the motor frame is the old Q0 in the physics (within one P LSB).
        np.testing.assert_allclose([c.p_rad for c in arm.commands], Q0, atol=P_LSB)


def test_real_time_thread_follows_the_clock(model: RobotModel, open_bus: OpenBus) -> None:
    with open_bus() as host, open_bus() as motor_side:
        arm = ArmSimulator(model, Q0, with_ball=False)
        motors = SimulatedMotors(motor_side, arm)
        driver = AK80Driver(host, timeout_s=0.2)
        with motors:
            started_s = time.monotonic()
            driver.enter_motor_mode()
            deadline_s = started_s + 5.0
            replies = driver.send(hold(TARGET))
            while time.monotonic() < deadline_s:
                with motors.lock:
                    if arm.t_s >= 0.3:
                        break
                replies = driver.send(hold(TARGET))
            else:
                pytest.fail("the physics did not reach 0.3 s within 5 s of wall time")
            wall_s = time.monotonic() - started_s
            assert [r.motor_id for r in replies] == [1, 2, 3, 4]
            motors.set_silent(2)
            with pytest.raises(MotorTimeoutError) as info:
                driver.send(hold(TARGET), timeout_s=0.05)
            assert info.value.missing_ids == (2,)
            motors.set_silent(2, False)
            driver.exit_motor_mode()
        assert not motors.is_running
        # Simulated time tracks the monotonic clock (it cannot run ahead of it).
        assert 0.3 <= arm.t_s and arm.t_s <= wall_s + 0.3
        assert arm.commands == (MotorCommand(),) * 4
        moved = np.abs(arm.q_rad - np.array(Q0))
        assert np.max(moved) > 0.05, "the held commands did not move the arm"


class FailingPhysics:
    """Test double: physics whose integration fails, to see the thread report it."""

    t_s = 0.0
    q_rad = dq_rad_s = tau_nm = np.zeros(4)

    def set_command(self, joint_index: int, command: MotorCommand) -> None:
        pass

    def advance(self, duration_s: float) -> None:
        raise FloatingPointError("integration blew up")


def test_thread_failure_is_raised_by_stop(open_bus: OpenBus) -> None:
    with open_bus() as host, open_bus() as motor_side:
        motors = SimulatedMotors(motor_side, FailingPhysics())
        motors.start()
        # the physics runs (and here fails) once a motor is in motor mode
        host.send(
            can.Message(
                arbitration_id=1, data=SpecialFrame.ENTER_MOTOR_MODE.value, is_extended_id=False
            )
        )
        deadline_s = time.monotonic() + 5.0
        while motors.is_running and time.monotonic() < deadline_s:
            time.sleep(0.001)  # polling a state with a deadline, not synchronising on time
        assert not motors.is_running
        with pytest.raises(SimulatedMotorsError, match="integration blew up"):
            motors.stop()


class NanPhysics(FailingPhysics):
    q_rad = np.array([0.0, np.nan, 0.0, 0.0])

    def advance(self, duration_s: float) -> None:
        pass


def test_unencodable_state_is_not_answered(open_bus: OpenBus) -> None:
    with open_bus() as host, open_bus() as motor_side:
        motors = SimulatedMotors(motor_side, NanPhysics())
        driver = AK80Driver(host, timeout_s=0.01)
        with pytest.raises(MotorTimeoutError) as info:
            lock_step(driver, motors, [MotorCommand()] * 4)
        assert info.value.missing_ids == (2,)
        assert motors.stats.malformed == 1


def test_misuse_and_configuration_errors(model: RobotModel, open_bus: OpenBus) -> None:
    with open_bus() as bus:
        arm = ArmSimulator(model, Q0, with_ball=False)
        with pytest.raises(SimulatedMotorsError, match="reply_can_id=1"):
            SimulatedMotors(bus, arm, reply_can_id=1)
        with pytest.raises(SimulatedMotorsError, match="reply_dlc=5"):
            SimulatedMotors(bus, arm, reply_dlc=5)
        with pytest.raises(SimulatedMotorsError, match="AK80-6, AK80-9"):
            SimulatedMotors(bus, arm, models=("AK80-9", "AK80-9", "AK80-9", "AK60-6"))
        motors = SimulatedMotors(bus, arm)
        with pytest.raises(SimulatedMotorsError, match="motor_id=9"):
            motors.set_silent(9)
        with pytest.raises(SimulatedMotorsError, match="error_code=256"):
            motors.set_error(1, 256)
        motors.start()
        try:
            with pytest.raises(SimulatedMotorsError, match="poll"):
                motors.poll()
            with pytest.raises(SimulatedMotorsError, match="already"):
                motors.start()
        finally:
            motors.stop()
        motors.stop()  # idempotent
