"""Parking (``throwopt.teleop.park``): the arm lowered to its hanging pose under control before
the motors leave motor mode, on the simulated arm the teleop program drives (python-can virtual
bus, simulated AK80s, Pinocchio physics), stepped by a fake clock."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from throwopt.errors import ConfigError
from throwopt.motors.command import MotorCommand
from throwopt.robot.model import load_model
from throwopt.services.arm import ArmConnection
from throwopt.teleop.clock import FakeClock
from throwopt.teleop.park import ParkConfig, park, rest_pose

RAISED_Q = np.array([1.2, 0.4, 0.6, 1.4])  # the arm up and forward, the elbow bent


@pytest.fixture(scope="module")
def model():
    return load_model()


def _raised_arm(model):
    """The simulated arm held at RAISED_Q in motor mode; (connection, clock)."""
    clock = FakeClock(0.0)
    arm = ArmConnection(model, clock, interface="virtual", channel=None)
    arm.enter_motor_mode()
    gravity = model.gravity_torque(RAISED_Q)
    hold = [MotorCommand(float(RAISED_Q[j]), 0.0, 60.0, 2.0, float(gravity[j])) for j in range(4)]
    for _ in range(150):  # 1.5 s to get there and settle
        clock.advance(0.01)
        arm.motors.send_commands(hold)
        replies = arm.motors.collect_replies(timeout_s=0.01)
    measured = (
        np.array([r.position_rad for r in replies]),
        np.array([r.velocity_rad_s for r in replies]),
    )
    assert np.max(np.abs(measured[0] - RAISED_Q)) < 0.1, measured
    return arm, clock, measured


def _let_go_and_watch(arm, clock, seconds: float) -> float:
    """Out of motor mode, the arm left to gravity: how far it moves [rad]."""
    simulator = arm.motors.simulator
    before = simulator.q_rad.copy()
    arm.safe_stop()
    for _ in range(int(seconds / 0.01)):
        clock.advance(0.01)
        arm.motors._catch_up()
    return float(np.max(np.abs(simulator.q_rad - before)))


class _Recorder:
    """The arm's motors, with every command kept."""

    def __init__(self, motors) -> None:
        self.motors = motors
        self.sent: list[list[MotorCommand]] = []

    def send_commands(self, commands):
        self.sent.append(list(commands))
        self.motors.send_commands(commands)

    def collect_replies(self, **kwargs):
        return self.motors.collect_replies(**kwargs)


def test_the_parked_arm_hangs_and_stays_when_the_motors_let_go(model) -> None:
    arm, clock, measured = _raised_arm(model)
    try:
        recorder = _Recorder(arm.motors)
        config = ParkConfig()
        report = park(recorder, clock, model, measured, config=config)
        assert report.outcome == "parked", report
        simulator = arm.motors.simulator
        rest = rest_pose(model)
        # the simulated arm itself (not the replies) hangs at the rest pose, at rest
        assert np.max(np.abs(simulator.q_rad - rest)) < config.tolerance_rad
        assert np.max(np.abs(simulator.dq_rad_s)) < 0.2
        # the way down: continuous, within the parking speed, never past the torque limits
        p = np.array([[c.p_rad for c in tick] for tick in recorder.sent])
        v = np.array([[c.v_rad_s for c in tick] for tick in recorder.sent])
        tau = np.array([[c.tau_ff_nm for c in tick] for tick in recorder.sent])
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(tau))
        assert np.max(np.abs(v)) <= config.max_velocity_rad_s + 1e-9
        assert np.max(np.abs(np.diff(p, axis=0))) <= config.max_velocity_rad_s * 0.01 + 1e-9
        assert np.max(np.abs(p[0] - measured[0])) < 0.02  # it starts where the arm is
        assert np.all(np.abs(tau) <= model.max_tau_nm)
        assert report.duration_s < 5.0
        moved = _let_go_and_watch(arm, clock, 1.0)
        assert moved < 0.05, moved
    finally:
        arm.close()


def test_without_parking_the_same_arm_falls(model) -> None:
    """The check above can fail: the raised arm let go without parking drops."""
    arm, clock, _ = _raised_arm(model)
    try:
        assert _let_go_and_watch(arm, clock, 1.0) > 0.3
    finally:
        arm.close()


class _FaultAfter:
    """The arm's motors; after ``good`` ticks the simulated motor ``motor_id`` starts to
    report an error code or falls silent (``SimulatedMotors``' own fault injection)."""

    def __init__(self, arm, motor_id: int, good: int, *, error_code: int = 0) -> None:
        self.arm, self.motor_id, self.good, self.error_code = arm, motor_id, good, error_code

    def send_commands(self, commands):
        if self.good == 0:
            if self.error_code:
                self.arm.simulated.set_error(self.motor_id, self.error_code)
            else:
                self.arm.simulated.set_silent(self.motor_id)
        self.good -= 1
        self.arm.motors.send_commands(commands)

    def collect_replies(self, **kwargs):
        return self.arm.motors.collect_replies(**kwargs)


def test_a_motor_fault_stops_parking_at_once(model) -> None:
    arm, clock, measured = _raised_arm(model)
    try:
        motors = _FaultAfter(arm, model.arm.can_ids[1], good=20, error_code=1)
        report = park(motors, clock, model, measured)
        assert report.outcome == "fault" and report.ticks == 21
        assert "error code 1" in report.reason
    finally:
        arm.close()


def test_a_silent_motor_stops_parking_after_the_missed_ticks(model) -> None:
    arm, clock, measured = _raised_arm(model)
    try:
        motors = _FaultAfter(arm, model.arm.can_ids[2], good=10)
        report = park(motors, clock, model, measured, config=ParkConfig(max_missed_ticks=4))
        assert report.outcome == "fault" and report.ticks == 14
        assert "no reply from motor id" in report.reason
    finally:
        arm.close()


