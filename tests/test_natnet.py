"""The NatNet source through the real natnet 0.3.0 client against a fake Motive server.

The server side is :mod:`natnet_fake_server` (a test double: Motive cannot run here), speaking
NatNet 4.0 over UDP on 127.0.0.1. Everything else runs for real: natnet's sockets, threads and
parsers, :class:`throwopt.services.natnet.NatNetSource`, and the bridge process publishing on
Zenoh. Expected values are computed independently with scipy's rotations from the poses the fake
sent (rounded to float32, as on the wire).
"""

from __future__ import annotations

import gc
import math
import os
import socket
import threading
import time
import warnings
from collections.abc import Iterator

import numpy as np
import pytest
from natnet_fake_server import NAT_CONNECT, NAT_KEEPALIVE, NATNET_VERSION, FakeBody, FakeMotive
from scipy.spatial.transform import Rotation
from service_doubles import ServiceProcess, endpoint, free_port, poll, session

from throwopt.errors import ConfigError
from throwopt.net.transport import mocap_key
from throwopt.net.wire import decode_arm_frame
from throwopt.operator.recording import ArmFrame
from throwopt.services.natnet import FrameClock, NatNetSource, RigidBodyIds
from throwopt.teleop.clock import MonotonicClock
from throwopt.teleop.source import ReceivedFrame

pytestmark = pytest.mark.timeout(60)

UPPER_ARM_M = 0.30
FOREARM_M = 0.27
TOLERANCE = 1e-12  # float64 arithmetic on the float32 wire values
Y_UP_TO_Z_UP_WXYZ = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)


# ------------------------------------------------------------------------------ helpers
def _socket_fds() -> set[str]:
    fds = set()
    for name in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{name}")
        except OSError:
            continue
        if target.startswith("socket:"):
            fds.add(f"{name}:{target}")
    return fds


@pytest.fixture
def no_leaks() -> Iterator[None]:
    """Every socket and thread a test opens is closed / ended by it (a socket only the garbage
    collector closed counts as leaked: it warns "unclosed")."""
    sockets = _socket_fds()
    threads = set(threading.enumerate())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        yield
        gc.collect()
    left = [t.name for t in threading.enumerate() if t not in threads and t.is_alive()]
    assert not left, f"threads left running: {left}"
    leaked = _socket_fds() - sockets
    assert not leaked, f"sockets left open: {sorted(leaked)}"
    unclosed = [
        str(w.message)
        for w in caught
        if issubclass(w.category, ResourceWarning) and "socket" in str(w.message)
    ]
    assert not unclosed, f"sockets closed by the garbage collector only: {unclosed}"


@pytest.fixture
def fake(no_leaks: None) -> Iterator[FakeMotive]:
    with FakeMotive() as server:
        yield server


def _f32(values: object) -> np.ndarray:
    """Values as they come off the wire: rounded to float32, then float64."""
    return np.asarray(values, dtype=np.float32).astype(float)


def _random_arm(rng: np.random.Generator) -> list[FakeBody]:
    """Upper arm, forearm and hand bodies (ids 1, 2, 3) of a random arm pose in Motive's world:
    each segment's x runs proximal to distal, pivots at the shoulder, elbow and hand."""
    shoulder = rng.uniform([-1.0, -1.0, 1.0], [1.0, 1.0, 1.6])
    upper = Rotation.random(random_state=rng)
    fore = Rotation.random(random_state=rng)
    elbow = shoulder + upper.apply([UPPER_ARM_M, 0.0, 0.0])
    hand = elbow + fore.apply([FOREARM_M, 0.0, 0.0])
    return [
        FakeBody(1, tuple(shoulder), tuple(upper.as_quat())),
        FakeBody(2, tuple(elbow), tuple(fore.as_quat())),
        FakeBody(3, tuple(hand), tuple(Rotation.random(random_state=rng).as_quat())),
    ]


