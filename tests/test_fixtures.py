"""The shared fixtures themselves: the leak check fails a test that leaks (and only then), the
simulated motors answer on their bus, the planner service answers, the CLI runs as a process."""

from __future__ import annotations

import socket
import subprocess
import sys

import can
import can.interfaces.virtual
import numpy as np
import pytest
from fixtures_bus import SimulatedMotorBus, open_virtual_bus, virtual_channel
from fixtures_leaks import LeakCheck
from service_doubles import SERVED_REQUEST, free_port, run_cli, session

from throwopt.motors.driver import AK80Driver
from throwopt.net.planclient import ZenohPlanner
from throwopt.planner.result import PlanStatus
from throwopt.sim.physics import ArmSimulator

Q0 = [0.2, 0.1, -0.1, 0.6]
P_LSB = 25.0 / 65535


def test_the_autouse_check_records_what_this_test_opens(leak_check: LeakCheck) -> None:
    before = len(leak_check.opened)
    bus = open_virtual_bus(virtual_channel("fixtures"))
    bus.shutdown()
    assert [o.kind for o in leak_check.opened[before:]] == ["can bus"]
    assert leak_check.opened[-1].resource is bus
    assert "test_fixtures.py" in leak_check.opened[-1].opened_at


def test_a_leaked_bus_session_and_process_are_named_then_closed() -> None:
    with LeakCheck() as check:
        bus = open_virtual_bus(virtual_channel("fixtures-leak"))
        zsession = session(listen=[f"tcp/127.0.0.1:{free_port()}"])
        process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    leaks = check.leaks()
    assert len(leaks) == 3, leaks
    assert leaks[0].startswith("can bus VirtualBus on ") and "test_fixtures.py:" in leaks[0]
    assert leaks[1].startswith("zenoh session ") and "in test_a_leaked_bus" in leaks[1]
    assert leaks[2].startswith(f"subprocess pid {process.pid}: ")
    assert check.close_leaks() == leaks
    assert bus._is_shutdown and zsession.is_closed() and process.returncode is not None
    assert check.leaks() == []


def test_a_left_motor_thread_is_named(model) -> None:
    with LeakCheck() as check:
        with SimulatedMotorBus(ArmSimulator(model, Q0, with_ball=False)) as rig:
            rig.motors.start()
            threads = [leak for leak in check.leaks() if leak.startswith("simulated motor")]
            assert threads == [
                f"simulated motor thread SimulatedMotors{rig.motors.can_ids} still running"
            ]
    assert check.leaks() == []


def test_what_is_closed_in_time_is_no_leak() -> None:
    with LeakCheck() as check:
        with open_virtual_bus(virtual_channel("fixtures-closed")):
            pass
        session(listen=[f"tcp/127.0.0.1:{free_port()}"]).close()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
    assert len(check.opened) == 3
    assert check.leaks() == []


def test_nested_checks_restore_what_they_wrapped() -> None:
    init, popen_init = can.BusABC.__init__, subprocess.Popen.__init__
    with LeakCheck(), LeakCheck():
        assert can.BusABC.__init__ is not init
    assert can.BusABC.__init__ is init and subprocess.Popen.__init__ is popen_init


LEAKY_TESTS = """
import can

def test_leaks_a_bus():
    can.Bus(interface="virtual", channel="{channel}")

def test_closes_its_bus():
    can.Bus(interface="virtual", channel="{channel}").shutdown()
"""
LEAKING_LINE = (
    LEAKY_TESTS.strip().splitlines().index('    can.Bus(interface="virtual", channel="{channel}")')
    + 1
)


def test_a_test_that_leaks_a_bus_fails_and_names_it(pytester: pytest.Pytester) -> None:
    pytester.makeconftest('pytest_plugins = ["fixtures_leaks"]\n')
    channel = virtual_channel("pytester")
    pytester.makepyfile(test_leaky=LEAKY_TESTS.format(channel=channel))
    # (fixtures_leaks is imported already: the sub-run cannot rewrite its asserts, nor need to)
    result = pytester.runpytest_inprocess(
        "-p", "no:cacheprovider", "-W", "ignore::pytest.PytestAssertRewriteWarning"
    )
    result.assert_outcomes(passed=2, errors=1)
    result.stdout.fnmatch_lines(
        [
            "*test_leaky.py::test_leaks_a_bus left 1 open:",
            f"*can bus VirtualBus on 'Virtual bus channel {channel}', "
            f"opened at test_leaky.py:{LEAKING_LINE} in test_leaks_a_bus",
        ]
    )
    assert channel not in can.interfaces.virtual.channels  # the check shut it down


def test_simulated_motors_answer_the_driver_on_their_bus(model, simulated_motor_bus) -> None:
    rig = simulated_motor_bus(
        ArmSimulator(model, Q0, with_ball=False), can_ids=model.arm.can_ids, models=model.actuators
    )
    driver = AK80Driver.for_robot(rig.host_bus, model)
    with rig.motors:
        replies = driver.enter_motor_mode()
        driver.exit_motor_mode()
    assert [r.motor_id for r in replies] == list(model.arm.can_ids)
    np.testing.assert_allclose([r.position_rad for r in replies], Q0, rtol=0, atol=P_LSB)
    assert not rig.motors.is_running


@pytest.mark.slow
def test_the_planner_service_answers(planner_service) -> None:
    plan = ZenohPlanner(planner_service.session, timeout_s=1.0).plan(SERVED_REQUEST)
    assert plan.status is PlanStatus.OK and plan.solver == "fake"
    assert planner_service.process.process.poll() is None
    assert planner_service.process.wait_event("ready", 1.0)["event"] == "ready"


def test_free_ports_are_free_and_not_handed_out_twice() -> None:
    ports = [free_port() for _ in range(20)]
    assert len(set(ports)) == 20
    for port in ports[:3]:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.bind(("127.0.0.1", port))
    udp = free_port(socket.SOCK_DGRAM)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", udp))


@pytest.mark.slow
def test_run_cli_gives_the_exit_code_and_output() -> None:
    usage = run_cli(["--help"], timeout_s=60.0)
    assert usage.returncode == 0 and usage.stdout.startswith("usage: throwopt"), usage
    refused = run_cli(["no-such-command"], timeout_s=60.0)
    assert refused.returncode == 2 and "invalid choice: 'no-such-command'" in refused.stderr
    with pytest.raises(AssertionError, match=r"did not end within 0.01 s"):
        run_cli(["--help"], timeout_s=0.01)
