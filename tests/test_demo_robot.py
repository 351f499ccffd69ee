"""``throwopt demo --robot``: the robot file reaches every part of the demo, the lock-step
experiment's arm and gains, both planner services and the teleop client. Checked on the
settings each part gets (and their own parsers taking them), not by a second demo run."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from throwopt.cli import build_parser
from throwopt.experiment.demo import DemoSettings, demo_arm, planner_args, teleop_args
from throwopt.robot.config import ACTUATOR_FIGURES
from throwopt.robot.model import load_model
from throwopt.robot.robotfile import RobotFileError, default_robot_file, robot_file_text
from throwopt.teleop.config import ClientConfig

ENDPOINT = "tcp/127.0.0.1:7945"


@pytest.fixture(scope="module")
def robot_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default arm with an AK80-9 at the elbow (the URDF says AK80-6), narrower limits, a
    mounted elbow motor and softer gains."""
    folder = tmp_path_factory.mktemp("robot")
    default = default_robot_file()
    roll = dataclasses.replace(default.joints[1], min_q_rad=-0.3)
    elbow = dataclasses.replace(
        default.joints[3], model="AK80-9", max_q_rad=2.2, direction=-1, zero_offset_rad=0.5
    )
    gains = dataclasses.replace(
        default.gains, manual_kp_nm_rad=(40.0, 40.0, 20.0, 20.0), hold_kp_nm_rad=8.0
    )
    mine = dataclasses.replace(
        default, joints=(default.joints[0], roll, default.joints[2], elbow), gains=gains
    )
    path = folder / "mine.toml"
    path.write_text(robot_file_text(mine, folder=folder))
    return path


def test_the_experiment_runs_the_files_arm_and_gains(robot_path: Path) -> None:
    urdf = load_model()  # the URDF's own arm, for what the file changes
    model, config = demo_arm(DemoSettings(robot=robot_path))
    assert model.actuators[3] == "AK80-9" and urdf.actuators[3] == "AK80-6"
    assert model.max_tau_nm[3] == ACTUATOR_FIGURES["AK80-9"].peak_torque_nm
    assert model.max_dq_rad_s[3] == ACTUATOR_FIGURES["AK80-9"].max_speed_rad_s
    np.testing.assert_array_equal(model.max_tau_nm[:3], urdf.max_tau_nm[:3])
    assert model.max_q_rad[3] == 2.2 and model.min_q_rad[1] == -0.3
    np.testing.assert_array_equal(model.max_q_rad[:3], urdf.max_q_rad[:3])
    # its motors are simulated ideal: the mounting is the real driver's, not the physics'
    assert model.arm.motor_directions == (1,) * 4 and model.arm.zero_offsets_rad == (0.0,) * 4
    assert config.manual_kp_nm_rad == (40.0, 40.0, 20.0, 20.0) and config.hold_kp_nm_rad == 8.0
    # without a file: the URDF's arm with the client's own gains
    base_model, base_config = demo_arm(DemoSettings())
    np.testing.assert_array_equal(base_model.max_tau_nm, urdf.max_tau_nm)
    np.testing.assert_array_equal(base_model.max_q_rad, urdf.max_q_rad)
    defaults = ClientConfig()
    assert base_config.manual_kp_nm_rad == defaults.manual_kp_nm_rad
    assert base_config.hold_kd_nm_s_rad == defaults.hold_kd_nm_s_rad


def test_a_file_the_demo_cannot_use_is_refused_before_anything_starts(tmp_path: Path) -> None:
    with pytest.raises(RobotFileError, match="no such robot configuration file"):
        demo_arm(DemoSettings(robot=tmp_path / "nowhere.toml"))


def test_both_planner_services_and_the_client_get_the_file(robot_path: Path) -> None:
    settings = DemoSettings(robot=robot_path, max_speed_mps=6.0)
    parser = build_parser()
    live = planner_args(settings, ENDPOINT, budget_clock="wall", realtime="auto")
    experiment = planner_args(settings, ENDPOINT, budget_clock="work", realtime="off")
    client = teleop_args(settings, connect=ENDPOINT, listen=ENDPOINT, name="demo-x")
    for args in (live, experiment, client):
        parsed = parser.parse_args(args)
        assert parsed.robot == str(robot_path), args
    assert parser.parse_args(experiment).budget_clock == "work"
    assert parser.parse_args(experiment).realtime == "off"
    assert parser.parse_args(client).max_speed_mps == 6.0
    # a planner factory builds its own planners: no --robot for it (serve planner refuses both)
    factory = dataclasses.replace(settings, planner_factory="demo_planner:DoublePlanner")
    parsed = parser.parse_args(planner_args(factory, ENDPOINT, budget_clock="work", realtime="off"))
    assert parsed.robot is None and parsed.planner_factory == "demo_planner:DoublePlanner"
    assert parsed.budget_clock == "wall"  # the factory's own clock: the option's default
    # the embedded arm: no --robot anywhere
    bare = DemoSettings()
    assert "--robot" not in planner_args(bare, ENDPOINT, budget_clock="work", realtime="off")
    assert "--robot" not in teleop_args(bare, connect=ENDPOINT, listen=ENDPOINT, name="demo-x")
