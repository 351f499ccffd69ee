"""A FAKE OptiTrack Motive server: a test double of the other side of NatNet (tests only).

A mock is for what cannot run here: Motive (Windows, cameras, a licence) cannot run on this
machine, so this fake plays Motive's part of the protocol. Everything on our side runs for real:
the natnet 0.3.0 package's ``NatNetClient`` (its sockets, threads and parsers) and
:mod:`throwopt.services.natnet`.

It speaks **NatNet 4.0** (the version Motive 3.0 streams) in unicast over UDP, laid out as
NatNet's packets are (little-endian, packed), each after a 4-byte header ``uint16 message id,
uint16 size of the rest``:

* ``NAT_CONNECT`` (0) from a client is answered, to the address it came from, with
  ``NAT_SERVERINFO`` (1): ``sSender_Server`` = name ``char[256]``, application version
  ``uint8[4]``, NatNet version ``uint8[4]``, high-resolution clock frequency ``uint64``, data
  port ``uint16``, is-multicast ``uint8`` (0), multicast group ``uint8[4]`` (0.0.0.0).
  natnet 0.3.0 reads the first 264 bytes of it.
* ``NAT_KEEPALIVE`` (10) keeps a client subscribed; every request is counted by message id
  (:attr:`FakeMotive.requests`), none other is answered.
* ``NAT_FRAMEOFDATA`` (7) is sent to every connected client, to the address its connect came
  from (in unicast natnet 0.3.0 reads frames on its command socket; it never tells the server
  its data socket's port). The layout, NatNet 4.0 (no per-section byte counts: those are 4.1)::

      uint32 frame number
      uint32 marker set count, each: name (NUL-terminated), uint32 n, n x float32[3]
      uint32 legacy unlabeled marker count (0)
      uint32 rigid body count, each: uint32 id, float32[3] position, float32[4] qx qy qz qw,
             float32 mean marker error, uint16 params (bit 0: tracking valid)
      uint32 skeleton count (0)
      uint32 labeled marker count, each: uint32 id (body id << 16 | marker), float32[3],
             float32 size, uint16 params (bit 0 occluded, bit 2 model solved, bit 3 has model),
             float32 residual
      uint32 force plate count (0), uint32 device count (0)
      uint32 timecode, uint32 timecode sub, float64 timestamp [s], uint64 camera mid-exposure,
             uint64 data received, uint64 transmit (high-resolution clock ticks),
             uint16 params (bit 0 recording, bit 1 tracked models changed)
      int32 end-of-data tag (0)

This is the layout natnet 0.3.0 reads (it has no 4.1 precision timestamps; NatNet 4.1 adds two
``uint32`` before the suffix params, and the NatNet SDK's Python sample reads them for every 4.x
stream): the float64 timestamp the client uses comes before that difference either way.

Not modelled: NAT_REQUEST commands, model definitions (NAT_MODELDEF), skeletons, assets, force
plates and devices (sent as empty lists), other protocol versions, multicast.

Network: the socket binds 127.0.0.1 and the fake refuses to send anywhere else; no multicast.
"""

from __future__ import annotations

import logging
import socket
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType

__all__ = [
    "HIGH_RES_CLOCK_HZ",
    "LOOPBACK",
    "NATNET_VERSION",
    "NAT_CONNECT",
    "NAT_FRAMEOFDATA",
    "NAT_KEEPALIVE",
    "NAT_SERVERINFO",
    "FakeBody",
    "FakeMotive",
    "encode_frame_of_data",
    "encode_server_info",
]

logger = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_FRAMEOFDATA = 7
NAT_KEEPALIVE = 10
#: The NatNet protocol version the fake speaks, and the Motive version it claims to be.
NATNET_VERSION = (4, 0, 0, 0)
MOTIVE_VERSION = (3, 0, 1, 0)
HIGH_RES_CLOCK_HZ = 10_000_000
_MAX_PAYLOAD = 0xFFFF


