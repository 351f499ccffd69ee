"""Fixtures shared by the test modules."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable, Iterator

import can
import can.interfaces.virtual
import pytest

from throwopt.planner import Planner
from throwopt.robot.model import RobotModel, load_model

OpenBus = Callable[[], can.BusABC]


@pytest.fixture(scope="module")
def model() -> RobotModel:
    """The agile arm, loaded once per test module."""
    return load_model()


@pytest.fixture(scope="module")
def planner(model: RobotModel) -> Planner:
    """The planner users get (``default_planner``: envelope and warm-start tables), warmed up,
    one per test module (its last plans are warm starts: modules do not share it)."""
    from throwopt.planner.factory import default_planner

    planner = default_planner(model)
    planner.warm_up()
    return planner


@pytest.fixture
def open_bus(request: pytest.FixtureRequest) -> Iterator[OpenBus]:
    """Opens python-can virtual buses on one fresh channel; at teardown checks that every one is
    shut down, that the channel is gone from python-can's registry and that no motor thread is
    left."""
    channel = f"throwopt-{request.node.module.__name__}-{uuid.uuid4().hex}"
    opened: list[can.BusABC] = []

    def factory() -> can.BusABC:
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        opened.append(bus)
        return bus

    yield factory
    leaked = [bus for bus in opened if not bus._is_shutdown]
    for bus in opened:
        bus.shutdown()
    assert not leaked, f"{len(leaked)} bus(es) on {channel} were not shut down by the test"
    assert channel not in can.interfaces.virtual.channels, f"{channel} still has receivers"
    threads = [t.name for t in threading.enumerate() if t.name.startswith("SimulatedMotors")]
    assert not threads, f"motor threads left running: {threads}"
