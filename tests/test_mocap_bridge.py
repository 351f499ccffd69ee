"""The mocap bridge: a recording replayed in real time onto Zenoh, read back by the teleop
client's Zenoh source; the bridge as a process."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from service_doubles import ServiceProcess, endpoint, free_port, poll, session

from throwopt.errors import ConfigError
from throwopt.net.transport import mocap_key
from throwopt.net.wire import WireError, decode_arm_frame
from throwopt.net.wire.mocap import MocapOrigin, decode_arm_message, encode_arm_frame
from throwopt.operator.recording import HEADER, ArmFrame, Recording, read_recording, write_recording
from throwopt.services.bridge import MocapBridge, default_source_id
from throwopt.services.mocap import ZenohMocapSource, synthetic_recording
from throwopt.teleop.clock import FakeClock, MonotonicClock

pytestmark = pytest.mark.timeout(90)


def _short_recording() -> Recording:
    frames = [
        ArmFrame(
            t_s=0.5 + k / 120.0,
            shoulder_m=(0.0, 0.0, 0.0),
            elbow_m=(0.01 * k, 0.0, -0.3),
            hand_m=(0.3, math.nan if k == 5 else 0.02 * k, -0.3),
            ua_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
            fa_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        )
        for k in range(36)
    ]
    return Recording.from_frames(frames, source="test")


def test_replay_is_real_time_and_lossless_into_the_zenoh_source():
    port = free_port()
    publisher_session = session(listen=[endpoint(port)])
    subscriber_session = session(connect=[endpoint(port)])
    clock = MonotonicClock()
    try:
        source = ZenohMocapSource(subscriber_session, "alice", clock)
        bridge = MocapBridge(publisher_session, "alice")
        probe = ArmFrame(t_s=0.0)

        def probe_arrives() -> bool:
            bridge.publish(probe)
            return bool(source.poll(clock.now_s()))

        assert poll(probe_arrives, timeout_s=10.0), "the sessions never connected"
        source.poll(clock.now_s())
        recording = _short_recording()
        start = clock.now_s()
        sent = bridge.replay(recording, clock)
        elapsed = clock.now_s() - start
        assert sent == len(recording)
        assert elapsed == pytest.approx(recording.duration_s, abs=0.05)
        received: list = []

        def collect() -> bool:
            # the connection probes (all-NaN frames) may still trickle in: not replayed frames
            received.extend(r for r in source.poll(clock.now_s()) if r.frame.has_elbow)
            return len(received) >= sent

        poll(collect, timeout_s=5.0)
        assert len(received) == sent
        got = np.array([r.frame.elbow_m for r in received])
        np.testing.assert_array_equal(got, recording.elbow_m)
        assert math.isnan(received[5].frame.hand_m[1])
        gaps = np.diff([r.frame.t_s for r in received])
        np.testing.assert_allclose(gaps, np.diff(recording.t_s), atol=1e-9)
        source.close()
        bridge.close()
    finally:
        subscriber_session.close()
        publisher_session.close()


@pytest.mark.slow
def test_bridge_process_publishes_a_recording(tmp_path):
    path = tmp_path / "rec.csv"
    write_recording(path, synthetic_recording(2, 1.0).between(0.0, 1.5))
    port = free_port()
    listener = session(listen=[endpoint(port)])
    frames: list[ArmFrame] = []
    operators: set[str] = set()  # asserted by the test: an assert in the callback cannot fail it
    lock = threading.Lock()

    def on_sample(sample) -> None:
        operator, frame = decode_arm_frame(sample.payload.to_bytes())
        with lock:
            operators.add(operator)
            frames.append(frame)

    subscriber = listener.declare_subscriber(mocap_key("bob"), on_sample)
    try:
        with ServiceProcess(
            [
                "bridge",
                "--recording",
                str(path),
                "--operator",
                "bob",
                "--loop",
                "--duration",
                "30",
                "--connect",
                endpoint(port),
            ]
        ) as bridge:
            bridge.wait_event("ready", 30.0)
            assert poll(lambda: len(frames) > 100, timeout_s=20.0), "no frames from the bridge"
            assert bridge.terminate() == 0
            stopped = bridge.wait_event("stopped", 5.0)
            assert stopped["published"] >= len(frames) > 100
        with lock:
            times = np.array([f.t_s for f in frames])
            assert operators == {"bob"}, operators
        assert np.all(np.diff(times) > 0), "frames out of order"
    finally:
        subscriber.undeclare()
        listener.close()


# --------------------------------------------------------------- bad recordings and stop signals


def _gap_recording(path, times_s=(0.0, 3600.0)) -> None:
    """Frames at ``times_s`` [s]: the bridge waits the gap between them (an hour by default)."""
    frames = [
        ArmFrame(
            t_s=t,
            shoulder_m=(0.0, 0.0, 0.0),
            elbow_m=(0.0, 0.0, -0.3),
            hand_m=(0.3, 0.0, -0.3),
            ua_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
            fa_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        )
        for t in times_s
    ]
    write_recording(path, Recording.from_frames(frames, source="test"))


@pytest.mark.parametrize("n_frames", [0, 1])
def test_bridge_refuses_a_recording_of_fewer_than_two_frames(n_frames, tmp_path, capsys):
    """A one-frame recording crashed the bridge (a NaN time stamp is not JSON); a header-only
    one was refused without naming the file. Both: one line naming it, exit code 2, before
    anything is published, as ``throwopt teleop`` does."""
    from throwopt.cli import main

    path = tmp_path / f"frames{n_frames}.csv"
    if n_frames:
        _gap_recording(path, times_s=(0.0,))
    else:
        path.write_text(",".join(HEADER) + "\n")
    code = main(["bridge", "--recording", str(path), "--connect", endpoint(free_port())])
    out, err = capsys.readouterr()
    assert code == 2, err
    assert f"--recording {path}: {n_frames} frame(s)" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert '"ready"' not in out, "the bridge opened its session for a recording it refuses"


def test_replay_refuses_a_recording_of_one_frame(tmp_path):
    """One frame has no rate: its replay stamped the frame NaN and the encoder raised."""
    path = tmp_path / "one.csv"
    _gap_recording(path, times_s=(0.0,))
    publisher_session = session(listen=[endpoint(free_port())])
    try:
        bridge = MocapBridge(publisher_session, "alice")
        try:
            with pytest.raises(ConfigError, match="at least 2 frames"):
                bridge.replay(read_recording(path), FakeClock())
            assert bridge.published == 0
        finally:
            bridge.close()
    finally:
        publisher_session.close()


class _StoppingClock(FakeClock):
    """A fake clock that sets ``stop`` once its time reaches ``stop_at_s`` [s] (a signal
    arriving while the bridge waits)."""

    def __init__(self, stop: threading.Event, stop_at_s: float) -> None:
        super().__init__()
        self._stop = stop
        self._stop_at_s = stop_at_s

    def sleep_until(self, t_s: float) -> None:
        super().sleep_until(t_s)
        if self.now_s() >= self._stop_at_s:
            self._stop.set()


def test_replay_sees_a_stop_while_it_waits_for_a_distant_frame(tmp_path):
    """The wait for a frame an hour away was one sleep: a stop set during it went unseen until
    the frame was due (and then the frame was published anyway)."""
    path = tmp_path / "gap.csv"
    _gap_recording(path)
    stop = threading.Event()
    clock = _StoppingClock(stop, stop_at_s=10.0)
    publisher_session = session(listen=[endpoint(free_port())])
    try:
        bridge = MocapBridge(publisher_session, "alice")
        try:
            assert bridge.replay(read_recording(path), clock, stop=stop) == 1
            assert clock.now_s() < 10.0 + 0.2, f"stopped at {clock.now_s()} s, not ~10 s"
        finally:
            bridge.close()
    finally:
        publisher_session.close()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.slow
def test_bridge_process_stops_on_a_signal_while_it_waits_for_a_distant_frame(signum, tmp_path):
    """Frames at 0 s and 3600 s: a signal during the hour's wait stops the bridge at once, as a
    normal stop (``stopped`` event, session closed, exit code 0)."""
    path = tmp_path / "long_gap.csv"
    _gap_recording(path)
    port = free_port()
    listener = session(listen=[endpoint(port)])
    frames: list[ArmFrame] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        _operator, frame = decode_arm_frame(sample.payload.to_bytes())
        with lock:
            frames.append(frame)

    subscriber = listener.declare_subscriber(mocap_key("dave"), on_sample)
    try:
        with ServiceProcess(
            ["bridge", "--recording", str(path), "--operator", "dave", "--connect", endpoint(port)]
        ) as bridge:
            bridge.wait_event("ready", 30.0)
            # the frame at 0 s arrived: the bridge is in the hour's wait
            assert poll(lambda: len(frames) >= 1, timeout_s=10.0), "no frame from the bridge"
            assert bridge.process.poll() is None, "the bridge exited before the signal"
            sent_s = time.monotonic()
            bridge.process.send_signal(signum)
            try:
                code = bridge.process.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                pytest.fail(f"the bridge still ran 10 s after signal {signum.name}")
            exit_s = time.monotonic() - sent_s
            stopped = bridge.wait_event("stopped", 5.0)
            err = "".join(bridge.stderr)
        assert code == 0, err
        assert stopped["published"] == 1
        assert "Traceback" not in err, err
        # ~0.2 s on an idle machine; the bound leaves room for a loaded 2-core VM
        assert exit_s < 5.0, f"exited {exit_s:.2f} s after the signal"
    finally:
        subscriber.undeclare()
        listener.close()


@pytest.mark.parametrize("duration", ["-1", "0", "nan", "inf"])
def test_bridge_refuses_a_bad_duration(duration, tmp_path, capsys):
    """``--duration -1`` published nothing and exited 0; ``nan`` was ignored (forever with
    ``--loop``). A bad value is refused by the argument parser: one line, exit code 2."""
    from throwopt.cli import main

    path = tmp_path / "short.csv"
    _gap_recording(path, times_s=(0.0, 0.01))
    argv = ["bridge", "--recording", str(path), "--duration", duration]
    with pytest.raises(SystemExit) as refused:
        main([*argv, "--connect", endpoint(free_port())])
    err = capsys.readouterr().err
    assert refused.value.code == 2, err
    assert "argument --duration" in err and "must be a finite number > 0" in err, err


def test_frames_carry_their_origin_version_2_and_version_1_is_read_without_one():
    frame = _short_recording().frame(3)
    origin = MocapOrigin("host/alice", "abc123", 41)
    payload = encode_arm_frame(frame, operator="alice", origin=origin)
    obj = json.loads(payload)
    assert (obj["version"], obj["source"], obj["session"], obj["seq"]) == (
        2,
        "host/alice",
        "abc123",
        41,
    )
    message = decode_arm_message(payload)
    assert message.origin == origin and message.operator == "alice"
    assert message.frame.t_s == frame.t_s
    old = decode_arm_message(encode_arm_frame(frame, operator="alice"))
    assert json.loads(encode_arm_frame(frame))["version"] == 1 and old.origin is None
    for field, value, words in (
        ("seq", -1, "seq"),
        ("seq", True, "seq"),
        ("seq", 1.5, "seq"),
        ("source", "", "source has 0 characters"),
        ("session", "x" * 129, "session has 129"),
        ("session", None, "session"),
    ):
        broken = dict(obj, **{field: value})
        with pytest.raises(WireError, match=words):
            decode_arm_message(json.dumps(broken).encode())
    with pytest.raises(WireError, match="version 3"):
        decode_arm_message(json.dumps(dict(obj, version=3)).encode())


def test_the_bridge_stamps_its_source_a_session_and_sequence_numbers():
    port = 7753
    publisher_session = session(listen=[endpoint(port)])
    subscriber_session = session(connect=[endpoint(port)])
    messages: list = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            messages.append(decode_arm_message(sample.payload.to_bytes()))

    subscriber = subscriber_session.declare_subscriber(mocap_key("alice"), on_sample)
    try:
        bridge = MocapBridge(publisher_session, "alice")
        again = MocapBridge(publisher_session, "alice")
        probe = ArmFrame(t_s=0.0)
        assert poll(lambda: (bridge.publish(probe), len(messages))[-1], timeout_s=10.0)
        for k in range(5):
            bridge.publish(ArmFrame(t_s=1.0 + k))
        again.publish(ArmFrame(t_s=9.0))
        assert poll(lambda: messages[-1].frame.t_s == 9.0, timeout_s=10.0)
        bridge.close()
        again.close()
    finally:
        subscriber.undeclare()
        subscriber_session.close()
        publisher_session.close()
    with lock:
        ours = [m for m in messages if m.origin.session == bridge.session_id]
    assert bridge.source_id == default_source_id("alice") == again.source_id
    assert bridge.session_id != again.session_id, "a new session at every start"
    seqs = [m.origin.seq for m in ours]
    assert seqs == list(range(bridge.published - len(seqs), bridge.published))
    assert [m.frame.t_s for m in ours[-5:]] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert messages[-1].origin == MocapOrigin(again.source_id, again.session_id, 0)


def test_the_zenoh_source_refuses_old_frames_and_other_operators(caplog):
    port = 7754
    publisher_session = session(listen=[endpoint(port)])
    subscriber_session = session(connect=[endpoint(port)])
    clock = MonotonicClock()
    source = ZenohMocapSource(subscriber_session, "alice", clock)
    publisher = publisher_session.declare_publisher(mocap_key("alice"))
    origin = MocapOrigin("bridge", "s", 0)
    try:
        received: list = []

        def arrived(count: int) -> bool:
            received.extend(source.poll(clock.now_s()))
            return len(received) >= count

        good = encode_arm_frame(ArmFrame(t_s=0.0), operator="alice", origin=origin)
        assert poll(lambda: (publisher.put(good), arrived(1))[-1], timeout_s=10.0)
        received.clear()
        rejected = source.rejected
        for k in range(3):
            publisher.put(encode_arm_frame(ArmFrame(t_s=1.0 + k), operator="alice"))  # v1
            publisher.put(  # names another operator
                encode_arm_frame(ArmFrame(t_s=1.0 + k), operator="mallory", origin=origin)
            )
            publisher.put(b"not json")
        publisher.put(encode_arm_frame(ArmFrame(t_s=5.0), operator="alice", origin=origin))
        # until the t=5 frame itself (copies of the first put may still be on their way)
        assert poll(lambda: arrived(1) and any(r.frame.t_s > 0.0 for r in received), timeout_s=10.0)
    finally:
        publisher.undeclare()
        source.close()
        subscriber_session.close()
        publisher_session.close()
    assert [r.frame.t_s for r in received if r.frame.t_s > 0.0] == [5.0]
    assert received[-1].origin == origin
    assert source.rejected - rejected == 9
    messages = [r.getMessage() for r in caplog.records if "mocap sample rejected" in r.getMessage()]
    assert len(messages) == 3, messages  # once per kind
    assert any("version 1" in m for m in messages) and any("'mallory'" in m for m in messages)