@dataclass(frozen=True)
class FakeBody:
    """One rigid body as the fake streams it (in Motive's world frame).

    ``quat_xyzw`` is in NatNet's wire order. A body with ``is_tracked`` False is still sent with
    this pose (the client must not use it) and its markers flagged occluded.
    """

    id_num: int
    position_m: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    is_tracked: bool = True
    mean_error_m: float = 2e-4
    marker_offsets_m: tuple[tuple[float, float, float], ...] = (
        (0.03, 0.0, 0.0),
        (0.0, 0.03, 0.0),
        (0.0, 0.0, 0.03),
    )


def _marker_position(body: FakeBody, offset_m: Sequence[float]) -> tuple[float, ...]:
    return tuple(p + o for p, o in zip(body.position_m, offset_m, strict=True))


def _packet(message_id: int, payload: bytes) -> bytes:
    if len(payload) > _MAX_PAYLOAD:
        raise ValueError(f"NatNet payload of {len(payload)} bytes exceeds {_MAX_PAYLOAD}")
    return struct.pack("<HH", message_id, len(payload)) + payload


def encode_server_info(application_name: str = "Motive", *, data_port: int = 1511) -> bytes:
    """``NAT_SERVERINFO`` with header (NatNet 4.0 ``sSender_Server``, unicast)."""
    name = application_name.encode("utf-8")
    if len(name) > 255:
        raise ValueError(f"application name of {len(name)} bytes exceeds 255")
    payload = (
        name.ljust(256, b"\0")
        + struct.pack("<4B", *MOTIVE_VERSION)
        + struct.pack("<4B", *NATNET_VERSION)
        + struct.pack("<QHB4B", HIGH_RES_CLOCK_HZ, data_port, 0, 0, 0, 0, 0)
    )
    return _packet(NAT_SERVERINFO, payload)


def encode_frame_of_data(
    frame_number: int,
    bodies: Sequence[FakeBody],
    timestamp_s: float,
    *,
    marker_set_names: dict[int, str] | None = None,
) -> bytes:
    """``NAT_FRAMEOFDATA`` with header, NatNet 4.0 (layout in the module docstring)."""
    names = marker_set_names or {}
    parts = [struct.pack("<I", frame_number)]
    parts.append(struct.pack("<I", len(bodies)))  # one marker set per rigid body
    for body in bodies:
        parts.append(names.get(body.id_num, f"body{body.id_num}").encode("utf-8") + b"\0")
        parts.append(struct.pack("<I", len(body.marker_offsets_m)))
        for offset in body.marker_offsets_m:
            parts.append(struct.pack("<3f", *_marker_position(body, offset)))
    parts.append(struct.pack("<I", 0))  # legacy unlabeled markers
    parts.append(struct.pack("<I", len(bodies)))
    for body in bodies:
        parts.append(
            struct.pack(
                "<I3f4ffH",
                body.id_num,
                *body.position_m,
                *body.quat_xyzw,
                body.mean_error_m,
                0x01 if body.is_tracked else 0x00,
            )
        )
    parts.append(struct.pack("<I", 0))  # skeletons
    labeled = [
        (body, index, offset)
        for body in bodies
        for index, offset in enumerate(body.marker_offsets_m, start=1)
    ]
    parts.append(struct.pack("<I", len(labeled)))
    for body, index, offset in labeled:
        params = 0x0C if body.is_tracked else 0x09  # has model + model solved | occluded
        parts.append(
            struct.pack(
                "<I3ffHf",
                (body.id_num << 16) | index,
                *_marker_position(body, offset),
                0.014,
                params,
                1e-4,
            )
        )
    parts.append(struct.pack("<II", 0, 0))  # force plates, devices
    ticks = round(timestamp_s * HIGH_RES_CLOCK_HZ)
    parts.append(
        struct.pack("<IIdQQQH", 0, 0, timestamp_s, ticks, ticks + 30_000, ticks + 31_000, 0)
    )
    parts.append(struct.pack("<i", 0))  # end-of-data tag
    return _packet(NAT_FRAMEOFDATA, b"".join(parts))


BodiesAt = Callable[[int, float], Sequence[FakeBody]]