def test_no_measured_state_is_said_not_guessed(model) -> None:
    clock = FakeClock(0.0)
    report = park(_Recorder(None), clock, model, None)
    assert report.outcome == "no_state" and report.ticks == 0
    nan = (np.full(4, np.nan), np.zeros(4))
    assert park(_Recorder(None), clock, model, nan).outcome == "no_state"


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_velocity_rad_s", 0.0),
        ("hold_s", -1.0),
        ("max_missed_ticks", 0),
        ("tolerance_rad", np.nan),
    ],
)
def test_bad_settings_are_refused(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        ParkConfig(**{field: value})


def test_the_rest_pose_is_where_gravity_holds_the_arm(model) -> None:
    """Independently of the gravity torque it was found with: the rest pose is a minimum of
    the arm's potential energy (Pinocchio's) against every joint that no stop holds."""
    import pinocchio as pin

    data = model.pin_model.createData()
    q = rest_pose(model)
    energy = pin.computePotentialEnergy(model.pin_model, data, q)
    for j in range(model.nv):
        for step in (-0.05, 0.05):
            moved = q.copy()
            moved[j] += step
            if not model.min_q_rad[j] <= moved[j] <= model.max_q_rad[j]:
                continue  # on its stop
            assert pin.computePotentialEnergy(model.pin_model, data, moved) >= energy - 1e-12
    assert not np.allclose(q, 0.0)  # the head's offset mass swings the hanging arm a little


def test_the_other_motors_park_the_arm_after_one_faulted(model) -> None:
    """A motor that faulted before parking (limp, reporting its error code) gets no torque;
    the healthy ones bring their joints to the rest pose."""
    arm, clock, measured = _raised_arm(model)
    try:
        elbow_id = model.arm.can_ids[3]
        arm.simulated.set_error(elbow_id, 1)
        recorder = _Recorder(arm.motors)
        report = park(recorder, clock, model, measured, faulted_ids=(elbow_id,))
        assert report.outcome == "parked", report
        rest = rest_pose(model)
        q = arm.motors.simulator.q_rad
        assert np.max(np.abs(q[:3] - rest[:3])) < ParkConfig().tolerance_rad
        elbow_commands = [tick[3] for tick in recorder.sent]
        assert all(c.kp == c.kd == c.tau_ff_nm == 0.0 for c in elbow_commands)
    finally:
        arm.close()


def test_sigterm_parks_the_arm_before_the_program_ends(tmp_path) -> None:
    """``throwopt teleop`` as its own process, stopped by SIGTERM mid-run with the arm raised
    (an operator's wind-up, then held where the mocap ended): its summary says the arm was
    parked at the hanging pose before the motors let go."""
    from service_doubles import ServiceProcess, endpoint, free_port

    from throwopt.operator.recording import write_recording
    from throwopt.services.mocap import synthetic_recording

    windup = tmp_path / "windup.csv"
    write_recording(windup, synthetic_recording(0, 3.0).between(0.9, 1.7))
    summary = tmp_path / "summary.json"
    teleop = ServiceProcess(
        [
            *("teleop", "--mode", "manual", "--duration", "60", "--status-line-s", "0"),
            *("--source", "recording", "--recording", str(windup)),
            *("--listen", endpoint(free_port()), "--summary-json", str(summary)),
        ]
    )
    try:
        teleop.wait_event("ready", 120.0)
        time.sleep(1.5)  # the wind-up is over: the arm holds its last pose
        code = teleop.terminate(timeout_s=30.0)
    finally:
        teleop.kill()
    assert code == 0
    report = json.loads(summary.read_text())["park"]
    model = load_model()
    rest = rest_pose(model)
    assert report["outcome"] == "parked"
    assert np.max(np.abs(np.asarray(report["start_q_rad"]) - rest)) > 0.3  # it was raised
    assert np.max(np.abs(np.asarray(report["final_q_rad"]) - rest)) < 0.05


def test_an_arm_stopped_mid_throw_is_braked_then_lowered(model) -> None:
    """Measured moving at 8 rad/s towards its limits (a stop in the middle of a throw): the
    command brakes at the brake limits, never past a joint limit and never faster than it
    started, then lowers the arm as from rest."""
    arm, clock, measured = _raised_arm(model)
    try:
        fast = (measured[0], np.array([8.0, 0.0, 0.0, 8.0]))
        recorder = _Recorder(arm.motors)
        config = ParkConfig()
        report = park(recorder, clock, model, fast, config=config)
        assert report.outcome == "parked", report
        p = np.array([[c.p_rad for c in tick] for tick in recorder.sent])
        v = np.array([[c.v_rad_s for c in tick] for tick in recorder.sent])
        assert np.all(p >= model.min_q_rad - 1e-9) and np.all(p <= model.max_q_rad + 1e-9)
        assert np.max(np.abs(v)) <= 8.0 + 1e-6
        # braked within the brake limit: at rest within 8 / 50 s and a few ticks of jerk
        slow = np.flatnonzero(np.max(np.abs(v), axis=1) <= config.max_velocity_rad_s)
        assert slow.size and slow[0] * 0.01 <= 8.0 / config.brake_accel_rad_s2 + 0.1
        assert np.max(np.abs(np.diff(v, axis=0))) <= config.brake_accel_rad_s2 * 0.01 + 1e-6
        rest = rest_pose(model)
        assert np.max(np.abs(arm.motors.simulator.q_rad - rest)) < config.tolerance_rad
    finally:
        arm.close()
