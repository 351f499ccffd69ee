"""The simulated motors' real-time thread on a machine too busy for its physics: it lets the
time beyond ``MAX_BEHIND_S`` go (``lag_drops``) and keeps answering frames, instead of chasing
its backlog with the lock held. A clock that jumps stands in for a stalled process."""

from __future__ import annotations

import threading
import time
import uuid

import can
import numpy as np

from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import AK80Driver
from throwopt.sim.motors import MAX_BEHIND_S, MAX_SLICE_S, SimulatedMotors
from throwopt.sim.physics import ArmSimulator


class JumpingClock:
    """Real time plus an offset that a test can jump forward."""

    def __init__(self) -> None:
        self.offset_s = 0.0
        self.lock = threading.Lock()

    def __call__(self) -> float:
        with self.lock:
            return time.monotonic() + self.offset_s

    def jump(self, seconds: float) -> None:
        with self.lock:
            self.offset_s += seconds


def test_a_clock_far_ahead_of_the_physics_is_let_go_and_frames_are_answered(model) -> None:
    channel = f"test-simmotors-lag-{uuid.uuid4().hex}"
    motor_bus = can.Bus(interface="virtual", channel=channel)
    client_bus = can.Bus(interface="virtual", channel=channel)
    clock = JumpingClock()
    q0 = np.clip(np.zeros(model.nv), model.min_q_rad, model.max_q_rad)
    simulator = ArmSimulator(model, q0, with_ball=False)
    motors = SimulatedMotors(
        motor_bus,
        simulator,
        can_ids=model.arm.can_ids,
        models=[a or "AK80-9" for a in model.actuators],
        clock=clock,
    )
    try:
        motors.start()
        driver = AK80Driver.for_robot(client_bus, model, timeout_s=1.0)
        replies = driver.enter_motor_mode(timeout_s=1.0)
        q = np.array([r.position_rad for r in replies])
        hold = [MotorCommand(float(x), 0.0, 20.0, 1.0, 0.0) for x in q]
        driver.send_commands(hold)
        driver.collect_replies(timeout_s=1.0)
        with motors.lock:
            t_before = simulator.t_s
        clock.jump(30.0)  # 30 s of physics it could never catch up with in time
        answered = 0
        deadline = time.monotonic() + 10.0
        while answered < 5 and time.monotonic() < deadline:
            driver.send_commands(hold)
            driver.collect_replies(timeout_s=1.0)
            answered += 1
        assert answered == 5
        stats = motors.stats
        assert stats.lag_drops >= 1, stats
        with motors.lock:
            advanced_s = simulator.t_s - t_before
        # the jump was let go: the physics moved on by about the time that really passed and
        # at most MAX_BEHIND_S per drop, not by the 30 s the clock jumped
        assert advanced_s < 5.0, advanced_s
        assert advanced_s >= MAX_SLICE_S
        assert stats.lag_drops * MAX_BEHIND_S < 30.0
    finally:
        if motors.is_running:
            motors.stop()
        motor_bus.shutdown()
        client_bus.shutdown()
