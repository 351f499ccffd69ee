"""The programs' mocap sources: where ``throwopt teleop`` and ``throwopt bridge`` get ArmFrames.

* a **recording** replayed in real time (:func:`read_replay`: a CSV of at least 2 frames; the
  teleop client plays it with :class:`throwopt.teleop.source.RecordingSource`);
* the **synthetic** operator (:class:`SyntheticSource`: seeded throws back to back, made as the
  clock reaches them; :func:`synthetic_recording` the same frames as one recording);
* **NatNet** (OptiTrack Motive, :func:`natnet_source_from_args` from the ``--natnet-*`` options:
  :class:`throwopt.services.natnet.NatNetSource`);
* **Zenoh** (:class:`ZenohMocapSource`: ArmFrames on ``throwopt/v1/mocap/<operator>``, e.g. from
  ``throwopt bridge``).

:func:`source_from_args` picks one for ``throwopt teleop --source``.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
from collections import deque
from collections.abc import Sequence

import numpy as np
import zenoh

from throwopt.errors import ConfigError
from throwopt.net.transport import mocap_key
from throwopt.net.wire import WireError
from throwopt.net.wire.mocap import decode_arm_message
from throwopt.operator.recording import ArmFrame, Recording, read_recording
from throwopt.services.natnet import NatNetSource
from throwopt.teleop.clock import Clock
from throwopt.teleop.source import MocapSource, QueueSource, ReceivedFrame, RecordingSource

__all__ = [
    "NATNET_UP_AXIS_ROTATIONS",
    "SyntheticSource",
    "ZenohMocapSource",
    "natnet_source_from_args",
    "read_replay",
    "source_from_args",
    "synthetic_recording",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The ``--source`` choices of ``throwopt teleop``.
SOURCES = ("recording", "synthetic", "zenoh", "natnet")
#: The longest synthetic recording made at once [s] (about 300 throws).
MAX_SYNTHETIC_S = 1800.0
#: ``--natnet-up-axis``: the rotation from Motive's world axes to the recording frame (w, x, y,
#: z). ``y`` is Motive's default Y-up world turned +90 deg about x (its y becomes z).
NATNET_UP_AXIS_ROTATIONS = {
    "z": (1.0, 0.0, 0.0, 0.0),
    "y": (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0),
}


def read_replay(path: str) -> Recording:
    """The recording at ``path`` (``--recording``) for a real-time replay; one of fewer than 2
    frames (no rate to replay) is a :class:`ConfigError` naming the file."""
    recording = read_recording(path)
    if len(recording) < 2:
        raise ConfigError(f"--recording {path}: {len(recording)} frame(s)")
    return recording


class SyntheticSource:
    """Seeded synthetic throws back to back, on the client's clock, for as long as it runs:
    each throw (its still second, wind-up and throw) is made when the clock reaches it, so a
    long run costs no more memory or start-up time than a short one (``synthetic_recording``
    with the same seed gives the same frames).

    Attributes:
        first: The first throw's recording (its still start calibrates the retargeting).
    """

    def __init__(self, seed: int, *, start_s: float) -> None:
        self._rng = np.random.default_rng(seed)
        self._start_s = float(start_s)
        self._offset_s = 0.0
        self._frames: deque[ArmFrame] = deque()
        self.first = self._next_throw()

    def _next_throw(self) -> Recording:
        """Make the next throw (the default operator), its frames after the last one."""
        from throwopt.operator.synthetic import OperatorSpec, random_throw, synthesize_throw

        throw = synthesize_throw(random_throw(self._rng), OperatorSpec(), self._rng).recording
        t0 = float(throw.t_s[0])
        for frame in throw.frames():
            self._frames.append(dataclasses.replace(frame, t_s=self._offset_s + frame.t_s - t0))
        self._offset_s = self._frames[-1].t_s + 1.0 / 240.0
        return throw

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        out: list[ReceivedFrame] = []
        while True:
            if not self._frames:
                self._next_throw()
            arrival_s = self._start_s + self._frames[0].t_s
            if arrival_s > now_s + 1e-12:
                return out
            out.append(ReceivedFrame(self._frames.popleft(), arrival_s))


def synthetic_recording(seed: int, duration_s: float) -> Recording:
    """Seeded synthetic throws back to back, at least ``duration_s`` [s] long (at most
    ``MAX_SYNTHETIC_S``: a longer run uses :class:`SyntheticSource`)."""
    if not (math.isfinite(duration_s) and 0.0 <= duration_s <= MAX_SYNTHETIC_S):
        raise ConfigError(
            f"a synthetic recording of {duration_s} s: expected 0-{MAX_SYNTHETIC_S:g} s"
        )
    source = SyntheticSource(seed, start_s=0.0)  # holds its first throw
    while source._offset_s < duration_s:
        source._next_throw()
    return Recording.from_frames(list(source._frames), source=f"synthetic seed {seed}")


class ZenohMocapSource:
    """ArmFrames arriving on ``throwopt/v1/mocap/<operator>``, each with its origin (publisher,
    session, sequence number) for the client's source lock (:mod:`throwopt.teleop.sourcelock`).

    Refused here, counted in ``rejected`` and logged (once per kind), never raised: unreadable
    samples, frames naming another operator, and version 1 frames (no origin: a publisher the
    client cannot tell from another, such as a bridge older than the version 2 format).
    """

    def __init__(self, session: zenoh.Session, operator: str, clock: Clock) -> None:
        self._queue = QueueSource(clock)
        self.operator = operator
        self.rejected = 0
        self._warned: set[str] = set()
        self._subscriber = session.declare_subscriber(mocap_key(operator), self._on_sample)

    def _refuse(self, kind: str, message: str) -> None:
        self.rejected += 1
        if kind not in self._warned:
            self._warned.add(kind)
            logger.warning("mocap sample rejected: %s (further ones counted, not logged)", message)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            message = decode_arm_message(sample.payload.to_bytes())
        except WireError as exc:
            self._refuse(f"wire {exc.code}", str(exc))
            return
        if message.origin is None:
            self._refuse(
                "version 1",
                "a version 1 arm frame carries no source id and sequence number; the client "
                "takes version 2 only (a bridge of this version)",
            )
            return
        if message.operator != self.operator:
            self._refuse(
                f"operator {message.operator!r}",
                f"the frame names operator {message.operator!r}, this key is {self.operator!r}",
            )
            return
        self._queue.push(message.frame, message.origin)

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        return self._queue.poll(now_s)

    def close(self) -> None:
        self._subscriber.undeclare()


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


def source_from_args(
    args: argparse.Namespace, session: zenoh.Session, clock: Clock
) -> tuple[MocapSource, Recording | None]:
    """The source ``throwopt teleop --source`` asks for, starting now on ``clock``, and the
    recording whose still start calibrates the retargeting (None for a live source). A Zenoh
    or NatNet source is the caller's to close (``close()``)."""
    if args.source == "recording":
        if not args.recording:
            raise ConfigError("--source recording needs --recording CSV")
        recording = read_replay(args.recording)
        return RecordingSource(recording, start_s=clock.now_s()), recording
    if args.source == "synthetic":
        synthetic = SyntheticSource(args.seed, start_s=clock.now_s())
        return synthetic, synthetic.first
    if args.source == "zenoh":
        return ZenohMocapSource(session, args.operator, clock), None
    return natnet_source_from_args(clock, args), None
