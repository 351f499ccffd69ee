"""Recorded teleop sessions (``teleop --record DIR``) as the experiment's trials
(``session_trials``, ``evaluate --session``), and the robot file a session keeps
(``DIR/robot.toml``, which ``simulate DIR`` runs)."""

from __future__ import annotations

import dataclasses
import json
import math
import uuid
from pathlib import Path

import numpy as np
import pytest

from throwopt.cli import main
from throwopt.experiment.trials import Trial, session_trials
from throwopt.operator.recording import read_recording, write_recording
from throwopt.operator.retarget import Calibration
from throwopt.operator.synthetic_families import session_recording
from throwopt.robot.robotfile import default_robot_file, read_robot_file, robot_file_text
from throwopt.services.session import SessionRecorder, read_ticks
from throwopt.teleop.source import RecordingSource

pytestmark = pytest.mark.timeout(120)

#: This module's loopback ports.
LISTEN_PORT, CONNECT_PORT = 7921, 7922


@pytest.fixture(scope="module")
def two_throws(tmp_path_factory):
    """A session of two throws, recorded as ``teleop --record`` records the mocap: its frames
    arrive through the recorder's tap of the client's source, polled every 10 ms of a clock."""
    made = session_recording("one_clock", 9000, 0, 2, first_still_s=1.2)
    folder = tmp_path_factory.mktemp("sessions") / "practice"
    recorder = SessionRecorder(folder, argv=["teleop", "--record", str(folder)])
    source = recorder.tap(RecordingSource(made.recording, start_s=50.0))
    duration = float(made.recording.t_s[-1] - made.recording.t_s[0])
    for now in 50.0 + np.arange(0.0, duration + 0.02, 0.01):
        source.poll(float(now))
    summary = recorder.close()
    assert summary["frames"] == len(made.recording)
    return folder, made


def test_each_throw_of_a_session_is_a_trial_with_the_hands_truth(two_throws) -> None:
    folder, made = two_throws
    trials, problems = session_trials([folder])
    assert problems == []
    assert [t.name for t in trials] == ["practice#1", "practice#2"]
    assert {t.kind for t in trials} == {"session"}
    whole = read_recording(folder / "mocap.csv")
    still = Calibration.from_still(whole)
    for trial, truth in zip(trials, made.truths, strict=True):
        t = trial.recording.t_s
        assert t[0] < truth.t_onset_s < truth.t_peak_s < t[-1]
        # the hand's truth is read in the throw's own window: its peak, at the true time
        assert abs(trial.hand.t_peak_s - truth.t_peak_s) < 0.03
        assert trial.hand.peak_speed_mps == pytest.approx(truth.peak_speed_mps, rel=0.1)
        # every throw is retargeted with the session's still start, not its window's start
        assert trial.calibration is not None
        np.testing.assert_allclose(trial.calibration.ua_rotation, still.ua_rotation, atol=1e-12)
    assert trials[1].recording.t_s[0] > made.truths[0].t_peak_s  # the second window is its own


def test_a_session_of_one_throw_is_one_trial_the_whole_recording(tmp_path) -> None:
    one = session_recording("one_clock", 9000, 0, 1).recording
    folder = tmp_path / "single"
    folder.mkdir()
    write_recording(folder / "mocap.csv", one)
    (trial,), problems = session_trials([folder])
    assert problems == [] and trial.name == "single"
    assert len(trial.recording) == len(one)


def _bad_sessions(root: Path) -> dict[str, tuple[Path, str]]:
    """Each kind of unusable session folder and the words its refusal holds."""
    missing = root / "missing"
    empty = root / "empty"
    empty.mkdir()
    corrupt = root / "corrupt"
    corrupt.mkdir()
    (corrupt / "mocap.csv").write_text("t_s,x\n0,1\n")
    still = root / "still"
    still.mkdir()
    windup = session_recording("one_clock", 9000, 0, 1, first_still_s=0.5).recording
    write_recording(still / "mocap.csv", windup.between(windup.t_s[0], windup.t_s[0] + 0.4))
    return {
        "missing": (missing, "not a folder"),
        "empty": (empty, "no mocap.csv"),
        "corrupt": (corrupt, "mocap.csv:1: wrong header"),
        "still": (still, "no throw detected"),
    }


