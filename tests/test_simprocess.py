"""throwopt.sim.process: the loopback TCP CAN bus (hub and peers on 127.0.0.1) and the simulated
robot in its own process, driven by the real AK80 driver."""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Iterator

import can
import numpy as np
import pytest

from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import AK80Driver, MotorTimeoutError
from throwopt.robot.model import RobotModel
from throwopt.sim.process import (
    LoopbackBus,
    LoopbackBusError,
    SimulatedRobotError,
    SimulatedRobotProcess,
    parse_channel,
)

Q0 = [0.2, 0.1, -0.1, 0.6]
TARGET = [0.6, 0.3, 0.2, 1.2]


def _recv_within(bus: can.BusABC, deadline_s: float = 2.0) -> can.Message:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        message = bus.recv(timeout=0.05)
        if message is not None:
            return message
    pytest.fail(f"no frame on {bus.channel_info} within {deadline_s} s")


def _is_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the pid exists
    except ProcessLookupError:
        return False
    return True


@pytest.fixture
def hub() -> Iterator[LoopbackBus]:
    bus = LoopbackBus("tcp:127.0.0.1:0", listen=True)
    yield bus
    bus.shutdown()


FRAMES = [
    can.Message(arbitration_id=0x1, data=bytes(range(8)), is_extended_id=False),
    can.Message(arbitration_id=0x1ABCDEF, data=b"\x01\x02", is_extended_id=True),
    can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
    can.Message(arbitration_id=0x12, dlc=3, is_remote_frame=True, is_extended_id=False),
]


def test_frames_cross_between_hub_and_peers_like_a_bus(hub: LoopbackBus) -> None:
    assert hub.port > 0 and hub.channel == f"tcp:127.0.0.1:{hub.port}"
    with LoopbackBus(hub.channel) as one, LoopbackBus(hub.channel) as two:
        deadline = time.monotonic() + 2.0
        while hub.peer_count < 2 and time.monotonic() < deadline:
            hub.recv(timeout=0.01)  # the hub accepts as it receives
        assert hub.peer_count == 2
        for frame in FRAMES:
            one.send(frame)
            for receiver in (hub, two):  # everyone but the sender hears it
                got = _recv_within(receiver)
                assert got.arbitration_id == frame.arbitration_id
                assert got.is_extended_id == frame.is_extended_id
                assert got.is_remote_frame == frame.is_remote_frame
                assert got.dlc == frame.dlc
                if not frame.is_remote_frame:
                    assert bytes(got.data) == bytes(frame.data)
        assert one.recv(timeout=0.05) is None  # no echo of its own frames
        hub.send(FRAMES[0])
        assert bytes(_recv_within(one).data) == bytes(FRAMES[0].data)
        assert bytes(_recv_within(two).data) == bytes(FRAMES[0].data)
    # the peers went away: the hub notices on its next receive
    deadline = time.monotonic() + 2.0
    while hub.peer_count and time.monotonic() < deadline:
        hub.recv(timeout=0.01)
    assert hub.peer_count == 0


def test_only_loopback_and_classic_frames(hub: LoopbackBus) -> None:
    assert parse_channel("tcp:127.0.0.1:5000") == ("127.0.0.1", 5000)
    for bad, match in (
        ("tcp:0.0.0.0:5000", "only 127.0.0.1"),
        ("tcp:192.168.1.2:5000", "only 127.0.0.1"),
        ("udp:127.0.0.1:5000", "tcp:127.0.0.1:PORT"),
        ("tcp:127.0.0.1:x", "not an integer"),
        ("tcp:127.0.0.1:70000", "outside"),
        ("can0", "tcp:127.0.0.1:PORT"),
    ):
        with pytest.raises(LoopbackBusError, match=match):
            LoopbackBus(bad)
    with pytest.raises(LoopbackBusError, match="port > 0"):
        LoopbackBus("tcp:127.0.0.1:0")
    with pytest.raises(LoopbackBusError, match="no loopback CAN hub"):
        LoopbackBus(f"tcp:127.0.0.1:{_free_port()}", connect_timeout_s=0.1)
    with LoopbackBus(hub.channel) as peer:
        with pytest.raises(LoopbackBusError, match="classic CAN"):
            peer.send(can.Message(arbitration_id=1, data=bytes(12), is_fd=True))
    closed = LoopbackBus(hub.channel)
    closed.shutdown()
    with pytest.raises(LoopbackBusError, match="shut down"):
        closed.send(FRAMES[0])


def _free_port() -> int:
    probe = LoopbackBus("tcp:127.0.0.1:0", listen=True)
    port = probe.port
    probe.shutdown()
    return port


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
