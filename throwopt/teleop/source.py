"""Where the teleop client's mocap frames come from: the source protocol and two sources.

A source hands over every frame that arrived since its last poll, each stamped with its arrival
on the client's clock and, from a network source, its origin (publisher, session, sequence
number: :class:`ReceivedFrame`). :class:`RecordingSource` replays a recording on
that clock (lock-step simulation); :class:`QueueSource` takes frames pushed from another thread
(a NatNet callback, a Zenoh subscriber).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from throwopt.net.wire.mocap import MocapOrigin
from throwopt.operator.recording import ArmFrame, Recording
from throwopt.teleop.clock import Clock

__all__ = ["MocapSource", "QueueSource", "ReceivedFrame", "RecordingSource"]


@dataclass(frozen=True, slots=True)
class ReceivedFrame:
    """A mocap frame, when it reached the client (client clock) [s], and where it comes from
    (``None``: a local source, a recording or a NatNet client in the process, that has only
    the one stream; see :mod:`throwopt.teleop.sourcelock`)."""

    frame: ArmFrame
    arrival_s: float
    origin: MocapOrigin | None = None


class MocapSource(Protocol):
    """Where mocap frames come from."""

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        """Every frame that arrived since the last poll, oldest first."""
        ...


class RecordingSource:
    """Replays a recording on the client's clock: frame ``k`` arrives at
    ``start_s + (t_k - t_0) + latency_s``."""

    def __init__(self, recording: Recording, *, start_s: float, latency_s: float = 0.0) -> None:
        self.recording = recording
        self.start_s = float(start_s)
        self.latency_s = float(latency_s)
        self._index = 0
        self._t0 = float(recording.t_s[0]) if len(recording) else 0.0

    @property
    def is_exhausted(self) -> bool:
        return self._index >= len(self.recording)

    def arrival_s(self, index: int) -> float:
        return self.start_s + float(self.recording.t_s[index]) - self._t0 + self.latency_s

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        out = []
        while self._index < len(self.recording) and self.arrival_s(self._index) <= now_s + 1e-12:
            out.append(
                ReceivedFrame(self.recording.frame(self._index), self.arrival_s(self._index))
            )
            self._index += 1
        return out


class QueueSource:
    """Frames pushed from another thread (a NatNet callback, a Zenoh subscriber), stamped with
    the client clock on arrival."""

    def __init__(self, clock: Clock, *, max_frames: int = 1024) -> None:
        self.clock = clock
        self._frames: deque[ReceivedFrame] = deque(maxlen=max_frames)
        self._lock = threading.Lock()

    def push(self, frame: ArmFrame, origin: MocapOrigin | None = None) -> None:
        received = ReceivedFrame(frame, self.clock.now_s(), origin)
        with self._lock:
            self._frames.append(received)

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        with self._lock:
            out = list(self._frames)
            self._frames.clear()
        return out
