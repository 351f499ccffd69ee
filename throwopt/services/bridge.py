"""The mocap bridge: ArmFrames from a recording (real-time replay), the synthetic operator or
NatNet, published on ``throwopt/v1/mocap/<operator>`` (schema ``throwopt.arm_frame``, see
:mod:`throwopt.net.wire`). ``throwopt teleop --source zenoh --operator NAME`` consumes them.

NatNet (``--natnet-server HOST``) goes through :class:`throwopt.services.natnet.NatNetSource`
(the ``natnet`` package, unicast). Tested: the bridge process against a fake Motive server
speaking NatNet 4.0 on 127.0.0.1 (``tests/test_natnet.py``); not tested: a real Motive server."""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import threading
from types import FrameType
from typing import TYPE_CHECKING

import zenoh

from throwopt.errors import ConfigError
from throwopt.net.transport import add_zenoh_arguments, mocap_key, open_session, settings_from_args
from throwopt.net.wire import encode_arm_frame
from throwopt.operator.recording import ArmFrame, Recording, read_recording
from throwopt.options import non_negative_int, positive_float
from throwopt.services.natnet import DEFAULT_COMMAND_PORT, NatNetSource
from throwopt.teleop.clock import Clock, MonotonicClock

if TYPE_CHECKING:
    from throwopt.teleop.client import MocapSource