def test_an_unusable_session_is_left_out_and_named_beside_a_good_one(two_throws, tmp_path):
    folder, _ = two_throws
    bad = _bad_sessions(tmp_path)
    trials, problems = session_trials([bad["corrupt"][0], folder, *(p for p, _ in bad.values())])
    assert [t.name for t in trials] == ["practice#1", "practice#2"]
    assert len(problems) == 1 + len(bad)
    for (path, words), problem in zip(bad.values(), problems[1:], strict=True):
        assert str(path) in problem and words in problem, problem


@pytest.mark.parametrize("kind", ["missing", "empty", "corrupt", "still"])
def test_evaluate_on_a_bad_session_alone_is_one_line_and_exit_2(kind, tmp_path, capsys) -> None:
    path, words = _bad_sessions(tmp_path)[kind]
    code = main(["evaluate", "--session", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and str(path) in err[0] and words in err[0], err


def test_evaluate_runs_the_sessions_throws_and_names_the_one_left_out(
    two_throws, tmp_path, monkeypatch, capsys
) -> None:
    """``evaluate --session`` gives the experiment the sessions' throws, only them (no synthetic
    operators or real pitches unless asked for), and keeps what was left out in the JSON. The
    lock-step runs are the experiment's own (tested in test_evaluate): here each trial's run is
    replaced by one that keeps what it was given."""
    import throwopt.experiment.evaluate as evaluate
    from throwopt.experiment.result import TrialResult

    folder, _ = two_throws
    given: list[Trial] = []
    settings: list[dict] = []

    def keep(trial: Trial, **kwargs: object) -> TrialResult:
        given.append(trial)
        settings.append(kwargs)
        nan = math.nan
        return TrialResult(trial, nan, nan, nan, nan, nan, nan, nan, nan, nan,
                           np.full(3, nan), np.full(3, nan))  # fmt: skip

    monkeypatch.setattr(evaluate, "run_trial", keep)
    out = tmp_path / "out.json"
    missing = tmp_path / "nowhere"
    code = main(["evaluate", "--session", str(folder), str(missing), "--json", str(out)])
    captured = capsys.readouterr()
    assert code == 0
    assert [t.name for t in given] == ["practice#1", "practice#2"]
    assert "left out 1 session(s)" in captured.err and str(missing) in captured.err
    payload = json.loads(out.read_text())
    assert [row["kind"] for row in payload["trials"]] == ["session", "session"]
    assert len(payload["skipped"]) == 1 and str(missing) in payload["skipped"][0]
    given.clear()
    assert main(["evaluate", "--session", str(folder), "--trials", "1", "--recorded", "0"]) == 0
    assert [t.name for t in given] == ["syn-00", "practice#1", "practice#2"]
    # --robot: the file's arm (its limits) and gains, its motors simulated ideal
    default = default_robot_file()
    elbow = dataclasses.replace(default.joints[3], max_q_rad=2.2, zero_offset_rad=0.5)
    gains = dataclasses.replace(default.gains, manual_kp_nm_rad=(40.0, 40.0, 20.0, 20.0))
    mine = dataclasses.replace(default, joints=(*default.joints[:3], elbow), gains=gains)
    robot_path = tmp_path / "narrow.toml"
    robot_path.write_text(robot_file_text(mine, folder=tmp_path))
    settings.clear()
    assert main(["evaluate", "--session", str(folder), "--robot", str(robot_path)]) == 0
    model, config = settings[0]["model"], settings[0]["config"]
    assert model.max_q_rad[3] == 2.2 and model.max_q_rad[0] == default.joints[0].max_q_rad
    assert model.arm.zero_offsets_rad == (0.0,) * 4  # the simulated motors are ideal
    assert config.manual_kp_nm_rad == (40.0, 40.0, 20.0, 20.0)


def test_a_trial_runs_with_its_sessions_calibration(two_throws, monkeypatch) -> None:
    import throwopt.experiment.evaluate as evaluate
    from throwopt.robot.model import load_model

    folder, _ = two_throws
    trial = session_trials([folder])[0][1]
    seen: dict[str, object] = {}

    class StopError(Exception):
        pass

    def first_run(recording, **kwargs):
        seen.update(kwargs, recording=recording)
        raise StopError

    monkeypatch.setattr(evaluate, "simulate", first_run)
    with pytest.raises(StopError):
        evaluate.run_trial(
            trial, model=load_model(), solve=lambda *a: None, envelope=lambda *a: 7.0
        )
    assert seen["recording"] is trial.recording and seen["calibration"] is trial.calibration


# ---------------------------------------------------------------- the session's robot file


def _teleop(monkeypatch, argv: list[str]) -> int:
    """``teleop`` in this process for 0.3 s of its loop."""
    from throwopt.cli import build_parser
    from throwopt.services import teleop as teleop_service

    original = teleop_service.TeleopService.run

    def short(self, *, duration_s, stop=None):
        return original(self, duration_s=0.3, stop=stop)

    monkeypatch.setattr(teleop_service.TeleopService, "run", short)
    return teleop_service.run(build_parser().parse_args(argv))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A short manual teleop run recorded with a robot file of its own and a reduced torque
    given over it on the command line."""
    root = tmp_path_factory.mktemp("teleop")
    default = default_robot_file()
    gains = dataclasses.replace(default.gains, manual_kp_nm_rad=(50.0, 45.0, 25.0, 20.0))
    mine = dataclasses.replace(default, gains=gains, torque_scale=0.5)
    robot_path = root / "mine" / "arm.toml"
    robot_path.parent.mkdir()
    robot_path.write_text(robot_file_text(mine, folder=robot_path.parent))
    windup = root / "windup.csv"
    made = session_recording("one_clock", 9000, 0, 1, first_still_s=0.5).recording
    write_recording(windup, made.between(made.t_s[0], made.t_s[0] + 1.5))
    record = root / "session"
    argv = [
        "teleop",
        "--mode",
        "manual",
        "--listen",
        f"tcp/127.0.0.1:{LISTEN_PORT}",
        "--connect",
        f"tcp/127.0.0.1:{CONNECT_PORT}",
        "--name",
        f"h-{uuid.uuid4().hex[:8]}",
        "--duration",
        "5",
        "--source",
        "recording",
        "--recording",
        str(windup),
        "--robot",
        str(robot_path),
        "--torque-scale",
        "0.25",
        "--record",
        str(record),
    ]
    with pytest.MonkeyPatch.context() as monkeypatch:
        assert _teleop(monkeypatch, argv) == 0
    return record, mine


def test_a_recorded_session_keeps_the_robot_in_effect(recorded) -> None:
    record, mine = recorded
    kept = read_robot_file(record / "robot.toml")
    assert kept.joints == mine.joints and kept.gains == mine.gains and kept.can == mine.can
    assert kept.torque_scale == 0.25  # the command line's, over the file's 0.5
    # the session's own copy of the URDF, the one its robot file names
    assert kept.urdf_path == (record / "robot.urdf").resolve()
    assert kept.urdf_path.read_bytes() == mine.urdf_path.read_bytes()
    summary = json.loads((record / "session.json").read_text())
    assert summary["files"]["robot"] == "robot.toml" and summary["files"]["urdf"] == "robot.urdf"
    assert read_ticks(record)


def test_simulate_replays_a_session_on_its_robot_unless_told_otherwise(
    recorded, tmp_path, capsys
) -> None:
    record, _ = recorded
    out = tmp_path / "replay.json"
    assert main(["simulate", str(record), "--mode", "manual", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["robot_file"] == str(record / "robot.toml")
    assert f"robot: {record / 'robot.toml'}" in capsys.readouterr().out
    other = tmp_path / "other.toml"
    other.write_text(robot_file_text(default_robot_file(), folder=tmp_path))
    args = ["simulate", str(record), "--mode", "manual", "--robot", str(other), "--json", str(out)]
    assert main(args) == 0
    assert json.loads(out.read_text())["robot_file"] == str(other)


def test_evaluate_refuses_a_session_without_a_throw(recorded, capsys) -> None:
    record, _ = recorded
    assert main(["evaluate", "--session", str(record)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no throw detected" in err[0], err
