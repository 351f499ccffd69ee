"""``throwopt robot check`` (``throwopt.motors.bringup``) against simulated AK80s on a python-can
virtual bus: a good arm, a missing motor, a motor on the wrong id, a motor reporting an error
code; and never a torque enabled."""

from __future__ import annotations

import json

import numpy as np
import pytest

from throwopt.cli import main
from throwopt.robot.model import load_model
from throwopt.sim.physics import ArmSimulator


@pytest.fixture(scope="module")
def model():
    return load_model()


def _arm(simulated_motor_bus, model, can_ids, models=None):
    q0 = np.clip(np.zeros(model.nv), model.min_q_rad, model.max_q_rad)
    rig = simulated_motor_bus(
        ArmSimulator(model, q0, with_ball=False),
        name="robot-check",
        can_ids=can_ids,
        models=models or [a or "AK80-9" for a in model.actuators],
    )
    rig.motors.start()
    return rig


def _check(channel: str, tmp_path, capsys) -> tuple[int, dict, str]:
    out = tmp_path / "check.json"
    code = main(
        ["robot", "check", "--can-channel", channel, "--timeout-ms", "100", "--json", str(out)]
    )
    return code, json.loads(out.read_text()), capsys.readouterr().out


def test_a_good_arm_passes_and_no_motor_enters_motor_mode(
    simulated_motor_bus, model, tmp_path, capsys
) -> None:
    rig = _arm(simulated_motor_bus, model, model.arm.can_ids)
    code, report, text = _check(rig.channel, tmp_path, capsys)
    assert code == 0 and report["ok"], text
    assert [j["can_id"] for j in report["joints"]] == list(model.arm.can_ids)
    assert all(j["error_code"] == 0 and j["problems"] == [] for j in report["joints"])
    assert "all motors agree" in text and text.count(" ok") == model.nv
    for can_id in model.arm.can_ids:
        assert not rig.motors.is_in_motor_mode(can_id)
    assert rig.motors.stats.commands_applied == 0


def test_a_missing_motor_fails_the_check(simulated_motor_bus, model, tmp_path, capsys) -> None:
    rig = _arm(
        simulated_motor_bus,
        model,
        model.arm.can_ids[:3],
        [a or "AK80-9" for a in model.actuators[:3]],
    )
    code, report, text = _check(rig.channel, tmp_path, capsys)
    assert code == 1 and not report["ok"]
    last = report["joints"][3]
    assert last["position_rad"] is None and "missing" in last["problems"][0]
    assert all(j["ok"] for j in report["joints"][:3])
    assert "check FAILED" in text


def test_a_motor_on_the_wrong_id_is_named(simulated_motor_bus, model, tmp_path, capsys) -> None:
    ids = (*model.arm.can_ids[:3], 6)
    rig = _arm(simulated_motor_bus, model, ids)
    code, report, text = _check(rig.channel, tmp_path, capsys)
    assert code == 1
    assert report["unexpected_ids"] == [6]
    assert "missing" in report["joints"][3]["problems"][0]
    assert "unexpected id(s) answering: 6" in text


def test_a_motor_error_code_fails_the_check(simulated_motor_bus, model, tmp_path, capsys) -> None:
    rig = _arm(simulated_motor_bus, model, model.arm.can_ids)
    rig.motors.set_error(model.arm.can_ids[1], 1)
    code, report, _ = _check(rig.channel, tmp_path, capsys)
    assert code == 1
    faulted = report["joints"][1]
    assert faulted["error_code"] == 1 and faulted["problems"][0].startswith("error code 1 (")
    assert [j["ok"] for j in report["joints"]] == [True, False, True, True]


def test_the_built_in_simulated_arm_passes(capsys) -> None:
    assert main(["robot", "check"]) == 0
    assert "talking to a simulated arm" in capsys.readouterr().out


def test_a_bus_that_does_not_open_is_one_line(capsys) -> None:
    code = main(["robot", "check", "--can-interface", "no-such-interface", "--can-channel", "x"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "cannot open the CAN bus" in err[0]


@pytest.mark.parametrize(("option", "value"), [("--scan-ids", "0-3"), ("--timeout-ms", "0")])
def test_bad_options_are_refused(option: str, value: str, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["robot", "check", option, value])
    assert exit_info.value.code == 2
    assert option in capsys.readouterr().err


def test_a_socketcan_channel_that_is_not_there_is_one_line_with_a_hint(capsys) -> None:
    code = main(["robot", "check", "--can-interface", "socketcan", "--can-channel", "can9"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "cannot open the CAN bus" in err[0]
    assert "`sudo ip link set can9 up type can bitrate 1000000`" in err[0]
    assert "docs/real-arm.md" in err[0]


def test_the_files_bus_and_bitrate_reach_the_adapter(tmp_path, monkeypatch, capsys) -> None:
    import can

    from throwopt.robot.robotfile import DEFAULT_ROBOT_FILE

    text = DEFAULT_ROBOT_FILE.read_text().replace(
        '"agile_arm.urdf"', repr(str(DEFAULT_ROBOT_FILE.parent / "agile_arm.urdf"))
    )
    text = text.replace('interface = "virtual"', 'interface = "pcan"')
    text = text.replace('channel = ""', 'channel = "PCAN_USBBUS1"')
    path = tmp_path / "pcan.toml"
    path.write_text(text.replace("bitrate = 1000000", "bitrate = 500000"))
    opened: list[dict] = []

    def no_adapter(**options):
        opened.append(options)
        raise can.CanInterfaceNotImplementedError("no PCAN driver here")

    monkeypatch.setattr(can, "Bus", no_adapter)
    assert main(["robot", "check", "--robot", str(path)]) == 2
    assert opened == [{"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 500000}]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--can-interface pcan, --can-channel PCAN_USBBUS1" in err[0]
    # a flag on the command line wins over the file
    assert main(["robot", "check", "--robot", str(path), "--can-channel", "PCAN_USBBUS2"]) == 2
    assert opened[-1]["channel"] == "PCAN_USBBUS2"
