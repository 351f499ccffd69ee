"""The mocap bridge: a recording replayed in real time onto Zenoh, read back by the teleop
client's Zenoh source; the bridge as a process."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from service_doubles import ServiceProcess, endpoint, free_port, poll, session

from services.mocap_bridge import MocapBridge
from services.teleop_service import ZenohMocapSource, synthetic_recording
from throwopt.clock import MonotonicClock
from throwopt.recording import ArmFrame, Recording, write_recording
from throwopt.transport import mocap_key
from throwopt.wire import decode_arm_frame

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


def test_bridge_process_publishes_a_recording(tmp_path):
    path = tmp_path / "rec.csv"
    write_recording(path, synthetic_recording(2, 1.0).between(0.0, 1.5))
    port = free_port()
    listener = session(listen=[endpoint(port)])
    frames: list[ArmFrame] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        operator, frame = decode_arm_frame(sample.payload.to_bytes())
        assert operator == "bob"
        with lock:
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
        assert np.all(np.diff(times) > 0), "frames out of order"
    finally:
        subscriber.undeclare()
        listener.close()
