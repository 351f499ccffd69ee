"""Recording format: round trip, occlusions, uneven time, and corrupt files naming the line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from throwopt.errors import RecordingError
from throwopt.operator.recording import HEADER, ArmFrame, Recording, read_recording, write_recording

ROW = "0.0,0,0,0,0.01,0.02,-0.3,0.1,0.0,-0.5,1,0,0,0,1,0,0,0"


def _write(tmp_path: Path, lines: list[str]) -> Path:
    path = tmp_path / "rec.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _random_recording(rng: np.random.Generator, n: int = 50) -> Recording:
    t = np.cumsum(rng.uniform(0.002, 0.01, n))
    quats = rng.normal(size=(n, 4))
    quats /= np.linalg.norm(quats, axis=1)[:, None]
    hand = rng.normal(size=(n, 3))
    hand[5] = np.nan
    return Recording(t, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), hand, quats, quats)


def test_round_trip_keeps_values_and_occlusions(tmp_path: Path) -> None:
    original = _random_recording(np.random.default_rng(1))
    path = tmp_path / "out.csv"
    write_recording(path, original)
    back = read_recording(path)
    assert len(back) == len(original)
    np.testing.assert_allclose(back.t_s, original.t_s, atol=1e-6)
    np.testing.assert_allclose(back.hand_m, original.hand_m, atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(back.ua_quat_wxyz, original.ua_quat_wxyz, atol=1e-7)
    assert np.isnan(back.hand_m[5]).all() and not back.frame(5).has_hand


def test_empty_and_nan_fields_are_occlusions_and_uneven_time_is_fine(tmp_path: Path) -> None:
    partial = "0.013,0,0,0,,,,0.1,nan,-0.5,NaN,0,0,0,1,0,0,0"
    path = _write(tmp_path, [",".join(HEADER), ROW, partial, ROW.replace("0.0,", "0.05,", 1)])
    rec = read_recording(path)
    frame = rec.frame(1)
    assert not frame.has_elbow and not frame.has_hand and not frame.has_orientations
    assert all(math.isnan(v) for v in frame.hand_m)  # one missing component hides the marker
    assert rec.frame(0).has_hand and rec.frame(2).has_hand
    assert list(rec.frames())[2].t_s == pytest.approx(0.05)


@pytest.mark.parametrize(
    ("lines", "line", "words"),
    [
        (["t,x,y"], 1, "wrong header"),
        ([",".join(HEADER), ROW, ROW.replace("0.01", "abc")], 3, "not a number"),
        ([",".join(HEADER), ROW, ROW + ",1"], 3, "19 fields"),
        ([",".join(HEADER), ROW.replace("0.0,", "0.5,", 1), ROW], 3, "goes backwards"),
        ([",".join(HEADER), ROW, ROW], 3, "repeats"),
        ([",".join(HEADER), ROW.replace("0.0,", ",", 1)], 2, "time field"),
        ([",".join(HEADER), ROW.replace("0.01", "inf")], 2, "infinite"),
        # Python's float() reads "1_0" as 10
        (
            [",".join(HEADER), ROW, ROW.replace("0.0,", "0.05,", 1).replace("0.02", "0_02")],
            3,
            "not a number",
        ),
        # millimetres, or a tracker's own origin
        ([",".join(HEADER), ROW.replace("-0.5", "-500.0")], 2, "in metres"),
    ],
)
def test_corrupt_files_name_the_line(
    tmp_path: Path, lines: list[str], line: int, words: str
) -> None:
    path = _write(tmp_path, lines)
    with pytest.raises(RecordingError, match=words) as info:
        read_recording(path)
    assert info.value.line == line
    assert f":{line}" in str(info.value)


def test_missing_file_is_a_recording_error(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="cannot read"):
        read_recording(tmp_path / "nope.csv")


def test_frames_from_frames_and_between() -> None:
    frames = [ArmFrame(0.1 * i, hand_m=(i, 0, 0)) for i in range(5)]
    rec = Recording.from_frames(frames)
    assert rec.frame(-1).hand_m == (4.0, 0.0, 0.0)
    assert len(rec.between(0.1, 0.35)) == 3
    assert rec.rate_hz == pytest.approx(10.0)
    with pytest.raises(RecordingError, match="does not come after"):
        Recording.from_frames([ArmFrame(1.0), ArmFrame(1.0)])
    assert rec.t_s.flags.writeable is False
