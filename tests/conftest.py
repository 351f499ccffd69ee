"""Fixtures shared by the test modules.

Every test runs under ``leak_check`` (autouse, from ``fixtures_leaks``): a python-can bus,
Zenoh session or subprocess it opened and did not close, a simulated motor thread or
``multiprocessing`` child it left running, fails it at teardown, naming each with the line that
opened it.

Tiers: ``python -m pytest -q`` runs everything; ``python -m pytest -q -m "not slow"`` leaves out
the tests marked ``slow`` (multi-process runs, long solver and closed-loop campaigns, notebooks,
lint).

Workers: the suite runs on two pytest-xdist workers (``addopts`` in ``pyproject.toml``;
``-n 0`` for one process). A module's tests stay on one worker, with its module fixtures. The
tests that run on the wall clock (a module that starts processes, opens Zenoh sessions, buses
or threads, sleeps, probes the machine's stalls, or has a test marked ``slow``) form one group,
:data:`WALL_CLOCK_GROUP`, which one worker runs in turn: two of them never compete for the two
cores, and beside one of them runs at most one lock-step test.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import can.interfaces.virtual
import pytest
from fixtures_bus import SimulatedMotorBus, open_virtual_bus, virtual_channel
from plan_double import DoubleExperiment
from service_doubles import ServedPlanner, serve_planner

from throwopt.planner import Planner
from throwopt.planner.result import Plan
from throwopt.robot.model import RobotModel, load_model

#: ``fixtures_leaks`` brings the autouse ``leak_check`` fixture; ``pytester`` its own test.
pytest_plugins = ["fixtures_leaks", "pytester"]

#: The xdist group of the tests that run on the wall clock (see the module's documentation).
WALL_CLOCK_GROUP = "wall-clock"
#: What in a test module's source makes its tests wall-clock tests.
_WALL_CLOCK_SOURCE = re.compile(
    r"zenoh|subprocess|Popen|threading|time\.sleep|StallProbe|service_doubles|fixtures_bus"
    r"|simulated_motor_bus|open_bus|planner_service|chromium|browser"
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Each test's xdist group: :data:`WALL_CLOCK_GROUP` for a wall-clock module's tests, else
    its module (``--dist loadgroup`` then keeps a module on one worker)."""
    wall_clock: dict[Path, bool] = {}
    for item in items:  # a module is wall-clock if its source says so or any test is slow
        path = item.path
        if path not in wall_clock:
            wall_clock[path] = bool(_WALL_CLOCK_SOURCE.search(path.read_text(encoding="utf-8")))
        wall_clock[path] |= item.get_closest_marker("slow") is not None
    for item in items:
        path = item.path
        item.add_marker(
            pytest.mark.xdist_group(WALL_CLOCK_GROUP if wall_clock[path] else path.stem)
        )


OpenBus = Callable[[], can.BusABC]
OpenSimulatedMotorBus = Callable[..., SimulatedMotorBus]


@pytest.fixture(scope="module")
def model() -> RobotModel:
    """The agile arm, loaded once per test module."""
    return load_model()


@pytest.fixture(scope="session")
def double_experiment() -> DoubleExperiment:
    """Two synthetic operators (seed 8302) through both modes in lock step, planned by the plan
    double (``plan_double``: its plans do not aim, ``NOT_AIMED_CHECK``), 2 ms planning latency.
    Run once per session: the lock-step simulator dominates the suite's time, and the tests that
    read this run (the experiment's counts, the report, trials left out beside a thrown one)
    only read it."""
    from plan_double import NOT_AIMED_CHECK, make_double_plan

    from throwopt.experiment.evaluate import run_experiment
    from throwopt.experiment.trials import synthetic_trials
    from throwopt.teleop.config import ClientConfig

    model = load_model()
    served: list[Plan] = []

    def solve(request: Any, deadline_s: float) -> Plan:
        plan = make_double_plan(model, request)
        served.append(plan)
        return plan

    experiment = run_experiment(
        synthetic_trials(2, seed=8302),
        model=model,
        solve=solve,
        planner_latency_s=0.002,
        config=ClientConfig(plan_check=NOT_AIMED_CHECK),
    )
    return DoubleExperiment(model, experiment, tuple(served))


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
    """Opens python-can virtual buses on one fresh channel; at teardown shuts them down and checks
    that every one had been and that the channel is gone from python-can's registry (a motor
    thread left running is ``leak_check``'s)."""
    channel = virtual_channel(request.node.module.__name__)
    opened: list[can.BusABC] = []

    def factory() -> can.BusABC:
        bus = open_virtual_bus(channel)
        opened.append(bus)
        return bus

    yield factory
    leaked = [bus for bus in opened if not bus._is_shutdown]
    for bus in opened:
        bus.shutdown()
    assert not leaked, f"{len(leaked)} bus(es) on {channel} were not shut down by the test"
    assert channel not in can.interfaces.virtual.channels, f"{channel} still has receivers"


@pytest.fixture
def simulated_motor_bus() -> Iterator[OpenSimulatedMotorBus]:
    """Opens :class:`fixtures_bus.SimulatedMotorBus` es: ``simulated_motor_bus(physics, **options)``
    (``options`` as ``SimulatedMotors``'); each is closed at teardown (motors stopped, both buses
    shut down)."""
    opened: list[SimulatedMotorBus] = []

    def factory(physics: Any, **options: Any) -> SimulatedMotorBus:
        rig = SimulatedMotorBus(physics, **options)
        opened.append(rig)
        return rig

    yield factory
    for rig in opened:
        rig.close()


@pytest.fixture
def planner_service() -> Iterator[ServedPlanner]:
    """``throwopt serve planner`` with the fake planner (``service_doubles.FakePlanner``) as a
    process on a free loopback port, answering, and a client session connected to it; the
    session is closed and the process killed at teardown."""
    with serve_planner() as served:
        yield served