def _expected(bodies: list[FakeBody], rotation_wxyz: tuple[float, ...]) -> dict[str, np.ndarray]:
    """What the frame must say, from scipy (x, y, z, w quaternions) on the float32 values."""
    w, x, y, z = rotation_wxyz
    world = Rotation.from_quat([x, y, z, w])
    by_id = {body.id_num: body for body in bodies}
    origin = _f32(by_id[1].position_m)

    def quat_wxyz(body: FakeBody) -> np.ndarray:
        qx, qy, qz, qw = (world * Rotation.from_quat(_f32(body.quat_xyzw))).as_quat()
        return np.array([qw, qx, qy, qz])

    return {
        "elbow_m": world.apply(_f32(by_id[2].position_m) - origin),
        "hand_m": world.apply(_f32(by_id[3].position_m) - origin),
        "ua_quat_wxyz": quat_wxyz(by_id[1]),
        "fa_quat_wxyz": quat_wxyz(by_id[2]),
    }


def _assert_quat(got: tuple[float, ...], want: np.ndarray, what: str) -> None:
    got_array = np.asarray(got)
    error = min(np.abs(got_array - want).max(), np.abs(got_array + want).max())  # q ~ -q
    assert error < TOLERANCE, f"{what}: got {got}, expected +-{want} (error {error:.2e})"


def _collect(source: NatNetSource, clock: MonotonicClock, count: int) -> list[ReceivedFrame]:
    received: list[ReceivedFrame] = []

    def enough() -> bool:
        received.extend(source.poll(clock.now_s()))
        return len(received) >= count

    poll(enough, timeout_s=5.0, interval_s=0.005)
    return received


def _natnet_threads(before: set[threading.Thread]) -> list[threading.Thread]:
    return [
        t
        for t in threading.enumerate()
        if t not in before and t.name.endswith("(__socket_thread_func)")
    ]


# ------------------------------------------------------------------------------ frames
@pytest.mark.parametrize(
    "rotation_wxyz", [(1.0, 0.0, 0.0, 0.0), Y_UP_TO_Z_UP_WXYZ], ids=["z_up", "y_up"]
)
def test_frames_arrive_relative_to_the_shoulder_with_w_first_quaternions(fake, rotation_wxyz):
    rng = np.random.default_rng(6)
    clock = MonotonicClock()
    poses = [_random_arm(rng) for _ in range(20)]
    stamps_s = [5.0 + k / 240.0 for k in range(len(poses))]
    with NatNetSource(
        clock,
        server="127.0.0.1",
        command_port=fake.port,
        rotation_motive_to_recording_wxyz=rotation_wxyz,
        connect_timeout_s=2.0,
    ) as source:
        assert source.protocol_version == ".".join(map(str, NATNET_VERSION))
        assert source.application_name == "Motive"
        assert fake.requests[NAT_CONNECT] == 1
        assert [host for host, _ in fake.clients] == ["127.0.0.1"]
        numbers = [
            fake.send_frame(bodies, timestamp_s=stamp_s)
            for bodies, stamp_s in zip(poses, stamps_s, strict=True)
        ]
        received = _collect(source, clock, len(poses))
        assert len(received) == len(poses), f"{len(received)} of {len(poses)} frames arrived"
        assert source.latest_frame_number == numbers[-1]
        assert source.latest_server_s == stamps_s[-1]  # float64 on the wire: exact
        assert source.errors == 0 and source.dropped == 0
        assert poll(lambda: fake.requests[NAT_KEEPALIVE] > 0, timeout_s=2.0), "no keep-alive"
    for index, (item, bodies) in enumerate(zip(received, poses, strict=True)):
        frame = item.frame
        want = _expected(bodies, rotation_wxyz)
        assert frame.shoulder_m == (0.0, 0.0, 0.0)
        for name in ("elbow_m", "hand_m"):
            np.testing.assert_allclose(
                getattr(frame, name), want[name], rtol=0, atol=TOLERANCE, err_msg=f"{index} {name}"
            )
        for name in ("ua_quat_wxyz", "fa_quat_wxyz"):
            _assert_quat(getattr(frame, name), want[name], f"frame {index} {name}")
        # segment lengths survive (independent of the frame maths)
        assert np.linalg.norm(frame.elbow_m) == pytest.approx(UPPER_ARM_M, abs=1e-6)
        assert frame.t_s <= item.arrival_s
    times = [item.frame.t_s for item in received]
    assert all(b > a for a, b in zip(times, times[1:], strict=False)), "times do not increase"


