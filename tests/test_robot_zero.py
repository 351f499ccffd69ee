"""Motor direction and zero offset (``throwopt.motors.mounting``) where joint angles meet the
motors, and ``throwopt robot zero``, against simulated AK80s on a python-can virtual bus.

A motor mounted reversed and off zero must give the same joint-space behaviour as one that is
not, once the configuration says how it is mounted; zeroing an arm whose motors sit at known
offsets must write those offsets back (to the position code's resolution)."""

from __future__ import annotations

import builtins
import json
import time
from dataclasses import replace
from pathlib import Path

import can
import numpy as np
import pytest

from throwopt.cli import main
from throwopt.motors.ak80 import SpecialFrame, decode_command, parameter_table
from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import AK80Driver
from throwopt.motors.mounting import MountedSimulator, Mounting
from throwopt.robot.robotfile import default_robot_file, read_robot_file, robot_file_text
from throwopt.sim.physics import ArmSimulator
from throwopt.teleop.park import rest_pose

#: One motor mounted each way, with offsets of both signs [rad].
MOUNTINGS = (Mounting(-1, 0.7), Mounting(1, -0.3), Mounting(-1, 1.1), Mounting(-1, -2.25))
#: One LSB of the 16-bit position code over [-12.5, 12.5] rad.
P_LSB_RAD = 25.0 / 65535


@pytest.fixture(scope="module")
def robot():
    return default_robot_file()


def _mounted_file(robot, folder: Path, mountings=MOUNTINGS, name: str = "robot.toml") -> Path:
    """``robot`` with each joint's motor mounted as ``mountings`` say, written into ``folder``."""
    joints = tuple(
        replace(j, direction=m.direction, zero_offset_rad=m.zero_offset_rad)
        for j, m in zip(robot.joints, mountings, strict=True)
    )
    path = folder / name
    path.write_text(robot_file_text(replace(robot, joints=joints), folder=folder))
    return path


def test_a_mounting_is_its_own_way_back() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        m = Mounting(int(rng.choice([-1, 1])), float(rng.uniform(-3, 3)))
        q, v, tau = rng.uniform(-3, 3, size=3)
        command = MotorCommand(q, v, 12.0, 0.5, tau)
        motor = m.command_to_motor(command)
        assert motor.p_rad == pytest.approx(m.direction * q + m.zero_offset_rad, abs=1e-12)
        assert (motor.v_rad_s, motor.tau_ff_nm) == (m.direction * v, m.direction * tau)
        assert (motor.kp, motor.kd) == (12.0, 0.5)  # a reversed axis keeps its gains
        back = m.command_to_joint(motor)
        assert back.p_rad == pytest.approx(q, abs=1e-12)
        assert m.joint_position(m.motor_position(q)) == pytest.approx(q, abs=1e-12)
    with pytest.raises(ValueError, match="direction=0"):
        Mounting(0, 0.0)


def _run(simulated_motor_bus, model, mountings, ticks: int = 60):
    """A PD move in joint space, lock-step, through the driver and simulated motors mounted as
    ``mountings``: the physics' joint positions and the replies per tick."""
    q0 = rest_pose(model)
    physics = ArmSimulator(model, q0, with_ball=False)
    rig = simulated_motor_bus(
        MountedSimulator(physics, mountings),
        name="mounting",
        can_ids=model.arm.can_ids,
        models=list(model.actuators),
    )
    driver = AK80Driver(
        rig.host_bus, can_ids=model.arm.can_ids, models=model.actuators, mountings=mountings
    )
    driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
    rig.motors.poll(0.05)
    driver.collect_replies(timeout_s=0.05)
    target = q0 + np.array([0.4, 0.3, -0.5, 0.8])
    physical, replies, held = [], [], []
    for _ in range(ticks):
        commands = [
            MotorCommand(float(target[j]), 0.0, 30.0, 1.0, float(g))
            for j, g in enumerate(model.gravity_torque(physics.q_rad))
        ]
        driver.send_commands(commands)
        rig.motors.poll(0.05)
        replies.append([r.position_rad for r in driver.collect_replies(timeout_s=0.05)])
        held.append([rig.motors.held_command(i).p_rad for i in model.arm.can_ids])
        physics.advance(0.01)
        physical.append(np.array(physics.q_rad, dtype=float))
    return np.array(physical), np.array(replies), np.array(held), target