__all__ = ["MocapBridge", "add_arguments", "publish_source", "run"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The longest single wait of a replay [s]: a stop request (SIGTERM/SIGINT) set during a long
#: gap between two frames is seen within this. Gaps up to it are one wait, as before.
MAX_WAIT_SLICE_S = 0.05


def _wait_until(clock: Clock, t_s: float, stop: threading.Event | None) -> bool:
    """Wait on ``clock`` until ``t_s`` [s], in waits of at most :data:`MAX_WAIT_SLICE_S` while
    more is left, checking ``stop`` between them; the last wait is ``clock.sleep_until(t_s)``
    itself (its timing). Returns False, early, if ``stop`` was set."""
    if stop is None:
        clock.sleep_until(t_s)
        return True
    while not stop.is_set():
        if t_s - clock.now_s() <= MAX_WAIT_SLICE_S:
            clock.sleep_until(t_s)
            return True
        clock.sleep_until(clock.now_s() + MAX_WAIT_SLICE_S)
    return False


class MocapBridge:
    """Publishes one operator's frames (session not owned)."""

    def __init__(self, session: zenoh.Session, operator: str) -> None:
        self.operator = operator
        self.key = mocap_key(operator)
        self._publisher = session.declare_publisher(self.key)
        self.published = 0

    def publish(self, frame: ArmFrame) -> None:
        self._publisher.put(encode_arm_frame(frame, operator=self.operator))
        self.published += 1

    def replay(
        self,
        recording: Recording,
        clock: Clock,
        *,
        stop: threading.Event | None = None,
        loop: bool = False,
        duration_s: float | None = None,
    ) -> int:
        """Publish ``recording`` in real time on ``clock`` (frame ``k`` at ``t_k - t_0`` after
        the start, stamped with the bridge's clock) until it ends, ``duration_s`` [s] passes
        or ``stop`` is set (seen within :data:`MAX_WAIT_SLICE_S` during a wait); returns the
        frames published. A recording needs at least 2 frames (one has no rate to replay)."""
        if len(recording) < 2:
            raise ConfigError(
                f"the recording has {len(recording)} frame(s): a replay needs at least 2 frames"
            )
        start_s = clock.now_s()
        t0 = float(recording.t_s[0])
        span_s = recording.duration_s + 1.0 / max(recording.rate_hz, 1.0)
        count = 0
        lap = 0
        while True:
            for frame in recording.frames():
                at_s = start_s + lap * span_s + (frame.t_s - t0)
                if duration_s is not None and at_s - start_s > duration_s:
                    return count
                if not _wait_until(clock, at_s, stop):
                    return count
                stamped = ArmFrame(
                    t_s=at_s,
                    shoulder_m=frame.shoulder_m,
                    elbow_m=frame.elbow_m,
                    hand_m=frame.hand_m,
                    ua_quat_wxyz=frame.ua_quat_wxyz,
                    fa_quat_wxyz=frame.fa_quat_wxyz,
                )
                self.publish(stamped)
                count += 1
            if not loop:
                return count
            lap += 1

    def close(self) -> None:
        self._publisher.undeclare()


def publish_source(
    bridge: MocapBridge,
    source: MocapSource,
    clock: Clock,
    *,
    stop: threading.Event,
    duration_s: float | None = None,
    poll_s: float = 0.005,
) -> int:
    """Publish every frame ``source`` delivers (a live source: NatNet) until ``stop`` is set or
    ``duration_s`` [s] passes, polling every ``poll_s`` [s]; returns the frames published."""
    start_s = clock.now_s()
    count = 0
    while not stop.wait(poll_s):
        for received in source.poll(clock.now_s()):
            bridge.publish(received.frame)
            count += 1
        if duration_s is not None and clock.now_s() - start_s >= duration_s:
            break
    return count


#: ``--natnet-up-axis``: the rotation from Motive's world axes to the recording frame (w, x, y,
#: z). ``y`` is Motive's default Y-up world turned +90 deg about x (its y becomes z).
NATNET_UP_AXIS_ROTATIONS = {
    "z": (1.0, 0.0, 0.0, 0.0),
    "y": (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0),
}


def parse_body_ids(text: str) -> tuple[int, int, int]:
    """``"UA,FA,HAND"`` -> the three NatNet rigid body ids (upper arm, forearm, hand)."""
    try:
        ids = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise ConfigError(
            f"--natnet-bodies {text!r} must be three integers UPPER_ARM,FOREARM,HAND"
        ) from None
    if len(ids) != 3:
        raise ConfigError(f"--natnet-bodies {text!r} must be three integers UPPER_ARM,FOREARM,HAND")
    return ids[0], ids[1], ids[2]


def natnet_source_from_args(clock: Clock, args: argparse.Namespace) -> NatNetSource:
    """The NatNet source the ``--natnet-*`` flags describe (``bridge`` and ``teleop``)."""
    upper_arm_id, forearm_id, hand_id = parse_body_ids(args.natnet_bodies)
    return NatNetSource(
        clock,
        server=args.natnet_server,
        local_address=args.natnet_local,
        command_port=args.natnet_port,
        upper_arm_id=upper_arm_id,
        forearm_id=forearm_id,
        hand_id=hand_id,
        rotation_motive_to_recording_wxyz=NATNET_UP_AXIS_ROTATIONS[args.natnet_up_axis],
        connect_timeout_s=getattr(args, "natnet_timeout", 5.0),
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``throwopt bridge``."""
    add_zenoh_arguments(parser, default_connect=("tcp/127.0.0.1:7447",))
    parser.add_argument("--operator", default="operator", help="key segment of the operator")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--recording", metavar="CSV", help="replay this recording in real time")
    source.add_argument(
        "--synthetic", type=non_negative_int, metavar="SEED", help="synthetic throws"
    )
    source.add_argument(
        "--natnet-server", metavar="HOST", help="OptiTrack Motive's address (NatNet, unicast)"
    )
    parser.add_argument("--loop", action="store_true", help="replay the recording forever")
    natnet = parser.add_argument_group("NatNet (with --natnet-server)")
    natnet.add_argument(
        "--natnet-port", type=int, default=DEFAULT_COMMAND_PORT, help="Motive's command port"
    )
    natnet.add_argument(
        "--natnet-local",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="this machine's address on Motive's network (default 127.0.0.1)",
    )
    natnet.add_argument(
        "--natnet-bodies",
        default="1,2,3",
        metavar="UA,FA,HAND",
        help="rigid body ids of the upper arm, forearm and hand (default 1,2,3)",
    )
    natnet.add_argument(
        "--natnet-up-axis",
        choices=sorted(NATNET_UP_AXIS_ROTATIONS),
        default="z",
        help="Motive's up axis (z: its world is the recording frame; y: turned +90 deg about x)",
    )
    natnet.add_argument(
        "--natnet-timeout", type=float, default=5.0, metavar="S", help="connect timeout [s]"
    )
    parser.add_argument(
        "--duration", type=positive_float, default=None, metavar="S", help="stop after [s]"
    )


def recording_from_args(args: argparse.Namespace) -> Recording | None:
    """The recording ``--recording`` or ``--synthetic`` asks for (None for NatNet); a
    recording of fewer than 2 frames is a :class:`ConfigError` naming the file."""
    if args.natnet_server:
        return None
    if args.recording:
        recording = read_recording(args.recording)
        if len(recording) < 2:  # the wording of `throwopt teleop`
            raise ConfigError(f"--recording {args.recording}: {len(recording)} frame(s)")
        return recording
    from throwopt.services.teleop import synthetic_recording

    seed = args.synthetic if args.synthetic is not None else 0
    return synthetic_recording(seed, args.duration or 10.0)


def run(args: argparse.Namespace) -> int:
    """Publish until the recording ends, ``--duration`` or SIGTERM/SIGINT."""
    recording = recording_from_args(args)  # a bad one is refused before the session opens
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    clock = MonotonicClock()
    session = open_session(settings_from_args(args))
    try:
        bridge = MocapBridge(session, args.operator)
        try:
            print(json.dumps({"event": "ready", "key": bridge.key}), flush=True)
            if recording is None:
                source = natnet_source_from_args(clock, args)
                try:
                    print(
                        json.dumps({"event": "natnet_connected", **source.describe()}), flush=True
                    )
                    publish_source(bridge, source, clock, stop=stop, duration_s=args.duration)
                finally:
                    source.close()
            else:
                bridge.replay(recording, clock, stop=stop, loop=args.loop, duration_s=args.duration)
            print(json.dumps({"event": "stopped", "published": bridge.published}), flush=True)
        finally:
            bridge.close()
    finally:
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