def test_untracked_or_missing_bodies_give_nan_segments_and_the_source_keeps_going(fake):
    rng = np.random.default_rng(7)
    clock = MonotonicClock()
    upper, fore, hand = _random_arm(rng)

    def untracked(body: FakeBody) -> FakeBody:  # still sent with a (stale) finite pose
        return FakeBody(body.id_num, body.position_m, body.quat_xyzw, is_tracked=False)

    nan_hand = FakeBody(3, (math.nan, 0.0, 0.0), hand.quat_xyzw)
    frames_sent = [
        [upper, fore, hand],
        [upper, untracked(fore), hand],  # forearm lost
        [upper, fore],  # hand missing from the frame
        [untracked(upper), fore, hand],  # shoulder body lost: no origin
        [upper, fore, nan_hand],  # a NaN on the wire
        [],  # no rigid bodies at all
        [upper, fore, hand],  # back
    ]
    with NatNetSource(clock, command_port=fake.port, connect_timeout_s=2.0) as source:
        for bodies in frames_sent:
            fake.send_frame(bodies)
        received = [r.frame for r in _collect(source, clock, len(frames_sent))]
        assert len(received) == len(frames_sent)
        assert source.errors == 0
        assert source.is_running
    want = _expected([upper, fore, hand], (1.0, 0.0, 0.0, 0.0))

    def is_nan(values: tuple[float, ...]) -> bool:
        return all(math.isnan(v) for v in values)

    full, no_forearm, no_hand, no_upper, bad_hand, empty, back = received
    for frame in (full, back):
        np.testing.assert_allclose(frame.elbow_m, want["elbow_m"], rtol=0, atol=TOLERANCE)
        np.testing.assert_allclose(frame.hand_m, want["hand_m"], rtol=0, atol=TOLERANCE)
        assert frame.has_orientations
    assert is_nan(no_forearm.elbow_m) and is_nan(no_forearm.fa_quat_wxyz)
    np.testing.assert_allclose(no_forearm.hand_m, want["hand_m"], rtol=0, atol=TOLERANCE)
    _assert_quat(no_forearm.ua_quat_wxyz, want["ua_quat_wxyz"], "ua with the forearm lost")
    assert is_nan(no_hand.hand_m) and no_hand.has_elbow and no_hand.has_orientations
    assert is_nan(bad_hand.hand_m) and bad_hand.has_elbow
    for name in ("shoulder_m", "elbow_m", "hand_m", "ua_quat_wxyz"):
        assert is_nan(getattr(no_upper, name)), f"{name} without the shoulder body"
    _assert_quat(no_upper.fa_quat_wxyz, want["fa_quat_wxyz"], "fa with the upper arm lost")
    for name in ("shoulder_m", "elbow_m", "hand_m", "ua_quat_wxyz", "fa_quat_wxyz"):
        assert is_nan(getattr(empty, name)), f"{name} of an empty frame"


def test_no_server_is_a_clear_error_within_the_timeout(no_leaks):
    port = free_port(socket.SOCK_DGRAM)  # nothing listens on it
    clock = MonotonicClock()
    start = time.monotonic()
    with pytest.raises(ConfigError) as raised:
        NatNetSource(clock, server="127.0.0.1", command_port=port, connect_timeout_s=0.3)
    elapsed = time.monotonic() - start
    assert elapsed < 0.3 + 0.5, f"gave up after {elapsed:.2f} s, timeout 0.3 s"
    message = str(raised.value)
    assert f"127.0.0.1:{port}" in message and "0.3 s" in message, message
    assert isinstance(raised.value.__cause__, TimeoutError)


def test_a_local_address_not_on_this_machine_is_a_clear_error(no_leaks):
    # 192.0.2.1 (TEST-NET-1) is no address of this machine: natnet cannot bind its command
    # socket to it (nothing is sent anywhere); its data socket, already open, must be closed
    port = free_port(socket.SOCK_DGRAM)  # nothing listens on it
    with pytest.raises(ConfigError, match=f"cannot connect to the NatNet server 127.0.0.1:{port}"):
        NatNetSource(MonotonicClock(), local_address="192.0.2.1", command_port=port)