def test_a_reversed_motor_with_an_offset_behaves_the_same_in_joint_space(
    simulated_motor_bus, robot
) -> None:
    model = robot.model
    straight = _run(simulated_motor_bus, model, (Mounting(),) * 4)
    mounted = _run(simulated_motor_bus, model, MOUNTINGS)
    q_straight, q_mounted = straight[0], mounted[0]
    assert np.max(np.abs(q_straight[-1] - q_straight[0])) > 0.2  # the arm did move
    # the same motion (the codes differ by the offsets' rounding: a fraction of an LSB per tick)
    assert np.max(np.abs(q_mounted - q_straight)) < 20 * P_LSB_RAD
    # the replies are joint angles: the physics' own, to one LSB
    assert np.max(np.abs(mounted[1][1:] - q_mounted[:-1])) < 2 * P_LSB_RAD
    # on the bus, the motors got motor angles: d * target + offset
    expected = np.array([m.motor_position(t) for m, t in zip(MOUNTINGS, mounted[3], strict=True)])
    assert np.max(np.abs(mounted[2] - expected)) < 2 * P_LSB_RAD
    assert np.max(np.abs(mounted[2] - straight[2])) > 0.5  # and not the joint angles


@pytest.fixture
def hanging_arm(simulated_motor_bus, robot):
    """Simulated motors mounted as MOUNTINGS on the arm hanging at rest (real-time thread)."""

    def make(mountings=MOUNTINGS, can_ids=None, physics=None):
        model = robot.model
        ids = tuple(can_ids or model.arm.can_ids)
        rig = simulated_motor_bus(
            physics
            or MountedSimulator(ArmSimulator(model, rest_pose(model), with_ball=False), mountings),
            name="robot-zero",
            can_ids=ids,
            models=list(model.actuators)[: len(ids)],
        )
        rig.motors.start()
        return rig

    return make


def _zero(channel: str, robot_path: Path, out: Path, *extra: str) -> int:
    return main(
        [
            "robot", "zero", "--robot", str(robot_path), "--can-interface", "virtual",
            "--can-channel", channel, "--out", str(out), "--settle-s", "0.05", *extra,
        ]
    )  # fmt: skip


def test_zero_recovers_the_offsets_and_check_then_agrees(
    hanging_arm, robot, tmp_path: Path, capsys
) -> None:
    rig = hanging_arm()
    # the file knows the directions, not the offsets yet
    unknown = tuple(Mounting(m.direction, 0.0) for m in MOUNTINGS)
    start = _mounted_file(robot, tmp_path, unknown)
    out = tmp_path / "zeroed.toml"
    offsets_json = tmp_path / "zero.json"
    assert _zero(rig.channel, start, out, "--yes", "--json", str(offsets_json)) == 0
    text = capsys.readouterr().out
    assert "new offset" in text and f"wrote {out}" in text
    zeroed = read_robot_file(out)
    written = np.array([j.zero_offset_rad for j in zeroed.joints])
    true = np.array([m.zero_offset_rad for m in MOUNTINGS])
    assert np.max(np.abs(written - true)) <= P_LSB_RAD, written - true
    assert json.loads(offsets_json.read_text())["zero_offsets_rad"] == written.tolist()
    assert read_robot_file(start).joints[0].zero_offset_rad == 0.0  # the input is untouched
    for can_id in zeroed.can_ids:
        assert not rig.motors.is_in_motor_mode(can_id)  # no torque, ever
    assert rig.motors.stats.commands_applied == 0
    report_path = tmp_path / "check.json"
    code = main(
        ["robot", "check", "--robot", str(out), "--can-channel", rig.channel, "--can-interface",
         "virtual", "--json", str(report_path)]
    )  # fmt: skip
    report = json.loads(report_path.read_text())
    assert code == 0 and report["ok"], capsys.readouterr().out
    measured = np.array([j["position_rad"] for j in report["joints"]])
    assert np.max(np.abs(measured - rest_pose(robot.model))) <= 2 * P_LSB_RAD


