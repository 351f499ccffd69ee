"""CAN logs (``throwopt.motors.canlog``, ``teleop --can-log``, ``throwopt replay-can``): the
frames of the simulated arm's virtual bus written with python-can's writers, read back by
python-can's own readers and decoded to the commands that were sent, to 1 LSB of the codec."""

from __future__ import annotations

import json
import subprocess
import sys

import can
import numpy as np
import pytest

from throwopt.cli import main
from throwopt.motors.ak80 import parameter_table
from throwopt.motors.canlog import read_can_log
from throwopt.motors.command import MotorCommand
from throwopt.robot.model import load_model
from throwopt.services.arm import ArmConnection
from throwopt.teleop.clock import FakeClock


@pytest.fixture(scope="module")
def model():
    return load_model()


def _models(model) -> dict[int, str]:
    return {
        int(i): (a or "AK80-9") for i, a in zip(model.arm.can_ids, model.actuators, strict=True)
    }


def _session(model, path, n_ticks: int = 40):
    """The simulated arm in motor mode, ``n_ticks`` seeded commands through a logged bus;
    the commands sent and the replies the driver returned."""
    rng = np.random.default_rng(7)
    clock = FakeClock(0.0)
    arm = ArmConnection(model, clock, interface="virtual", channel=None, can_log=str(path))
    sent: list[list[MotorCommand]] = []
    replies = []
    try:
        arm.enter_motor_mode()
        for _ in range(n_ticks):
            clock.advance(0.01)
            commands = [
                MotorCommand(
                    float(rng.uniform(-0.5, 0.5)),
                    float(rng.uniform(-2.0, 2.0)),
                    float(rng.uniform(0.0, 80.0)),
                    float(rng.uniform(0.0, 3.0)),
                    float(rng.uniform(-5.0, 5.0)),
                )
                for _ in range(4)
            ]
            arm.motors.send_commands(commands)
            replies.append(arm.motors.collect_replies(timeout_s=0.05))
            sent.append(commands)
        arm.safe_stop()
    finally:
        arm.close()
    return sent, replies


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_the_log_decodes_to_the_commands_sent_within_one_lsb(model, tmp_path, suffix) -> None:
    path = tmp_path / f"arm{suffix}"
    sent, replies = _session(model, path)
    records = read_can_log(path, _models(model))
    ids = [int(i) for i in model.arm.can_ids]
    for j, can_id in enumerate(ids):
        table = parameter_table(_models(model)[can_id])
        lsb = {
            "p_rad": 2 * table.max_p_rad / 65535,
            "v_rad_s": 2 * table.max_v_rad_s / 4095,
            "kp": table.max_kp / 4095,
            "kd": table.max_kd / 4095,
            "tau_ff_nm": 2 * table.max_t_nm / 4095,
        }
        logged = [r for r in records if r.kind == "command" and r.motor_id == can_id]
        assert len(logged) == len(sent)
        for record, tick in zip(logged, sent, strict=True):
            command = tick[j]
            for name, step in lsb.items():
                assert abs(record.values[name] - getattr(command, name)) <= step, (name, record)
        specials = [
            r.values["frame"] for r in records if r.kind == "special" and r.motor_id == can_id
        ]
        assert specials == ["enter_motor_mode", "exit_motor_mode"]
        # the replies the driver handed on, decoded again from the log (the same bytes)
        got = [r for r in records if r.kind == "reply" and r.motor_id == can_id]
        driver_saw = [tick[j] for tick in replies]
        assert len(got) >= len(driver_saw)
        positions = [r.values["position_rad"] for r in got]
        for reply in driver_saw:
            assert reply.position_rad in positions
    assert {r.direction for r in records} == {"tx", "rx"}


def test_python_can_reads_and_converts_the_log(model, tmp_path) -> None:
    path = tmp_path / "arm.blf"
    sent, _ = _session(model, path, n_ticks=5)
    with can.LogReader(str(path)) as reader:
        frames = list(reader)
    tx = [f for f in frames if not f.is_rx]
    assert len(tx) == 4 * (len(sent) + 2)  # commands, enter and exit motor mode
    converted = tmp_path / "arm.asc"
    subprocess.run(
        [sys.executable, "-m", "can.logconvert", str(path), str(converted)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    text = converted.read_text()
    assert text.count(" Tx ") == len(tx) and " Rx " in text


def test_replay_can_prints_the_table_and_writes_every_frame(model, tmp_path, capsys) -> None:
    path = tmp_path / "arm.blf"
    sent, _ = _session(model, path, n_ticks=6)
    out = tmp_path / "decoded.json"
    assert main(["replay-can", str(path), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "commands" in text and "replies" in text
    payload = json.loads(out.read_text())
    for can_id in model.arm.can_ids:
        row = payload["motors"][str(can_id)]
        assert row["commands"] == len(sent) and row["special"] == 2 and row["errors"] == 0
    assert (
        len(payload["records"])
        == sum(
            r["commands"] + r["special"] + r["replies"] + r["undecoded"]
            for r in payload["motors"].values()
        )
        + payload["other_frames"]
    )


def test_replay_can_refuses_what_is_not_a_log(tmp_path, capsys) -> None:
    assert main(["replay-can", str(tmp_path / "missing.blf")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such CAN log" in err[0]
    bad = tmp_path / "bad.blf"
    bad.write_bytes(b"not a log at all")
    assert main(["replay-can", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.blf" in err[0]


def test_a_log_that_cannot_be_written_is_said_before_the_run(tmp_path, capsys) -> None:
    assert main(["teleop", "--can-log", str(tmp_path), "--duration", "1"]) == 2
    assert "--can-log" in capsys.readouterr().err


def test_a_channel_name_ending_in_digits_is_logged(model, tmp_path) -> None:
    """python-can's BLF writer reads a channel name's digits as its number (this one overflows
    the field): the log is written on the writer's own channel."""
    path = tmp_path / "digits.blf"
    clock = FakeClock(0.0)
    arm = ArmConnection(
        model, clock, interface="virtual", channel="throwopt-canlog-99999999", can_log=str(path)
    )
    try:
        arm.enter_motor_mode()
        arm.safe_stop()
    finally:
        arm.close()
    records = read_can_log(path, _models(model))
    assert [r.values["frame"] for r in records if r.kind == "special"].count("exit_motor_mode") == 4
