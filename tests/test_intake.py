"""The mocap intake on its own: the one source it follows, time order, stream restarts and the
loss watch, fed with frame times, origins and tick times (no client, no clock)."""

from __future__ import annotations

import math

import pytest

from throwopt.errors import ConfigError
from throwopt.net.wire.mocap import MocapOrigin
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


# ---------------------------------------------------------------- one mocap source
def _from(
    source: str, t_s: float, seq: int, *, session: str = "s1", arrival_s: float | None = None
) -> ReceivedFrame:
    origin = MocapOrigin(source, session, seq)
    return ReceivedFrame(ArmFrame(t_s), t_s if arrival_s is None else arrival_s, origin)


def test_the_intake_locks_onto_the_first_source_and_drops_a_second_one(caplog) -> None:
    intake, counters = _intake()
    frames = []
    for k in range(10):
        t = 0.01 * k
        frames.append(intake.admit(_from("bridge", t, k)))
        frames.append(intake.admit(_from("stranger", t + 0.005, k)))  # in time, between
    assert [a.is_used for a in frames] == [True, False] * 10
    assert (counters.frames, counters.frames_foreign, counters.frames_dropped) == (10, 10, 0)
    warnings = [r for r in caplog.records if "a second mocap publisher" in r.getMessage()]
    assert len(warnings) == 1 and "'stranger'" in warnings[0].getMessage()
    assert intake.lock.locked == MocapOrigin("bridge", "s1", 9)


def test_a_frame_stamped_ahead_in_time_is_refused_and_the_stream_goes_on() -> None:
    """1000 s ahead with the locked source's own ids and the next sequence number: dropped, and
    the genuine frames after it are measured against the last good one, not against it."""
    intake, counters = _intake()
    assert intake.admit(_from("bridge", 10.0, 0)).is_used
    assert not intake.admit(_from("bridge", 1010.0, 1, arrival_s=10.004)).is_used
    used = [intake.admit(_from("bridge", 10.0 + 0.004 * k, k)).is_used for k in range(1, 6)]
    assert used == [True] * 5
    assert (counters.frames, counters.frames_ahead) == (6, 1)
    # arrival jitter within mocap_max_time_lead_s is not a jump: a frame delayed by 200 ms, the
    # next on time; a frame 0.3 s ahead of its arrival is
    late, on_time = _from("bridge", 10.024, 6, arrival_s=10.224), _from("bridge", 10.028, 7)
    assert intake.admit(late).is_used and intake.admit(on_time).is_used
    assert not intake.admit(_from("bridge", 10.332, 8, arrival_s=10.032)).is_used
    assert counters.frames_ahead == 2


def test_a_repeated_sequence_number_is_dropped() -> None:
    intake, counters = _intake()
    intake.admit(_from("bridge", 0.0, 0))
    intake.admit(_from("bridge", 0.01, 1))
    assert not intake.admit(_from("bridge", 0.02, 1)).is_used  # a replayed number
    assert not intake.admit(_from("bridge", 0.03, 0)).is_used
    assert counters.frames_dropped == 2 and counters.frames == 2


def test_only_the_locked_source_announcing_a_new_session_restarts_the_stream(caplog) -> None:
    """Frames before the last one used, any number of them in a row, restart nothing (the rule
    for a local source); the bridge's new session does, from whichever of its frames comes
    first (its first one may be lost)."""
    intake, counters = _intake(stream_restart_frames=3)
    intake.admit(_from("bridge", 50.0, 0))
    old = [intake.admit(_from("bridge", 1.0 + 0.01 * k, k + 1)) for k in range(10)]
    assert not any(a.is_used for a in old) and counters.stream_restarts == 0
    strangers = [intake.admit(_from("x", 0.01 * k, 0, session=f"n{k}")) for k in range(5)]
    assert not any(a.is_used for a in strangers) and counters.stream_restarts == 0
    restart = intake.admit(_from("bridge", 2.0, 7, session="s3"))  # its frames 0-6 were lost
    assert restart.is_used and restart.is_restart and counters.stream_restarts == 1
    assert any("restarted: session 's1' -> 's3'" in r.getMessage() for r in caplog.records)
    assert intake.admit(_from("bridge", 2.01, 8, session="s3")).is_used
    # the old session again, even from its first frame: not the stream the client follows
    assert not intake.admit(_from("bridge", 2.02, 0, session="s1")).is_used


def test_another_source_takes_over_only_after_the_configured_silence() -> None:
    intake, counters = _intake(mocap_source_takeover_s=0.5)
    intake.admit(_from("bridge", 0.0, 0))
    assert not intake.admit(_from("other", 0.4, 0, arrival_s=0.4)).is_used
    taken = intake.admit(_from("other", 0.6, 1, arrival_s=0.6))
    assert taken.is_used and taken.is_restart and counters.stream_restarts == 1
    assert not intake.admit(_from("bridge", 0.61, 1, arrival_s=0.61)).is_used
    # by default never
    intake, _ = _intake()
    intake.admit(_from("bridge", 0.0, 0))
    assert not intake.admit(_from("other", 100.0, 0, arrival_s=100.0)).is_used


def test_a_configured_source_is_the_only_one_locked_onto() -> None:
    intake, counters = _intake(mocap_source="bridge")
    assert not intake.admit(_from("stranger", 0.0, 0)).is_used
    assert intake.admit(_from("bridge", 0.01, 0)).is_used
    assert counters.frames_foreign == 1 and counters.frames == 1


def test_local_frames_without_an_origin_keep_the_time_order_rules() -> None:
    intake, counters = _intake()
    assert intake.admit(_frame(0.0)).is_used and intake.lock.locked is None
    assert counters.frames_foreign == 0


def test_the_lock_settings_are_checked() -> None:
    for bad in (
        {"mocap_max_time_lead_s": 0.0},
        {"mocap_max_time_lead_s": math.inf},
        {"mocap_source_takeover_s": -1.0},
        {"mocap_source": ""},
    ):
        with pytest.raises(ConfigError):
            ClientConfig(**bad)
