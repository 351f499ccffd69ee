"""One operator's throws as one recording (``session_recording``, ``throwopt synthesize``), cut
back into one window per throw (``throw_windows``) for ``throwopt simulate``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from throwopt.cli import main
from throwopt.operator.recording import read_recording
from throwopt.operator.synthetic_families import (
    FAMILIES,
    family_set,
    session_recording,
)
from throwopt.sim.segments import throw_windows


@pytest.fixture(scope="module")
def session():
    return session_recording("mixed", 9000, 1, 3)


def test_session_holds_each_throw_in_order_at_its_true_time(session) -> None:
    recording = session.recording
    t = recording.t_s
    assert np.all(np.diff(t) > 0.0)
    assert len(session.truths) == len(session.specs) == 3
    peaks = [truth.t_peak_s for truth in session.truths]
    assert np.all(np.diff(peaks) > 1.0), peaks  # a throw lasts about 3 s
    hand = recording.hand_m
    for truth in session.truths:
        assert t[0] < truth.t_onset_s < truth.t_peak_s < t[-1]
        # the recorded hand is fastest near the true peak (finite differences of the markers)
        near = (t > truth.t_peak_s - 0.4) & (t < truth.t_peak_s + 0.4)
        speed = np.linalg.norm(np.diff(hand[near], axis=0), axis=1) / np.diff(t[near])
        t_mid = 0.5 * (t[near][1:] + t[near][:-1])
        finite = np.isfinite(speed)
        fastest = t_mid[finite][np.argmax(speed[finite])]
        assert abs(fastest - truth.t_peak_s) < 0.03
        assert np.nanmax(speed) == pytest.approx(truth.peak_speed_mps, rel=0.25)


def test_session_operator_is_the_family_sets_operator(session) -> None:
    (person, _), *_ = family_set("mixed", 9000, n_operators=2, n_throws_each=1)[1:]
    assert session.person == person
    again = session_recording("mixed", 9000, 1, 3)
    np.testing.assert_array_equal(again.recording.hand_m, session.recording.hand_m)
    other = session_recording("mixed", 9000, 2, 3)
    assert other.person != session.person


def test_session_refuses_what_it_cannot_make() -> None:
    with pytest.raises(ValueError, match="unknown operator family"):
        session_recording("left_handed", 9000, 0, 2)
    with pytest.raises(ValueError, match="expected >= 0 and >= 1"):
        session_recording(FAMILIES[0], 9000, 0, 0)


def test_windows_cut_one_throw_each(session) -> None:
    windows = throw_windows(session.recording)
    assert len(windows) == len(session.truths)
    for window, truth in zip(windows, session.truths, strict=True):
        assert window.start_s < window.t_rules_s < truth.t_peak_s < window.stop_s
        assert window.t_rules_s - window.start_s >= 0.5  # room to load the ball
    for earlier, later in zip(windows, windows[1:], strict=False):
        assert earlier.stop_s <= later.start_s


def test_one_throw_is_the_whole_recording() -> None:
    one = session_recording("one_clock", 9000, 0, 1).recording
    (window,) = throw_windows(one)
    assert window.start_s == one.t_s[0]
    assert window.stop_s > one.t_s[-1]


def test_synthesize_writes_a_recording_and_its_truth(tmp_path, capsys) -> None:
    out, truth = tmp_path / "op.csv", tmp_path / "truth.json"
    code = main(
        [
            "synthesize",
            "--family",
            "distal_lag",
            "--throws",
            "2",
            "--out",
            str(out),
            "--json",
            str(truth),
        ]
    )
    assert code == 0
    recording = read_recording(out)
    expected = session_recording("distal_lag", 9000, 0, 2)
    np.testing.assert_allclose(recording.t_s, expected.recording.t_s, atol=1e-6)
    payload = json.loads(truth.read_text())
    assert [t["peak_speed_mps"] for t in payload["throws"]] == pytest.approx(
        [t.peak_speed_mps for t in expected.truths]
    )
    assert payload["style"]["distal_lag_s"] > 0.0
    assert "throw 2: peak" in capsys.readouterr().out


def test_synthesize_bad_family_is_one_line(tmp_path, capsys) -> None:
    code = main(["synthesize", "--family", "lefty", "--out", str(tmp_path / "x.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "--family 'lefty'" in err[0]


def test_closed_stdout_ends_without_a_traceback(tmp_path) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "throwopt.cli",
            "synthesize",
            "--throws",
            "1",
            "--out",
            str(tmp_path / "x.csv"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader goes away before the first line (`| head -0`)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 1
    assert "Traceback" not in err, err


def test_simulate_reports_each_throw_of_a_session(tmp_path, capsys) -> None:
    recording, out = tmp_path / "two.csv", tmp_path / "two.json"
    assert (
        main(
            [
                "synthesize",
                "--family",
                "one_clock",
                "--throws",
                "2",
                "--still-s",
                "0.5",
                "--out",
                str(recording),
            ]
        )
        == 0
    )
    truths = session_recording("one_clock", 9000, 0, 2, first_still_s=0.5).truths
    capsys.readouterr()
    assert main(["simulate", str(recording), "--mode", "manual", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "throw 2 of 2" in text and "2 throws: 2 detected, 0 planned" in text
    payload = json.loads(out.read_text())
    assert payload["summary"] == {"throws": 2, "detected": 2, "planned": 0, "assisted": 0}
    for throw, truth in zip(payload["throws"], truths, strict=True):
        start, stop = throw["window_s"]
        assert start < truth.t_peak_s < stop
        assert throw["counters"]["throws_detected"] == 1
        assert throw["measured"] is not None  # the manual arm threw each ball