def test_zero_at_the_urdf_zero_and_overwriting_the_input_when_named(
    hanging_arm, robot, tmp_path: Path
) -> None:
    model = robot.model
    q0 = np.zeros(model.nv)
    rig = hanging_arm(physics=MountedSimulator(ArmSimulator(model, q0, with_ball=False), MOUNTINGS))
    start = _mounted_file(robot, tmp_path, tuple(Mounting(m.direction, 0.0) for m in MOUNTINGS))
    assert _zero(rig.channel, start, start, "--yes", "--pose", "zero") == 0
    written = np.array([j.zero_offset_rad for j in read_robot_file(start).joints])
    assert np.max(np.abs(written - [m.zero_offset_rad for m in MOUNTINGS])) <= P_LSB_RAD


def test_the_default_configuration_reads_the_mounted_arm_outside_its_limits(
    hanging_arm, tmp_path: Path, capsys
) -> None:
    rig = hanging_arm()
    report_path = tmp_path / "check.json"
    code = main(["robot", "check", "--can-channel", rig.channel, "--json", str(report_path)])
    report = json.loads(report_path.read_text())
    assert code == 1
    # joint 3 (elbow, offset -2.25 rad) reads -2.25 rad: below its 0 rad stop
    assert report["joints"][3]["position_rad"] == pytest.approx(-2.25, abs=2 * P_LSB_RAD)
    assert "outside limits" in report["joints"][3]["problems"][0]


class _Drifting:
    """A motor whose encoder creeps while it reports zero velocity (the arm swinging slowly)."""

    def __init__(self, n: int, rate_rad_s: float, velocity_rad_s: float = 0.0) -> None:
        self.t0 = time.monotonic()
        self.rate = rate_rad_s
        self.n = n
        self.velocity = velocity_rad_s
        self.t_s = 0.0

    def set_command(self, joint_index: int, command: MotorCommand) -> None:
        pass

    def advance(self, duration_s: float) -> None:
        self.t_s += duration_s

    @property
    def q_rad(self):
        return np.full(self.n, self.rate * (time.monotonic() - self.t0))

    @property
    def dq_rad_s(self):
        return np.full(self.n, self.velocity)

    @property
    def tau_nm(self):
        return np.zeros(self.n)


@pytest.mark.parametrize(
    ("setup", "expected"),
    [
        ("missing", "motor id 4 (elbow) is missing"),
        ("error", "motor id 2 (shoulder_roll) reports error code 2 (over-current)"),
        ("turning", "motor id 1 (shoulder_pitch) is moving: -0.476 rad/s"),  # reversed, 1 LSB down
        ("drifting", "motor id 1 (shoulder_pitch) is moving: +0.0"),
    ],
)
def test_zero_refuses_in_one_line(
    hanging_arm, robot, tmp_path: Path, capsys, setup: str, expected: str
) -> None:
    if setup == "missing":
        rig = hanging_arm(can_ids=robot.can_ids[:3])
    elif setup == "turning":
        rig = hanging_arm(physics=_Drifting(4, 0.0, velocity_rad_s=0.5))
    elif setup == "drifting":
        rig = hanging_arm(physics=_Drifting(4, 0.2))
    else:
        rig = hanging_arm()
        rig.motors.set_error(robot.can_ids[1], 2)
    out = tmp_path / "new.toml"
    assert _zero(rig.channel, _mounted_file(robot, tmp_path), out, "--yes") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("throwopt robot zero: refused: "), err
    assert expected in err[0], err
    assert not out.exists()