def test_close_ends_the_threads_and_closes_the_sockets(fake):
    before = set(threading.enumerate())
    clock = MonotonicClock()
    rng = np.random.default_rng(8)
    bodies = _random_arm(rng)
    source = NatNetSource(clock, command_port=fake.port, connect_timeout_s=2.0)
    fake.start_streaming(lambda _n, _t: bodies, rate_hz=240.0)
    try:
        threads = _natnet_threads(before)
        assert len(threads) == 2, f"natnet threads: {[t.name for t in threads]}"
        assert all(t.is_alive() and t.daemon for t in threads)
        assert len(_collect(source, clock, 10)) >= 10, "the stream did not arrive"
        start = time.monotonic()
        source.close()
        closed_s = time.monotonic() - start
    finally:
        source.close()
    assert closed_s < 0.5, f"close took {closed_s:.2f} s"
    assert not any(t.is_alive() for t in threads)
    assert not source.is_running
    source.close()  # idempotent
    # the no_leaks fixture checks that natnet's two sockets are closed


# ------------------------------------------------------------------------------ pure parts
def test_frame_clock_keeps_motive_spacing_on_the_client_clock():
    frame_clock = FrameClock(max_drift=0.0)
    period_s = 1.0 / 240.0
    delays_s = [0.004, 0.006, 0.0035, 0.009, 0.0035, 0.005]
    stamps = [
        frame_clock.stamp(k * period_s, 100.0 + k * period_s + d) for k, d in enumerate(delays_s)
    ]
    # offset = the smallest delay so far: 100.004, then 100.0035 from the third frame on
    expected = [100.004, 100.004 + period_s] + [
        100.0035 + k * period_s for k in range(2, len(delays_s))
    ]
    assert None not in stamps
    np.testing.assert_allclose(np.array(stamps, dtype=float), expected, rtol=0, atol=1e-9)
    assert frame_clock.stamp(5 * period_s, 200.0) is None, "a repeated timestamp must be dropped"
    # Motive restarted (its time went back): start again at the arrival
    assert frame_clock.stamp(0.0, 300.0) == pytest.approx(300.0, abs=1e-12)


def test_frame_clock_follows_a_slower_server_clock_within_the_drift_bound():
    frame_clock = FrameClock(max_drift=1e-4)
    # the server's clock runs 50 ppm slow: arrival - server grows by 50 us per s
    stamps = [frame_clock.stamp(float(k), 10.0 + k * (1 + 5e-5) + 0.002) for k in range(200)]
    assert all(t is not None for t in stamps)
    arrivals = [10.0 + k * (1 + 5e-5) + 0.002 for k in range(200)]
    lags = [a - t for a, t in zip(arrivals, stamps, strict=True) if t is not None]
    assert min(lags) >= -1e-12, "a frame was stamped after it arrived"
    assert max(lags) < 1e-6, f"the mapping fell behind by {max(lags):.2e} s"
    assert frame_clock.stamp(math.nan, 1000.0) == 1000.0


def test_bad_configuration_raises_before_any_socket(no_leaks):
    clock = MonotonicClock()
    with pytest.raises(ConfigError, match="distinct"):
        RigidBodyIds(1, 1, 3)
    with pytest.raises(ConfigError, match="hand=-1"):
        NatNetSource(clock, hand_id=-1)
    with pytest.raises(ConfigError, match="data_port=70000"):
        NatNetSource(clock, data_port=70000)
    with pytest.raises(ConfigError, match="command_port=0"):
        NatNetSource(clock, command_port=0)
    with pytest.raises(ConfigError, match="unit quaternion"):
        NatNetSource(clock, rotation_motive_to_recording_wxyz=(1.0, 1.0, 0.0, 0.0))


