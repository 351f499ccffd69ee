"""Simulated AK80 motors on a python-can ``virtual`` bus: the ``simulated_motor_bus`` fixture
(``conftest.py``) and helpers that cannot take a fixture use :class:`SimulatedMotorBus`."""

from __future__ import annotations

import uuid
from typing import Any

import can

from throwopt.sim.motors import SimulatedMotors


def virtual_channel(name: str) -> str:
    """A python-can virtual channel name no other test uses: ``throwopt-<name>-<uuid>``."""
    return f"throwopt-{name}-{uuid.uuid4().hex}"


def open_virtual_bus(channel: str) -> can.BusABC:
    """A python-can virtual bus on ``channel`` that does not hear its own frames."""
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


class SimulatedMotorBus:
    """``SimulatedMotors`` answering for ``physics`` on a fresh virtual channel, and the host's
    bus on that channel (where the driver goes).

    ``options`` go to ``SimulatedMotors`` (``can_ids``, ``models``, ``reply_dlc``...). The motors
    are polled by the test (lock-step) until it calls ``motors.start()``. :meth:`close` (or the
    end of a ``with`` block) stops their thread and shuts both buses down.

    Attributes:
        channel: The virtual channel's name.
        host_bus: The driver's bus.
        motor_bus: The bus the motors answer on.
        motors: The simulated motors.
    """

    def __init__(self, physics: Any, *, name: str = "motors", **options: Any) -> None:
        self.channel = virtual_channel(name)
        self.motor_bus = open_virtual_bus(self.channel)
        try:
            self.host_bus = open_virtual_bus(self.channel)
            try:
                self.motors = SimulatedMotors(self.motor_bus, physics, **options)
            except BaseException:
                self.host_bus.shutdown()
                raise
        except BaseException:
            self.motor_bus.shutdown()
            raise

    def close(self) -> None:
        """Stop the motors' thread (re-raising a failure of it), shut both buses down."""
        try:
            self.motors.stop()
        finally:
            self.host_bus.shutdown()
            self.motor_bus.shutdown()

    def __enter__(self) -> SimulatedMotorBus:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
