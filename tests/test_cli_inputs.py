"""Bad command-line input gets one line saying what is wrong and exit code 2, never a traceback:
every command's options, files and output paths."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from throwopt.cli import main
from throwopt.operator.recording import Recording, write_recording

PLAN = ["plan", "--azimuth-deg", "0", "--elevation-deg", "20", "--speed-mps", "5"]


def _batch(tmp_path: Path, name: str, content: bytes) -> str:
    path = tmp_path / name
    path.write_bytes(content)
    return str(path)


def _zero_quaternion_recording(tmp_path: Path) -> str:
    n = 240
    t = np.arange(n) / 240.0
    zeros = np.zeros((n, 3))
    quats = np.zeros((n, 4))  # a tracker that lost its rigid bodies
    path = tmp_path / "zero_quaternions.csv"
    hand = zeros + np.array([0.0, 0.0, -0.57])
    write_recording(path, Recording(t, zeros, zeros, hand, quats, quats))
    return str(path)


def _long_recording(tmp_path: Path) -> str:
    t = np.array([0.0, 1e6])  # a time stamp from another clock: 11 days of simulation
    zeros = np.zeros((2, 3))
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    path = tmp_path / "long.csv"
    write_recording(path, Recording(t, zeros, zeros, zeros, quats, quats))
    return str(path)


CASES = {
    "timeout 0 (read as no deadline)": (lambda d: [*PLAN, "--timeout-ms", "0"], "--timeout-ms"),
    "timeout nan": (lambda d: [*PLAN, "--timeout-ms", "nan"], "--timeout-ms"),
    "timeout 1e308 (hung over zenoh)": (
        lambda d: [*PLAN, "--via", "zenoh", "--timeout-ms", "1e308"],
        "--timeout-ms",
    ),
    "empty start (read as the ready pose)": (lambda d: [*PLAN, "--start-q", ""], "--start-q"),
    "json to a folder": (lambda d: [*PLAN, "--json", str(d)], "is a folder"),
    "batch with an integer of 400 digits": (
        lambda d: [
            "plan",
            "--batch",
            _batch(
                d,
                "big.json",
                b'[{"azimuth_deg": 1' + b"0" * 400 + b', "elevation_deg": 0, "speed_mps": 3}]',
            ),
        ],
        "too large for a float",
    ),
    "batch not UTF-8": (
        lambda d: ["plan", "--batch", _batch(d, "bin.json", b"\xff\xfe[")],
        "UTF-8",
    ),
    "batch nested deeply": (
        lambda d: ["plan", "--batch", _batch(d, "deep.json", b"[" * 100_000 + b"]" * 100_000)],
        "--batch",
    ),
    "negative seed": (
        lambda d: ["simulate", "--synthetic", "-1", "--mode", "manual"],
        "--synthetic",
    ),
    "no plans to bench": (lambda d: ["bench", "plan", "--n", "0"], "--n"),
    "bench timeout nan (a traceback)": (
        lambda d: ["bench", "plan", "--via", "zenoh", "--n", "2", "--timeout-ms", "nan"],
        "--timeout-ms",
    ),
    "bench timeout -1 (a traceback)": (
        lambda d: ["bench", "plan", "--via", "zenoh", "--n", "2", "--timeout-ms", "-1"],
        "--timeout-ms",
    ),
    "a long-request threshold of 0": (
        lambda d: ["serve", "planner", "--long-request-ms", "0"],
        "--long-request-ms",
    ),
    "a budget clock for a planner of one's own": (
        lambda d: [
            "serve",
            "planner",
            "--budget-clock",
            "work",
            "--planner-factory",
            "service_doubles:FakePlanner",
        ],
        "--budget-clock",
    ),
    "recorded -1 (dropped the last one)": (
        lambda d: ["evaluate", "--recorded", "-1"],
        "--recorded",
    ),
    "a recording of 1e6 s (simulate hung)": (
        lambda d: ["simulate", _long_recording(d), "--mode", "manual"],
        "at most 600 s",
    ),
    "max speed 0 (read as none)": (
        lambda d: ["simulate", "--synthetic", "3", "--mode", "manual", "--max-speed-mps", "0"],
        "--max-speed-mps",
    ),
    "zero quaternions to learn the forward axis from": (
        lambda d: ["detect", _zero_quaternion_recording(d), "--learn-forward"],
        "no upper-arm orientation",
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_one_line_and_exit_code_2(name, tmp_path, capsys) -> None:
    make_argv, words = CASES[name]
    try:
        code = main(make_argv(tmp_path))
    except SystemExit as exc:  # argparse's own refusal
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert words in err, err
    assert "Traceback" not in err


def test_the_json_output_is_checked_before_the_work(tmp_path, capsys) -> None:
    """A --json that cannot be written is said before planning, so no result is lost."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = main([*PLAN, "--json", str(blocker / "out.json")])
    out, err = capsys.readouterr()
    assert code == 2 and "cannot make its folder" in err
    assert "ok in" not in out  # nothing was planned
    good = tmp_path / "new" / "out.json"
    assert main([*PLAN, "--json", str(good)]) == 0
    assert json.loads(good.read_text())["status"] == "ok"


def test_an_existing_writable_file_in_a_folder_one_cannot_add_to_is_fine(
    monkeypatch, tmp_path
) -> None:
    """``--json /dev/null`` as a user: /dev is not writable, /dev/null is (the check refused
    it). Permissions as a user sees them (root may write anywhere)."""
    import os

    from throwopt import jsonio
    from throwopt.errors import ThrowoptError

    locked = tmp_path / "locked"
    locked.mkdir()
    (locked / "existing.json").write_text("{}")

    def access(path, mode) -> bool:
        return os.path.realpath(path) != str(locked)  # the folder only is read-only

    monkeypatch.setattr(jsonio.os, "access", access)
    jsonio.check_output_path(locked / "existing.json")
    with pytest.raises(ThrowoptError, match="cannot make a file in"):
        jsonio.check_output_path(locked / "new.json")
    jsonio.check_output_path("-")
    jsonio.check_output_path(None)
