"""throwopt.sim.process: the simulated robot in its own process, driven by the real AK80 driver
over the loopback TCP CAN bus."""

from __future__ import annotations

import multiprocessing
import os
import time

import numpy as np
import pytest

from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import AK80Driver, MotorTimeoutError
from throwopt.robot.model import RobotModel
from throwopt.sim.process import SimulatedRobotError, SimulatedRobotProcess

pytestmark = pytest.mark.slow  # each test runs the robot in a process of its own

Q0 = [0.2, 0.1, -0.1, 0.6]
TARGET = [0.6, 0.3, 0.2, 1.2]


def _is_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the pid exists
    except ProcessLookupError:
        return False
    return True


def test_robot_process_answers_the_driver_in_real_time(model: RobotModel) -> None:
    robot = SimulatedRobotProcess(Q0)
    try:
        channel = robot.start()
        pid = robot.pid
        assert pid is not None and pid != os.getpid() and _is_running(pid)
        assert channel.startswith("tcp:127.0.0.1:")
        driver = AK80Driver.for_robot(robot.open_bus(), model, timeout_s=0.2)
        first = driver.enter_motor_mode()
        np.testing.assert_allclose([r.position_rad for r in first], Q0, atol=1e-3)
        hold = [MotorCommand(p_rad=p, kp=60.0, kd=2.0) for p in TARGET]
        started = robot.snapshot().t_s
        deadline_s = time.monotonic() + 10.0
        while time.monotonic() < deadline_s:
            replies = driver.send(hold)
            if robot.snapshot().t_s - started > 0.3:
                break
        else:
            pytest.fail("the robot's physics did not advance 0.3 s within 10 s")
        snapshot = robot.snapshot()
        assert snapshot.pid == pid
        assert np.max(np.abs(snapshot.q_rad - np.array(Q0))) > 0.05, "the arm did not move"
        np.testing.assert_allclose(
            [r.position_rad for r in replies], snapshot.q_rad, atol=0.05
        )  # replies carry the arm's state (a few ms older than the snapshot)
        # (the step to TARGET is no gentle motion: the ball may well have been flung out)
        assert snapshot.ball is not None and {"is_held", "release"} <= set(snapshot.ball)
        assert snapshot.motors["commands_applied"] >= 4
        # fault injection reaches the child
        robot.set_silent(2)
        with pytest.raises(MotorTimeoutError) as info:
            driver.send(hold, timeout_s=0.05)
        assert info.value.missing_ids == (2,)
        robot.set_silent(2, False)
        with pytest.raises(SimulatedRobotError, match="motor_id=9"):
            robot.set_error(9, 1)
        driver.exit_motor_mode()
    finally:
        final = robot.stop()
    assert final is not None and final.t_s > started
    assert not robot.is_alive and not _is_running(pid)
    assert multiprocessing.active_children() == []
    robot.stop()  # idempotent


def test_a_robot_that_cannot_start_says_why_and_leaves_nothing() -> None:
    robot = SimulatedRobotProcess(Q0, urdf="/nonexistent/arm.urdf", start_timeout_s=30.0)
    with pytest.raises(SimulatedRobotError, match="failed to start"):
        robot.start()
    assert not robot.is_alive
    assert robot.pid is not None and not _is_running(robot.pid)
    assert multiprocessing.active_children() == []
    with pytest.raises(SimulatedRobotError, match="q0_rad"):
        SimulatedRobotProcess([0.0, float("nan"), 0.0, 0.0])


def test_bench_teleop_runs_on_the_robot_process() -> None:
    from throwopt.benchmarks.teleop import measure

    result = measure(duration_s=0.6, robot="process")
    assert result["robot"] == "process" and result["ticks"] >= 30
    assert set(result["period_jitter_ms"]) == {"p50", "p90", "p99", "max"}
    assert set(result["latency_ms"]) == {"median", "p90", "p99", "max"}
    assert result["robot_t_s"] > 0.5  # the child's physics ran in real time meanwhile
    pid = result["robot_pid"]
    assert pid is not None and pid != os.getpid() and not _is_running(pid)
    assert multiprocessing.active_children() == []