class FakeMotive:
    """The fake server on ``127.0.0.1:port`` (``port=0``: a free one, see :attr:`port`).

    A thread answers requests. :meth:`send_frame` sends one frame to every connected client;
    :meth:`start_streaming` sends ``bodies_at(frame_number, timestamp_s)`` at ``rate_hz`` from a
    second thread. Timestamps are seconds since the fake started (as Motive's are). Close it
    (or use it as a context manager): both threads are joined and the socket closed.
    """

    def __init__(self, *, port: int = 0, application_name: str = "Motive") -> None:
        self.application_name = application_name
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            self._socket.bind((LOOPBACK, port))
            self._socket.settimeout(0.02)
        except OSError:
            self._socket.close()
            raise
        self.port = int(self._socket.getsockname()[1])
        self.requests: Counter[int] = Counter()
        self.frames_sent = 0
        self.refused = 0
        self._clients: dict[tuple[str, int], float] = {}
        self._lock = threading.Lock()
        self._frame_number = 0
        self._start_s = time.monotonic()
        self._stop = threading.Event()
        self._stream_stop = threading.Event()
        self._streamer: threading.Thread | None = None
        self._server = threading.Thread(target=self._serve, name="fake-motive", daemon=True)
        self._server.start()

    # ------------------------------------------------------------------ requests
    def _send(self, data: bytes, address: tuple[str, int]) -> bool:
        if address[0] != LOOPBACK:
            self.refused += 1
            logger.error("fake Motive refuses to send to %s (127.0.0.1 only)", address)
            return False
        try:
            self._socket.sendto(data, address)
        except OSError as exc:
            logger.warning("fake Motive: send to %s failed: %s", address, exc)
            return False
        return True

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, address = self._socket.recvfrom(65536)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                if self._stop.is_set():
                    return
                raise
            if len(data) < 4:
                continue
            message_id, _size = struct.unpack_from("<HH", data)
            with self._lock:
                self.requests[message_id] += 1
            if message_id == NAT_CONNECT:
                # the reply before the client gets frames: natnet 0.3.0 reads a frame that comes
                # before it knows the server's version as a TypeError in connect() (one run of
                # the suite had the streamer send a frame between the two)
                self._send(encode_server_info(self.application_name), address)
            if message_id in (NAT_CONNECT, NAT_KEEPALIVE):
                with self._lock:
                    self._clients[address] = time.monotonic()

    @property
    def clients(self) -> list[tuple[str, int]]:
        """The addresses that connected."""
        with self._lock:
            return list(self._clients)

    # ------------------------------------------------------------------ frames
    def timestamp_s(self) -> float:
        """Seconds since the fake started."""
        return time.monotonic() - self._start_s

    def send_frame(self, bodies: Sequence[FakeBody], *, timestamp_s: float | None = None) -> int:
        """Send one frame to every client; returns its frame number."""
        with self._lock:
            self._frame_number += 1
            number = self._frame_number
            clients = list(self._clients)
        stamp_s = self.timestamp_s() if timestamp_s is None else timestamp_s
        packet = encode_frame_of_data(number, bodies, stamp_s)
        for address in clients:
            if self._send(packet, address):
                self.frames_sent += 1
        return number

    def start_streaming(self, bodies_at: BodiesAt, *, rate_hz: float = 240.0) -> None:
        """Stream ``bodies_at(frame_number, timestamp_s)`` at ``rate_hz`` [Hz] until closed."""
        if self._streamer is not None:
            raise RuntimeError("the fake is already streaming")
        period_s = 1.0 / rate_hz

        def stream() -> None:
            due_s = time.monotonic()
            while not self._stream_stop.is_set():
                with self._lock:
                    number = self._frame_number + 1
                stamp_s = self.timestamp_s()
                self.send_frame(bodies_at(number, stamp_s), timestamp_s=stamp_s)
                due_s += period_s
                self._stream_stop.wait(max(0.0, due_s - time.monotonic()))

        self._streamer = threading.Thread(target=stream, name="fake-motive-stream", daemon=True)
        self._streamer.start()

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Stop both threads (joined) and close the socket."""
        self._stream_stop.set()
        if self._streamer is not None:
            self._streamer.join(2.0)
        self._stop.set()
        self._server.join(2.0)
        self._socket.close()

    def __enter__(self) -> FakeMotive:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
