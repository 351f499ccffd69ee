"""A python-can bus that carries classic CAN frames between processes over TCP on 127.0.0.1.

python-can 4.6 has no built-in interface that crosses processes on loopback without root:
``virtual`` is in-process only, ``udp_multicast`` is multicast (not allowed on this machine),
``socketcand`` needs the socketcand daemon on a SocketCAN device (``vcan`` needs root), and the
known TCP bridges (python-can-remote, virtualcan) are external packages. So :class:`LoopbackBus`
is a small python-can :class:`can.BusABC` over TCP on 127.0.0.1 only:

- one bus *listens* (``listen=True``, the hub; the simulator's side) and any number of buses
  *connect* to it (``channel="tcp:127.0.0.1:PORT"``); like a CAN bus, a frame sent by one
  participant reaches every other one (the hub relays between its peers as it receives);
- classic CAN frames only (11/29-bit id, remote, error flags, 0..8 data bytes), each a fixed
  22-byte record ``<d I B B 8s>`` (timestamp, arbitration id, flags, dlc, data); ``TCP_NODELAY``;
- any host other than ``127.0.0.1`` is refused: it cannot reach a real network, and the
  interface has its own name, so nothing configured for real hardware (``socketcan``,
  ``pcan``...) can end up on the simulator or the other way round. python-can finds it as the
  interface ``throwopt_loopback`` (the ``can.interface`` entry point in pyproject.toml); or
  build it directly.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import struct
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Final

import can

from throwopt.errors import ThrowoptError

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["LOOPBACK_HOST", "LoopbackBus", "LoopbackBusError", "parse_channel"]

#: The only host a :class:`LoopbackBus` binds or connects to.
LOOPBACK_HOST: Final = "127.0.0.1"
_RECORD: Final = struct.Struct("<dIBB8s")
_EXTENDED, _REMOTE, _ERROR = 1, 2, 4


class LoopbackBusError(ThrowoptError, can.CanOperationError):
    """A :class:`LoopbackBus` was misconfigured or lost its connection."""


def parse_channel(channel: str) -> tuple[str, int]:
    """``"tcp:127.0.0.1:PORT"`` -> ``("127.0.0.1", PORT)``; anything else raises
    :class:`LoopbackBusError` (only the loopback host is allowed; port 0..65535)."""
    parts = str(channel).split(":")
    if len(parts) != 3 or parts[0] != "tcp":
        raise LoopbackBusError(f"channel={channel!r} must read 'tcp:127.0.0.1:PORT'")
    host, port_text = parts[1], parts[2]
    if host != LOOPBACK_HOST:
        raise LoopbackBusError(
            f"channel={channel!r}: host {host!r} refused, only {LOOPBACK_HOST} is allowed"
        )
    try:
        port = int(port_text)
    except ValueError:
        raise LoopbackBusError(
            f"channel={channel!r}: port {port_text!r} is not an integer"
        ) from None
    if not 0 <= port <= 65535:
        raise LoopbackBusError(f"channel={channel!r}: port {port} is outside 0..65535")
    return host, port


def _encode(message: can.Message) -> bytes:
    if message.is_fd or message.dlc > 8 or len(message.data) > 8:
        raise LoopbackBusError(
            f"id 0x{message.arbitration_id:x}: only classic CAN frames (<= 8 bytes) are carried"
        )
    flags = (
        (_EXTENDED if message.is_extended_id else 0)
        | (_REMOTE if message.is_remote_frame else 0)
        | (_ERROR if message.is_error_frame else 0)
    )
    data = bytes(message.data)
    return _RECORD.pack(
        float(message.timestamp or time.time()), message.arbitration_id, flags, message.dlc, data
    )


def _decode(record: bytes, channel: str) -> can.Message:
    timestamp, arbitration_id, flags, dlc, data = _RECORD.unpack(record)
    is_remote = bool(flags & _REMOTE)
    return can.Message(
        timestamp=timestamp,
        arbitration_id=arbitration_id,
        is_extended_id=bool(flags & _EXTENDED),
        is_remote_frame=is_remote,
        is_error_frame=bool(flags & _ERROR),
        dlc=dlc,
        data=None if is_remote else data[:dlc],
        channel=channel,
        is_rx=True,
    )


@dataclass(slots=True)
class _Peer:
    sock: socket.socket
    buffer: bytearray = field(default_factory=bytearray)


class LoopbackBus(can.BusABC):
    """Classic CAN frames between processes over TCP on 127.0.0.1 (see the module docstring).

    Args:
        channel: ``"tcp:127.0.0.1:PORT"``. With ``listen=True`` PORT may be 0 (a free port is
            picked: read :attr:`channel` or :attr:`port` afterwards).
        listen: Be the hub that the other participants connect to.
        connect_timeout_s: How long a connecting bus tries to reach the hub [s].
        receive_own_messages: Also receive the frames this bus sends.

    Not thread-safe for concurrent ``recv`` calls from several threads (python-can buses
    rarely are); one sending and one receiving thread is fine.
    """

    def __init__(
        self,
        channel: str,
        *,
        listen: bool = False,
        connect_timeout_s: float = 5.0,
        receive_own_messages: bool = False,
        **kwargs: Any,
    ) -> None:
        host, port = parse_channel(channel)
        if not listen and port == 0:
            raise LoopbackBusError(f"channel={channel!r}: a connecting bus needs a port > 0")
        self._listener: socket.socket | None = None
        self._peers: list[_Peer] = []
        self._inbox: deque[can.Message] = deque()
        self._receive_own = bool(receive_own_messages)
        if listen:
            server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                server.bind((host, port))
                server.listen(8)
            except OSError as exc:
                server.close()
                raise LoopbackBusError(f"cannot listen on {host}:{port}: {exc}") from exc
            server.setblocking(False)
            self._listener = server
            port = int(server.getsockname()[1])
        else:
            self._peers.append(_Peer(self._connect(host, port, connect_timeout_s)))
        self.port = port
        self.is_listening = bool(listen)
        self.channel_info = f"throwopt loopback tcp:{host}:{port} ({'hub' if listen else 'peer'})"
        super().__init__(channel=f"tcp:{host}:{port}", **kwargs)
        self.channel = f"tcp:{host}:{port}"

    @staticmethod
    def _connect(host: str, port: int, timeout_s: float) -> socket.socket:
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            try:
                sock = socket.create_connection((host, port), timeout=max(0.05, timeout_s))
            except OSError as exc:
                if time.monotonic() >= deadline:
                    raise LoopbackBusError(
                        f"no loopback CAN hub on {host}:{port} within {timeout_s} s: {exc}"
                    ) from exc
                time.sleep(0.01)  # retrying a connection, not synchronising on time
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(True)
            sock.settimeout(None)
            return sock

    @property
    def peer_count(self) -> int:
        """Connected participants (the hub for a peer; the peers for the hub)."""
        return len(self._peers)

    # ------------------------------------------------------------------ python-can
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._is_shutdown:
            raise LoopbackBusError(f"{self.channel}: send on a bus that was shut down")
        record = _encode(msg)
        if not self.is_listening and not self._peers:
            raise LoopbackBusError(f"{self.channel}: the connection to the hub is closed")
        self._write(record, skip=None)
        if self._receive_own:
            self._inbox.append(_decode(record, self.channel))

    def _write(self, record: bytes, skip: _Peer | None) -> None:
        for peer in list(self._peers):
            if peer is skip:
                continue
            try:
                peer.sock.sendall(record)
            except OSError as exc:
                logger.info("%s: peer gone (%s)", self.channel, exc)
                self._drop(peer)

    def _drop(self, peer: _Peer) -> None:
        with contextlib.suppress(ValueError):
            self._peers.remove(peer)
        with contextlib.suppress(OSError):
            peer.sock.close()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._inbox:
            waiting = [p.sock for p in self._peers]
            if self._listener is not None:
                waiting.append(self._listener)
            if not waiting:
                return None, False
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            readable, _, _ = select.select(waiting, [], [], remaining)
            if not readable:
                return None, False
            for sock in readable:
                if sock is self._listener:
                    self._accept()
                else:
                    self._read(next(p for p in self._peers if p.sock is sock))
            if deadline is not None and time.monotonic() >= deadline and not self._inbox:
                return None, False
        return self._inbox.popleft(), False

    def _accept(self) -> None:
        if self._listener is None:
            return
        with contextlib.suppress(BlockingIOError):
            sock, _ = self._listener.accept()
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(True)
            self._peers.append(_Peer(sock))

    def _read(self, peer: _Peer) -> None:
        try:
            chunk = peer.sock.recv(65536)
        except OSError as exc:
            logger.info("%s: connection lost (%s)", self.channel, exc)
            chunk = b""
        if not chunk:
            self._drop(peer)
            return
        peer.buffer += chunk
        size = _RECORD.size
        whole = len(peer.buffer) // size * size
        for start in range(0, whole, size):
            record = bytes(peer.buffer[start : start + size])
            self._inbox.append(_decode(record, self.channel))
            if self.is_listening and len(self._peers) > 1:
                self._write(record, skip=peer)  # a bus: every other participant hears it
        del peer.buffer[:whole]

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        for peer in list(self._peers):
            self._drop(peer)
        if self._listener is not None:
            with contextlib.suppress(OSError):
                self._listener.close()
            self._listener = None
        super().shutdown()