def test_zero_asks_first_and_writes_only_on_yes(
    hanging_arm, robot, tmp_path: Path, capsys, monkeypatch
) -> None:
    rig = hanging_arm()
    start = _mounted_file(robot, tmp_path)
    out = tmp_path / "new.toml"
    asked: list[str] = []
    monkeypatch.setattr(builtins, "input", lambda q: asked.append(q) or "n")
    assert _zero(rig.channel, start, out) == 1
    assert asked and str(out) in asked[0] and not out.exists()
    assert "not written" in capsys.readouterr().err

    def no_terminal(question: str) -> str:
        raise EOFError

    monkeypatch.setattr(builtins, "input", no_terminal)
    assert _zero(rig.channel, start, out) == 1 and not out.exists()
    monkeypatch.setattr(builtins, "input", lambda q: "yes")
    assert _zero(rig.channel, start, out) == 0 and out.exists()


def test_zero_does_not_write_the_embedded_default(capsys) -> None:
    from throwopt.robot.robotfile import DEFAULT_ROBOT_FILE

    before = DEFAULT_ROBOT_FILE.read_text()
    assert main(["robot", "zero", "--out", str(DEFAULT_ROBOT_FILE), "--yes"]) == 2
    assert "embedded default" in capsys.readouterr().err
    assert DEFAULT_ROBOT_FILE.read_text() == before


def test_the_files_firmware_and_mountings_reach_the_driver(robot, tmp_path: Path) -> None:
    path = _mounted_file(robot, tmp_path)
    path.write_text(path.read_text().replace('firmware = "V1.0.8"', 'firmware = "V2"'))
    model = read_robot_file(path).model
    channel = f"throwopt-firmware-{time.monotonic_ns()}"
    host = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    wire = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        driver = AK80Driver.for_robot(host, model)
        assert driver.mountings == MOUNTINGS
        driver.send_commands([MotorCommand(0.2, 20.0, 5.0, 0.1, 1.0)] * 4)
        frames = [wire.recv(timeout=1.0) for _ in range(4)]
    finally:
        host.shutdown()
        wire.shutdown()
    for frame, m, name in zip(frames, MOUNTINGS, model.actuators, strict=True):
        on_v2 = decode_command(name, frame.data, table="V2")
        # V2's AK80-9 velocity range is +-25.64 rad/s, V1.0.8's +-50: only V2 reads 20 rad/s back
        v_lsb = 2 * parameter_table(name, "V2").max_v_rad_s / 4095
        assert on_v2.v_rad_s == pytest.approx(m.direction * 20.0, abs=v_lsb)
        assert on_v2.p_rad == pytest.approx(m.motor_position(0.2), abs=P_LSB_RAD)
        if name == "AK80-9":
            assert abs(decode_command(name, frame.data).v_rad_s) > 30.0


def test_teleop_with_a_mounted_arm_parks_it_at_the_hanging_pose(
    robot, tmp_path: Path, monkeypatch
) -> None:
    """``teleop --robot``: the simulated arm's motors mounted reversed and off zero as the file
    says; the run ends with the arm parked at the hanging pose in joint space."""
    import throwopt.sim.motors
    from throwopt.sim.motors import SimulatedMotors

    made: list = []

    class Recorded(SimulatedMotors):
        def __init__(self, bus, simulator, **kwargs) -> None:
            super().__init__(bus, simulator, **kwargs)
            made.append(simulator)

    monkeypatch.setattr(throwopt.sim.motors, "SimulatedMotors", Recorded)
    summary_path = tmp_path / "summary.json"
    argv = [
        "teleop", "--mode", "manual", "--duration", "1", "--realtime", "off",
        "--listen", "tcp/127.0.0.1:7930", "--connect", "tcp/127.0.0.1:7931",
        "--status-line-s", "0", "--robot", str(_mounted_file(robot, tmp_path)),
        "--summary-json", str(summary_path),
    ]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(summary_path.read_text())
    assert summary["park"]["outcome"] == "parked", summary["park"]
    (mounted,) = made
    assert isinstance(mounted, MountedSimulator) and mounted.mountings == MOUNTINGS
    hanging = rest_pose(robot.model)
    assert np.max(np.abs(np.asarray(mounted.inner.q_rad) - hanging)) < 0.05
    assert np.max(np.abs(np.asarray(summary["park"]["final_q_rad"]) - hanging)) < 0.05
    # the motors themselves sit far from the joint angles: d * q + offset
    motor_q = np.array([m.motor_position(q) for m, q in zip(MOUNTINGS, hanging, strict=True)])
    assert np.max(np.abs(mounted.q_rad - motor_q)) < 0.05