# ------------------------------------------------------------------------------ the bridge
@pytest.mark.slow
def test_bridge_process_publishes_natnet_frames_on_zenoh(fake):
    rng = np.random.default_rng(9)
    upper, fore, hand = _random_arm(rng)

    def bodies_at(number: int, _t_s: float) -> list[FakeBody]:  # the hand rises 1 mm a frame
        x, y, z = hand.position_m
        moved = FakeBody(3, (x, y, z + 1e-3 * (number % 100)), hand.quat_xyzw)
        return [upper, fore, moved]

    zenoh_port = free_port()
    listener = session(listen=[endpoint(zenoh_port)])
    frames: list[ArmFrame] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        operator, frame = decode_arm_frame(sample.payload.to_bytes())
        if operator == "carol":
            with lock:
                frames.append(frame)

    subscriber = listener.declare_subscriber(mocap_key("carol"), on_sample)
    try:
        fake.start_streaming(bodies_at, rate_hz=240.0)
        with ServiceProcess(
            [
                "bridge",
                "--natnet-server",
                "127.0.0.1",
                "--natnet-port",
                str(fake.port),
                "--natnet-timeout",
                "5",
                "--operator",
                "carol",
                "--duration",
                "30",
                "--connect",
                endpoint(zenoh_port),
            ]
        ) as bridge:
            connected = bridge.wait_event("natnet_connected", 30.0)
            assert connected["natnet_version"] == "4.0.0.0"
            assert connected["command_port"] == fake.port
            assert poll(lambda: len(frames) >= 30, timeout_s=10.0), "no frames on Zenoh"
            assert bridge.terminate() == 0
            stopped = bridge.wait_event("stopped", 5.0)
        with lock:
            got = list(frames)
        assert stopped["published"] >= len(got) >= 30
    finally:
        subscriber.undeclare()
        listener.close()
    want = _expected([upper, fore, hand], (1.0, 0.0, 0.0, 0.0))
    heights = set()
    for frame in got:
        np.testing.assert_allclose(frame.elbow_m, want["elbow_m"], rtol=0, atol=TOLERANCE)
        _assert_quat(frame.ua_quat_wxyz, want["ua_quat_wxyz"], "ua over Zenoh")
        _assert_quat(frame.fa_quat_wxyz, want["fa_quat_wxyz"], "fa over Zenoh")
        np.testing.assert_allclose(frame.hand_m[:2], want["hand_m"][:2], rtol=0, atol=TOLERANCE)
        rise_mm = (frame.hand_m[2] - want["hand_m"][2]) * 1e3
        assert abs(rise_mm - round(rise_mm)) < 1e-3, f"hand z off by {rise_mm} mm"
        heights.add(round(rise_mm))
    assert len(heights) > 10, "the frames did not follow the stream"
    times = [frame.t_s for frame in got]
    assert all(b > a for a, b in zip(times, times[1:], strict=False)), "frames out of order"


def test_bridge_without_a_server_exits_with_a_clear_error(no_leaks, capsys):
    from throwopt.cli import main

    port = free_port(socket.SOCK_DGRAM)  # nothing listens on it
    code = main(
        [
            "bridge",
            "--natnet-server",
            "127.0.0.1",
            "--natnet-port",
            str(port),
            "--natnet-timeout",
            "0.3",
            "--listen",
            endpoint(free_port()),
        ]
    )
    assert code == 2
    error = capsys.readouterr().err
    assert f"NatNet server 127.0.0.1:{port}" in error, error


@pytest.mark.slow
def test_teleop_process_runs_manual_control_from_natnet(fake):
    """`throwopt teleop --source natnet`: the headless client follows the fake's stream in manual
    mode (simulated motors) and closes the NatNet source when it stops."""
    rng = np.random.default_rng(11)
    arm = _random_arm(rng)
    fake.start_streaming(lambda _number, _t_s: arm, rate_hz=240.0)
    with ServiceProcess(
        [
            "teleop",
            "--source",
            "natnet",
            "--natnet-port",
            str(fake.port),
            "--mode",
            "manual",
            "--duration",
            "1.5",
            "--listen",
            endpoint(free_port()),
        ]
    ) as teleop:
        stopped = teleop.wait_event("stopped", 60.0)
    counters = stopped["counters"]
    assert counters["frames"] > 150, counters  # 240 Hz for 1.5 s, after the start-up
    # 150 ticks at 100 Hz; a loaded 2-core machine (the suite's workers beside it) has left the
    # loop late for half of them (76), so half is asked: the loop ran, on the stream's frames
    assert counters["ticks"] > 50 and counters["plans_requested"] == 0
    assert not stopped["is_safe_state"]
