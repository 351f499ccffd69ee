"""``throwopt teleop --sim-arm process``: the simulated arm in its own process behind the
driver, as a real robot on its own bus; its counters, its ball and its end."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from throwopt.errors import ConfigError
from throwopt.motors.command import MotorCommand
from throwopt.services.arm import ArmConnection
from throwopt.teleop.clock import MonotonicClock


def test_the_arm_in_its_own_process_answers_the_driver_and_gets_its_ball(model) -> None:
    arm = ArmConnection(
        model, MonotonicClock(), interface="virtual", channel=None, sim_arm="process"
    )
    try:
        process = arm.robot_process
        assert process is not None and process.is_alive
        q = arm.enter_motor_mode()
        np.testing.assert_allclose(q, arm.rest_q_rad, atol=1e-3)
        hold = [MotorCommand(float(x), 0.0, 20.0, 1.0, 0.0) for x in q]
        answered = 0
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and answered < 20:
            arm.motors.send_commands(hold)
            arm.motors.collect_replies(timeout_s=0.5)
            answered += 1
            time.sleep(0.01)
        assert answered == 20
        stats = arm.simulated.stats
        assert stats.commands_applied >= 20 and stats.replies_sent >= 24, stats
        # the ball goes into the head once the motors hold the arm
        snapshot = process.snapshot()
        while snapshot.ball is None and time.monotonic() < deadline + 5.0:
            time.sleep(0.05)
            snapshot = process.snapshot()
        assert snapshot.ball is not None
        pid = process.pid
    finally:
        arm.safe_stop()
        arm.close()
    assert arm.robot_process is None
    assert pid is not None
    with pytest.raises(ProcessLookupError):  # the child is gone
        os.kill(pid, 0)


def test_an_unknown_place_for_the_arm_says_which(model) -> None:
    with pytest.raises(ConfigError, match="sim_arm='elsewhere'"):
        ArmConnection(
            model, MonotonicClock(), interface="virtual", channel=None, sim_arm="elsewhere"
        )