@pytest.mark.parametrize(
    ("model", "firmware", "direction", "offset_rad", "is_inside"),
    [
        # elbow limits [0, 2.6] rad; the motor reads direction * q + offset, |p| <= max_p
        ("AK80-6", "V1.0.8", 1, 12.5 - 2.6, True),  # the top of the range lands on +12.5
        ("AK80-6", "V1.0.8", 1, 12.5 - 2.6 + 1e-6, False),
        ("AK80-6", "V1.0.8", -1, 12.4, True),  # reversed: the range runs down from the offset
        ("AK80-6", "V1.0.8", -1, -12.5 + 2.6 - 1e-6, False),
        ("AK80-6", "V1.0.8", -1, 12.5 + 1e-6, False),
        ("AK80-6", "V1", 1, 50.0, True),  # the V1 table carries +-95.5 rad
    ],
)
def test_a_joint_range_off_its_motors_codec_range_is_a_problem(
    model: str, firmware: str, direction: int, offset_rad: float, is_inside: bool
) -> None:
    from throwopt.motors.bringup import JointSpec, motor_range_problem

    spec = JointSpec("elbow", 4, model, 0.0, 2.6, firmware, direction, offset_rad)
    problem = motor_range_problem(spec)
    assert (problem is None) == is_inside, problem
    if not is_inside:
        assert problem is not None and problem.startswith("motor range: limits [+0.00, +2.60]")
        assert f"+-{parameter_table(model, firmware).max_p_rad:g} rad" in problem
    # the offset given overrides the spec's
    assert (motor_range_problem(replace(spec, zero_offset_rad=0.0), offset_rad) is None) == (
        is_inside
    )


def test_check_refuses_a_file_whose_offset_puts_a_joint_off_its_motors_range(
    hanging_arm, robot, tmp_path: Path, capsys
) -> None:
    """The simulated elbow motor reads 11.5 rad at the joint's 0: every reading is in the codec's
    range, but the joint's 1.0..2.6 rad would be 12.5..14.1 rad on the motor. The file is
    refused (one line, exit 2) before the bus opens."""
    far = (*MOUNTINGS[:3], Mounting(1, 11.5))
    rig = hanging_arm(mountings=far)
    path = _mounted_file(robot, tmp_path, far)
    report_path = tmp_path / "check.json"
    code = main(
        ["robot", "check", "--robot", str(path), "--can-interface", "virtual", "--can-channel",
         rig.channel, "--json", str(report_path)]
    )  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and not report_path.exists(), err
    assert "joints[3] (elbow): motor range" in err[0], err
    assert "[+11.50, +14.10] rad on the motor" in err[0], err
    # and zeroing that arm refuses to write the offset it measured
    start = _mounted_file(robot, tmp_path, tuple(Mounting(m.direction, 0.0) for m in far), "z.toml")
    out = tmp_path / "zeroed.toml"
    capsys.readouterr()
    assert _zero(rig.channel, start, out, "--yes") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "motor id 4 (elbow) at the measured zero offset" in err[0], err
    assert "motor range" in err[0] and not out.exists()


def test_zero_at_the_urdf_zero_refuses_a_zero_outside_the_limits(
    robot, tmp_path: Path, capsys
) -> None:
    base = tmp_path / "base.toml"
    base.write_text(robot_file_text(robot, folder=tmp_path))
    narrowed = base.read_text().replace("min_q_rad = -0.6", "min_q_rad = 0.2", 1)
    path = tmp_path / "narrow.toml"
    path.write_text(narrowed)
    assert read_robot_file(path).model.min_q_rad[1] == 0.2
    out = tmp_path / "new.toml"
    code = main(
        ["robot", "zero", "--robot", str(path), "--pose", "zero", "--out", str(out), "--yes"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "--pose zero: shoulder_roll's zero lies outside its limits [0.2, 2.8] rad" in err[0]
    assert not out.exists()
