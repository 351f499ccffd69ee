"""The mocap bridge: ArmFrames from a recording (real-time replay), the synthetic operator or
NatNet, published on ``throwopt/v1/mocap/<operator>`` (schema ``throwopt.arm_frame``, see
:mod:`throwopt.net.wire`). ``throwopt teleop --source zenoh --operator NAME`` consumes them.

NatNet (``--natnet-server HOST``) goes through :class:`throwopt.services.natnet.NatNetSource`
(the ``natnet`` package, unicast), the synthetic operator through
:func:`throwopt.services.mocap.synthetic_recording`. Tested: the bridge process against a fake Motive server
speaking NatNet 4.0 on 127.0.0.1 (``tests/test_natnet.py``); not tested: a real Motive server."""

from __future__ import annotations

import argparse
import json
import logging
import secrets
import socket
import threading
from typing import TYPE_CHECKING

import zenoh

from throwopt.errors import ConfigError
from throwopt.net.transport import (
    endpoints_in_effect,
    mocap_key,
    open_session,
    settings_from_args,
)
from throwopt.net.wire.mocap import MocapOrigin, encode_arm_frame
from throwopt.operator.recording import ArmFrame, Recording
from throwopt.services.mocap import natnet_source_from_args, read_replay, synthetic_recording
from throwopt.services.signals import stop_on_signals
from throwopt.teleop.clock import Clock, MonotonicClock

if TYPE_CHECKING:
    from throwopt.teleop.source import MocapSource

__all__ = ["MocapBridge", "default_source_id", "publish_source", "recording_from_args", "run"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The longest single wait of a replay [s]: a stop request (SIGTERM/SIGINT) set during a long
#: gap between two frames is seen within this. Gaps up to it are one wait.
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


def default_source_id(operator: str) -> str:
    """The bridge's source id unless told otherwise: ``<host>/<operator>``, the same when the
    bridge restarts on that host (the client then sees an announced restart, a new session)."""
    return f"{socket.gethostname()}/{operator}"


class MocapBridge:
    """Publishes one operator's frames (session not owned), each stamped with this bridge's
    origin (:class:`~throwopt.net.wire.mocap.MocapOrigin`): its ``source_id``, a new random
    session id per bridge, and the frame's sequence number from 0.

    Args:
        session: The Zenoh session.
        operator: Whose frames (the key ``throwopt/v1/mocap/<operator>``).
        source_id: The publisher's id (default :func:`default_source_id`).
    """

    def __init__(
        self, session: zenoh.Session, operator: str, *, source_id: str | None = None
    ) -> None:
        self.operator = operator
        self.key = mocap_key(operator)
        self.source_id = source_id if source_id is not None else default_source_id(operator)
        self.session_id = secrets.token_hex(8)
        self._publisher = session.declare_publisher(self.key)
        self.published = 0

    def publish(self, frame: ArmFrame) -> None:
        origin = MocapOrigin(self.source_id, self.session_id, self.published)
        self._publisher.put(encode_arm_frame(frame, operator=self.operator, origin=origin))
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


def recording_from_args(args: argparse.Namespace) -> Recording | None:
    """The recording ``--recording`` or ``--synthetic`` asks for (None for NatNet); a
    recording of fewer than 2 frames is a :class:`ConfigError` naming the file."""
    if args.natnet_server:
        return None
    if args.recording:
        return read_replay(args.recording)
    seed = args.synthetic if args.synthetic is not None else 0
    return synthetic_recording(seed, args.duration or 10.0)


def run(args: argparse.Namespace) -> int:
    """Publish until the recording ends, ``--duration`` or SIGTERM/SIGINT."""
    recording = recording_from_args(args)  # a bad one is refused before the session opens
    with stop_on_signals(threading.Event()) as stop:
        clock = MonotonicClock()
        session = open_session(settings_from_args(args))
        try:
            bridge = MocapBridge(session, args.operator)
            try:
                ready: dict[str, object] = {
                    "event": "ready",
                    "key": bridge.key,
                    "source": bridge.source_id,
                    "session": bridge.session_id,
                }
                ready |= endpoints_in_effect(settings_from_args(args))  # listen, connect
                print(json.dumps(ready), flush=True)
                if recording is None:
                    _publish_natnet(bridge, clock, args, stop)
                else:
                    bridge.replay(
                        recording, clock, stop=stop, loop=args.loop, duration_s=args.duration
                    )
                print(json.dumps({"event": "stopped", "published": bridge.published}), flush=True)
            finally:
                bridge.close()
        finally:
            session.close()
    return 0


def _publish_natnet(
    bridge: MocapBridge, clock: Clock, args: argparse.Namespace, stop: threading.Event
) -> None:
    """Connect to Motive as the ``--natnet-*`` options say and publish until ``stop``."""
    source = natnet_source_from_args(clock, args)
    try:
        print(json.dumps({"event": "natnet_connected", **source.describe()}), flush=True)
        publish_source(bridge, source, clock, stop=stop, duration_s=args.duration)
    finally:
        source.close()
