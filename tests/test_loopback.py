"""throwopt.sim.loopback: the loopback TCP CAN bus, hub and peers on 127.0.0.1, like a CAN bus."""

from __future__ import annotations

import importlib
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from service_doubles import free_port

from throwopt.sim.loopback import LoopbackBus, LoopbackBusError, parse_channel


def _recv_within(bus: can.BusABC, deadline_s: float = 2.0) -> can.Message:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        message = bus.recv(timeout=0.05)
        if message is not None:
            return message
    pytest.fail(f"no frame on {bus.channel_info} within {deadline_s} s")


@pytest.fixture
def hub() -> Iterator[LoopbackBus]:
    bus = LoopbackBus("tcp:127.0.0.1:0", listen=True)
    yield bus
    bus.shutdown()


FRAMES = [
    can.Message(arbitration_id=0x1, data=bytes(range(8)), is_extended_id=False),
    can.Message(arbitration_id=0x1ABCDEF, data=b"\x01\x02", is_extended_id=True),
    can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
    can.Message(arbitration_id=0x12, dlc=3, is_remote_frame=True, is_extended_id=False),
]


def test_frames_cross_between_hub_and_peers_like_a_bus(hub: LoopbackBus) -> None:
    assert hub.port > 0 and hub.channel == f"tcp:127.0.0.1:{hub.port}"
    with LoopbackBus(hub.channel) as one, LoopbackBus(hub.channel) as two:
        deadline = time.monotonic() + 2.0
        while hub.peer_count < 2 and time.monotonic() < deadline:
            hub.recv(timeout=0.01)  # the hub accepts as it receives
        assert hub.peer_count == 2
        for frame in FRAMES:
            one.send(frame)
            for receiver in (hub, two):  # everyone but the sender hears it
                got = _recv_within(receiver)
                assert got.arbitration_id == frame.arbitration_id
                assert got.is_extended_id == frame.is_extended_id
                assert got.is_remote_frame == frame.is_remote_frame
                assert got.dlc == frame.dlc
                if not frame.is_remote_frame:
                    assert bytes(got.data) == bytes(frame.data)
        assert one.recv(timeout=0.05) is None  # no echo of its own frames
        hub.send(FRAMES[0])
        assert bytes(_recv_within(one).data) == bytes(FRAMES[0].data)
        assert bytes(_recv_within(two).data) == bytes(FRAMES[0].data)
    # the peers went away: the hub notices on its next receive
    deadline = time.monotonic() + 2.0
    while hub.peer_count and time.monotonic() < deadline:
        hub.recv(timeout=0.01)
    assert hub.peer_count == 0


def test_only_loopback_and_classic_frames(hub: LoopbackBus) -> None:
    assert parse_channel("tcp:127.0.0.1:5000") == ("127.0.0.1", 5000)
    for bad, match in (
        ("tcp:0.0.0.0:5000", "only 127.0.0.1"),
        ("tcp:192.168.1.2:5000", "only 127.0.0.1"),
        ("udp:127.0.0.1:5000", "tcp:127.0.0.1:PORT"),
        ("tcp:127.0.0.1:x", "not an integer"),
        ("tcp:127.0.0.1:70000", "outside"),
        ("can0", "tcp:127.0.0.1:PORT"),
    ):
        with pytest.raises(LoopbackBusError, match=match):
            LoopbackBus(bad)
    with pytest.raises(LoopbackBusError, match="port > 0"):
        LoopbackBus("tcp:127.0.0.1:0")
    with pytest.raises(LoopbackBusError, match="no loopback CAN hub"):
        LoopbackBus(f"tcp:127.0.0.1:{free_port()}", connect_timeout_s=0.1)
    with LoopbackBus(hub.channel) as peer:
        with pytest.raises(LoopbackBusError, match="classic CAN"):
            peer.send(can.Message(arbitration_id=1, data=bytes(12), is_fd=True))
    closed = LoopbackBus(hub.channel)
    closed.shutdown()
    with pytest.raises(LoopbackBusError, match="shut down"):
        closed.send(FRAMES[0])


def test_the_can_interface_entry_point_names_the_bus() -> None:
    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    target = pyproject["project"]["entry-points"]["can.interface"]["throwopt_loopback"]
    module, _, name = target.partition(":")
    assert getattr(importlib.import_module(module), name) is LoopbackBus, target
