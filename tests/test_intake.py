"""The mocap intake on its own: time order, stream restarts and the loss watch, fed with frame
times and tick times (no client, no clock)."""

from __future__ import annotations

import math

import pytest

from throwopt.operator.recording import ArmFrame
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.counters import ClientCounters
from throwopt.teleop.intake import MocapIntake, MocapLost, MocapRestored
from throwopt.teleop.source import ReceivedFrame


def _intake(**config) -> tuple[MocapIntake, ClientCounters]:
    counters = ClientCounters()
    return MocapIntake(ClientConfig(**config), counters), counters


def _frame(t_s: float, arrival_s: float | None = None) -> ReceivedFrame:
    return ReceivedFrame(ArmFrame(t_s), t_s if arrival_s is None else arrival_s)


def test_frames_not_after_the_last_one_used_are_dropped_and_counted() -> None:
    intake, counters = _intake()
    used = [intake.admit(_frame(t)).is_used for t in (0.0, 0.01, 0.01, 0.005, math.nan, 0.02)]
    assert used == [True, True, False, False, False, True]
    assert (counters.frames, counters.frames_dropped, counters.stream_restarts) == (3, 3, 0)
    assert intake.latest_arrival_s == 0.02


def test_enough_frames_in_a_row_before_the_last_one_restart_the_stream() -> None:
    intake, counters = _intake(stream_restart_frames=3)
    intake.admit(_frame(5.0))
    admissions = [intake.admit(_frame(t)) for t in (0.0, 0.01, 0.02, 0.03)]
    assert [a.is_used for a in admissions] == [False, False, True, True]
    assert [a.is_restart for a in admissions] == [False, False, True, False]
    assert not any(a.has_gap for a in admissions), "no loss: nothing to judge"
    assert (counters.frames_dropped, counters.stream_restarts) == (2, 1)


def test_the_stream_is_lost_after_the_timeout_and_counted_once() -> None:
    intake, counters = _intake(mocap_timeout_s=0.1)
    assert intake.watch(0.0) is None, "the first tick starts the count"
    assert intake.watch(0.1) is None, "at the timeout, not after it"
    lost = intake.watch(0.11, is_stream_over=True)
    assert isinstance(lost, MocapLost) and lost.last_arrival_s is None and lost.is_stream_over
    assert intake.is_lost and intake.watch(0.5) is None and counters.mocap_losses == 1


@pytest.mark.parametrize(
    ("first_back_s", "has_gap", "is_kept"),
    [(0.25, False, True), (0.5, True, False), (0.0, True, False)],
    ids=["only-late", "frames-missing", "restarted"],
)
def test_frames_back_after_a_loss_are_judged_by_frame_time(
    first_back_s: float, has_gap: bool, is_kept: bool
) -> None:
    intake, _ = _intake(mocap_timeout_s=0.1, stream_restart_frames=1)
    intake.admit(_frame(0.2, arrival_s=0.2))
    intake.watch(0.2)
    assert isinstance(intake.watch(0.35), MocapLost)
    admission = intake.admit(_frame(first_back_s, arrival_s=0.4))
    assert admission.is_used and admission.has_gap is has_gap
    restored = intake.watch(0.4)
    assert isinstance(restored, MocapRestored) and not intake.is_lost
    assert restored.is_throw_kept is is_kept
    assert restored.frame_gap_s == pytest.approx(first_back_s - 0.2, abs=1e-12)
    assert restored.lost_for_s == pytest.approx(0.05, abs=1e-12)


def test_without_a_timeout_the_stream_is_never_lost() -> None:
    intake, counters = _intake(mocap_timeout_s=None)
    assert all(intake.watch(t) is None for t in (0.0, 1.0, 100.0))
    assert not intake.is_lost and counters.mocap_losses == 0
