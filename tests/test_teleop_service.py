"""The headless teleop client: planner killed and restarted (multi-process), motor faults."""

from __future__ import annotations

import json
import logging
import threading
import uuid

import numpy as np
import pytest
from service_doubles import ServiceProcess, endpoint, free_port, planner_process, poll, session

from throwopt.motors.driver import AK80Driver
from throwopt.net.transport import status_key, telemetry_key
from throwopt.net.wire import decode_status, decode_telemetry
from throwopt.robot.model import load_model
from throwopt.services.arm import SimulatedArm
from throwopt.services.mocap import synthetic_recording
from throwopt.services.telemetry import TelemetryPublisher
from throwopt.services.teleop import TeleopService, build_client
from throwopt.sim.motors import SimulatedMotors
from throwopt.sim.physics import ArmSimulator
from throwopt.teleop.clock import MonotonicClock
from throwopt.teleop.config import ClientConfig, FaultPolicy
from throwopt.teleop.source import RecordingSource

pytestmark = pytest.mark.timeout(150)


class Telemetry:
    """Collects one client's telemetry and status from a loopback session."""

    def __init__(self, zsession, name: str) -> None:
        self.samples: list = []
        self.statuses: list[dict] = []
        self.lock = threading.Lock()
        self._subs = [
            zsession.declare_subscriber(telemetry_key(name), self._on_tick),
            zsession.declare_subscriber(status_key(name), self._on_status),
        ]

    def _on_tick(self, sample) -> None:
        with self.lock:
            self.samples.append(decode_telemetry(sample.payload.to_bytes()))

    def _on_status(self, sample) -> None:
        with self.lock:
            self.statuses.append(decode_status(sample.payload.to_bytes()))

    def index_of(self, prefix: str, start: int = 0) -> int | None:
        with self.lock:
            for index in range(start, len(self.samples)):
                if any(e.startswith(prefix) for e in self.samples[index].events):
                    return index
        return None

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


@pytest.mark.slow
def test_planner_killed_mid_run_client_stays_manual_and_uses_it_again_when_back():
    planner_port, teleop_port = free_port(), free_port()
    name = f"teleop-test-{uuid.uuid4().hex[:6]}"
    planner = planner_process(planner_port)
    planner.wait_event("ready", 60.0)
    teleop = ServiceProcess(
        [
            "teleop",
            "--source",
            "synthetic",
            "--seed",
            "3",
            "--duration",
            "60",
            "--connect",
            endpoint(planner_port),
            "--listen",
            endpoint(teleop_port),
            "--name",
            name,
            # every plan reply here is a throw's first plan: a re-plan's reply would mean a
            # plan still running when the planner is killed (it would run on, as it should)
            "--no-replan",
        ]
    )
    zsession = session(connect=[endpoint(teleop_port)])
    telemetry = Telemetry(zsession, name)
    try:
        teleop.wait_event("ready", 60.0)
        first = poll(lambda: telemetry.index_of("plan_reply:"), timeout_s=25.0)
        assert first is not None, "no plan reply while the planner was up"
        planner.kill()
        dead_from = len(telemetry.samples)
        missed = poll(lambda: telemetry.index_of("plan_no_reply", dead_from), timeout_s=25.0)
        assert missed is not None, "no throw was planned while the planner was down"
        with telemetry.lock:
            while_dead = telemetry.samples[dead_from : missed + 50]
        assert while_dead and all(s.alpha == 0.0 for s in while_dead), "left manual control"
        assert all(s.mode != "safe" for s in while_dead)
        planner = planner_process(planner_port)
        planner.wait_event("ready", 60.0)
        back_from = len(telemetry.samples)
        again = poll(lambda: telemetry.index_of("plan_reply:", back_from), timeout_s=25.0)
        assert again is not None, "the client never used the restarted planner"
        assert teleop.terminate() == 0
        stopped = teleop.wait_event("stopped", 10.0)
        counters = stopped["counters"]
        assert counters["motor_faults"] == 0 and counters["plans_requested"] >= 3
        assert counters["replans_requested"] == 0  # --no-replan
        print(
            f"teleop counters {counters}, late ticks {stopped['late_ticks']} of {stopped['ticks']}"
        )
    finally:
        telemetry.close()
        zsession.close()
        teleop.kill()
        planner.kill()


@pytest.mark.parametrize("fault", ["silent", "error"])
@pytest.mark.parametrize("policy", [FaultPolicy.HOLD, FaultPolicy.EXIT])
@pytest.mark.slow
def test_motor_fault_brings_the_client_to_its_safe_state(
    fault, policy, caplog, simulated_motor_bus
):
    caplog.set_level(logging.ERROR, logger="throwopt.teleop.client")
    model = load_model()
    port = free_port()
    service_session = session(listen=[endpoint(port)])
    observer = session(connect=[endpoint(port)])
    name = f"fault-{fault}-{policy.value}"
    telemetry = Telemetry(observer, name)
    publisher = TelemetryPublisher(service_session, name)
    try:
        clock = MonotonicClock()
        q0 = np.clip(np.zeros(4), model.min_q_rad, model.max_q_rad)
        simulator = ArmSimulator(model, q0, with_ball=True)
        rig = simulated_motor_bus(
            simulator,
            name="teleop",
            can_ids=model.arm.can_ids,
            models=[a or "AK80-9" for a in model.actuators],
        )
        motors = rig.motors
        arm = SimulatedArm(AK80Driver.for_robot(rig.host_bus, model), motors, simulator, clock)
        arm.enter_motor_mode()
        # longer than the test under load: the status must say mocap ok while it checks
        recording = synthetic_recording(1, 10.0)
        client = build_client(
            model,
            source=RecordingSource(recording, start_s=clock.now_s()),
            motors=arm,
            clock=clock,
            planner=None,
            publisher=publisher,
            mode="manual",
            fault_policy=policy,
            initial_q_rad=q0,
        )
        service = TeleopService(client, publisher, clock)
        stop = threading.Event()
        thread = threading.Thread(target=service.run, kwargs={"duration_s": 10.0, "stop": stop})
        thread.start()
        try:
            assert poll(lambda: len(telemetry.samples) > 30, timeout_s=10.0), "no telemetry"
            assert not client.is_safe_state
            if fault == "silent":
                motors.set_silent(3)
            else:
                motors.set_error(2, 1)
            safe = poll(
                lambda: [s for s in telemetry.statuses if s["state"] == "safe"], timeout_s=5.0
            )
            assert safe, "no 'safe' status published"
            assert safe[0]["policy"] == policy.value
            assert "motor" in safe[0]["fault"].lower() or "error" in safe[0]["fault"].lower()
            assert client.is_safe_state
            after = poll(lambda: [s for s in telemetry.samples if s.mode == "safe"], timeout_s=2.0)
            assert after and any("fault" in s.events for s in after)
            # the status is said again (a monitor that joins later learns it), not only once
            again = poll(
                lambda: [s for s in telemetry.statuses if s["state"] == "safe"][1:], timeout_s=5.0
            )
            assert again and again[0]["fault"] == safe[0]["fault"]
            assert again[0]["fault_t_s"] == safe[0]["fault_t_s"] and again[0]["mocap"] == "ok"
            assert again[0]["t_s"] >= safe[0]["t_s"] + 0.9  # every second (status_interval_s)
        finally:
            stop.set()
            thread.join(10.0)
        assert not thread.is_alive()
        assert any("motor fault" in r.getMessage() for r in caplog.records)
        with telemetry.lock:
            safe_ticks = [s for s in telemetry.samples if s.mode == "safe"]
        if policy is FaultPolicy.EXIT:
            assert not motors.is_in_motor_mode(1), "EXIT policy must take the motors out"
            # nothing is commanded: no position, no alpha
            assert all(np.all(np.isnan(s.q_cmd_rad)) and np.isnan(s.alpha) for s in safe_ticks)
        else:
            held = motors.held_command(1)
            assert held.kp > 0.0, "HOLD policy must keep holding the healthy motors"
            # the telemetry shows the position held (it showed null), and no plan's share
            assert all(s.alpha == 0.0 for s in safe_ticks)
            assert all(s.q_cmd_rad == safe_ticks[0].q_cmd_rad for s in safe_ticks)
            assert safe_ticks[0].q_cmd_rad[0] == pytest.approx(held.p_rad, abs=1e-3)
        stopped = poll(
            lambda: [s for s in telemetry.statuses if s["state"] == "stopped"], timeout_s=5.0
        )
        assert stopped and stopped[0]["is_safe_state"] is True
        assert stopped[0]["counters"]["motor_faults"] == 1
    finally:
        telemetry.close()
        publisher.close()
        observer.close()
        service_session.close()


def _teleop_args(*extra: str) -> list[str]:
    port = free_port()
    return [
        "teleop",
        "--mode",
        "manual",
        "--listen",
        endpoint(port),
        "--connect",
        endpoint(free_port()),
        "--name",
        f"t-{uuid.uuid4().hex[:8]}",
        *extra,
    ]


def test_an_error_in_the_loop_still_takes_the_motors_out_of_motor_mode(monkeypatch) -> None:
    """Whatever stops the client after the motors went into motor mode, they do not keep the
    last command: the program's way out sends "exit motor mode" (before it, only a normal end
    did)."""
    import throwopt.sim.motors
    from throwopt.cli import build_parser
    from throwopt.services import teleop as teleop_service

    made: list[SimulatedMotors] = []

    class Recorded(SimulatedMotors):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    original = teleop_service.TeleopService.run

    def fails_later(self, *, duration_s, stop=None):
        original(self, duration_s=0.3, stop=stop)
        assert all(made[0].is_in_motor_mode(i) for i in (1, 2, 3, 4))
        raise RuntimeError("a bug in the loop")

    monkeypatch.setattr(throwopt.sim.motors, "SimulatedMotors", Recorded)
    monkeypatch.setattr(teleop_service.TeleopService, "run", fails_later)
    args = build_parser().parse_args(_teleop_args("--duration", "5"))
    with pytest.raises(RuntimeError, match="a bug in the loop"):
        teleop_service.run(args)
    assert len(made) == 1
    assert not any(made[0].is_in_motor_mode(i) for i in (1, 2, 3, 4))


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (("--deadline-ms", "1e9"), "--deadline-ms"),  # its start-state prediction would spin
        (("--deadline-ms", "nan"), "--deadline-ms"),
        (("--duration", "inf"), "--duration"),
        (("--seed", "-1"), "--seed"),
        (("--max-speed-mps", "0"), "--max-speed-mps"),
        (("--summary-json", "/"), "--summary-json"),
        (("--can-interface", "no_such_interface"), "cannot open the CAN bus"),
    ],
)
def test_bad_options_are_refused_with_what_is_wrong(extra, words, capsys) -> None:
    from throwopt.cli import main

    try:
        code = main(_teleop_args("--duration", "0.5", *extra))
    except SystemExit as exc:  # argparse's own refusal
        code = exc.code
    assert code == 2
    assert words in capsys.readouterr().err


@pytest.mark.slow
def test_the_synthetic_source_makes_its_throws_as_the_clock_reaches_them() -> None:
    from throwopt.services.mocap import SyntheticSource

    source = SyntheticSource(5, start_s=100.0)
    reference = synthetic_recording(5, 12.0)
    frames = list(source.poll(100.0 + 12.0))
    times = np.array([f.frame.t_s for f in frames])
    np.testing.assert_array_equal(times, reference.t_s[: times.size])
    np.testing.assert_array_equal(
        np.array([f.frame.hand_m for f in frames]), reference.hand_m[: times.size]
    )
    assert [f.arrival_s for f in frames] == pytest.approx(100.0 + times)
    # and on without end, in order, holding only the throw under way
    later = source.poll(100.0 + 60.0)  # 14,400 frames at 240 Hz: far more than it holds
    assert later and later[0].frame.t_s > times[-1]
    assert np.all(np.diff([f.frame.t_s for f in later]) > 0)
    assert len(source._frames) < 2000


def _run_teleop(monkeypatch, argv, made, during=None) -> int:
    """``teleop`` in this process, its simulated motors appended to ``made``; ``during(motors)``
    runs while the loop is paused half-way, ``"silent-at-start"`` silences motor 3 at once.
    Returns the program's exit status."""
    import throwopt.sim.motors
    from throwopt.cli import build_parser
    from throwopt.services import teleop as teleop_service

    class Recorded(SimulatedMotors):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)
            if during == "silent-at-start":
                self.set_silent(3)

    original = teleop_service.TeleopService.run

    def in_two_halves(self, *, duration_s, stop=None):
        ticks = original(self, duration_s=0.3, stop=stop)
        if callable(during):
            during(made[0])
        return ticks + original(self, duration_s=0.3, stop=stop)

    monkeypatch.setattr(throwopt.sim.motors, "SimulatedMotors", Recorded)
    monkeypatch.setattr(teleop_service.TeleopService, "run", in_two_halves)
    return teleop_service.run(build_parser().parse_args(argv))


def test_the_motors_leave_motor_mode_at_the_end_also_after_a_fault_they_held_through(
    monkeypatch,
) -> None:
    """HOLD keeps the healthy motors holding while the client runs; once the program ends
    nobody commands them, so they go out of motor mode too (they stayed in it). The program
    says so to whoever supervises it: exit status 3 (it was 0, as after a good run)."""
    from throwopt.services.teleop import EXIT_SAFE_STATE

    made: list[SimulatedMotors] = []
    code = _run_teleop(
        monkeypatch,
        _teleop_args("--duration", "5", "--fault-policy", "hold"),
        made,
        during=lambda motors: motors.set_error(2, 1),
    )
    assert not any(made[0].is_in_motor_mode(i) for i in (1, 3, 4))
    assert code == EXIT_SAFE_STATE == 3


def test_a_motor_that_does_not_answer_the_start_leaves_the_others_out_of_motor_mode(
    monkeypatch,
) -> None:
    """Entering motor mode sends to every motor, then waits for the replies: one silent motor
    raised there, after the others had gone into motor mode, and nothing took them out."""
    from throwopt.motors.driver import MotorTimeoutError

    made: list[SimulatedMotors] = []
    with pytest.raises(MotorTimeoutError):
        _run_teleop(monkeypatch, _teleop_args("--duration", "5"), made, "silent-at-start")
    assert not any(made[0].is_in_motor_mode(i) for i in (1, 2, 4))


class _GatedSource:
    """The frames of ``inner`` while ``is_open`` is set; those that come while it is not are
    lost (a mocap bridge that stopped, then started again)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.is_open = threading.Event()
        self.is_open.set()

    def poll(self, now_s: float):
        frames = self.inner.poll(now_s)
        return frames if self.is_open.is_set() else []


@pytest.mark.slow
def test_a_lost_mocap_stream_is_reported_and_a_late_monitor_learns_the_state(
    simulated_motor_bus,
):
    """The mocap stream stops while the client runs and comes back: telemetry says
    ``mocap_lost`` then ``mocap_restored``, the status says ``mocap: lost`` then ``ok``, the
    command holds meanwhile and steps within the manual rate limit when the operator is back.
    A monitor that subscribes after the start learns the state (it was published once)."""
    model = load_model()
    port = free_port()
    service_session = session(listen=[endpoint(port)])
    observer = session(connect=[endpoint(port)])
    name = f"mocap-{uuid.uuid4().hex[:6]}"
    telemetry = Telemetry(observer, name)
    publisher = TelemetryPublisher(service_session, name)
    late = None
    try:
        clock = MonotonicClock()
        q0 = np.clip(np.zeros(4), model.min_q_rad, model.max_q_rad)
        simulator = ArmSimulator(model, q0, with_ball=True)
        rig = simulated_motor_bus(
            simulator,
            name="teleop",
            can_ids=model.arm.can_ids,
            models=[a or "AK80-9" for a in model.actuators],
        )
        motors = rig.motors
        arm = SimulatedArm(AK80Driver.for_robot(rig.host_bus, model), motors, simulator, clock)
        arm.enter_motor_mode()
        source = _GatedSource(RecordingSource(synthetic_recording(1, 60.0), start_s=clock.now_s()))
        client = build_client(
            model,
            source=source,
            motors=arm,
            clock=clock,
            planner=None,
            publisher=publisher,
            mode="manual",
            initial_q_rad=q0,
            mocap_timeout_s=0.3,  # well above this VM's stalls: only the stopped stream counts
        )
        service = TeleopService(client, publisher, clock)
        stop = threading.Event()
        thread = threading.Thread(target=service.run, kwargs={"duration_s": 60.0, "stop": stop})
        thread.start()
        try:
            assert poll(lambda: len(telemetry.samples) > 30, timeout_s=10.0), "no telemetry"
            late = Telemetry(observer, name)  # joins after the start
            running = poll(
                lambda: [s for s in late.statuses if s["state"] == "running"], timeout_s=10.0
            )
            assert running, "a monitor that joined later never learnt the state"
            assert running[0]["mocap"] == "ok" and running[0]["mode"] == "manual"
            source.is_open.clear()
            lost = poll(lambda: telemetry.index_of("mocap_lost"), timeout_s=10.0)
            assert lost is not None, "no mocap_lost in the telemetry"
            assert poll(
                lambda: [s for s in late.statuses if s.get("mocap") == "lost"], timeout_s=5.0
            )
            assert client.is_mocap_lost
            assert poll(lambda: len(telemetry.samples) > lost + 60, timeout_s=10.0)
            source.is_open.set()
            back = poll(lambda: telemetry.index_of("mocap_restored", lost), timeout_s=10.0)
            assert back is not None, "no mocap_restored in the telemetry"

            def ok_again() -> list[dict]:
                with late.lock:
                    said = [s.get("mocap") for s in late.statuses]
                return [m for m in said[said.index("lost") :] if m == "ok"]

            statuses = poll(ok_again, timeout_s=5.0)
            assert statuses, "the status never said mocap ok again"
            assert poll(lambda: len(telemetry.samples) > back + 60, timeout_s=10.0)
        finally:
            stop.set()
            thread.join(10.0)
        assert not thread.is_alive()
        with telemetry.lock:
            samples = list(telemetry.samples)
        q = np.array([s.q_cmd_rad for s in samples])
        held = q[lost + 40 : back]  # settled: the command stays where it was
        np.testing.assert_array_equal(held, np.broadcast_to(held[0], held.shape))
        assert all(s.alpha == 0.0 and s.mode == "manual" for s in samples)
        step = ClientConfig().manual_velocity_share * model.max_dq_rad_s * 0.01
        steps = np.abs(np.diff(q[lost - 10 : back + 60], axis=0))
        assert np.all(steps <= step + 1e-9), f"a tick stepped {np.max(steps / step):.2f} of it"
        assert client.counters.mocap_losses >= 1
    finally:
        for monitor in (telemetry, late):
            if monitor is not None:
                monitor.close()
        publisher.close()
        observer.close()
        service_session.close()


def test_a_run_ends_with_the_arm_parked_before_the_motors_let_go(monkeypatch, tmp_path) -> None:
    """The end of a run parks the arm at its hanging pose (``throwopt.teleop.park``), then
    takes the motors out of motor mode; ``--no-park`` leaves the arm where it is; after a fault
    under HOLD the other motors park it."""
    from throwopt.services.teleop import EXIT_SAFE_STATE
    from throwopt.teleop.park import rest_pose

    model = load_model()
    can_log = tmp_path / "run.blf"
    cases = (
        (("--can-log", str(can_log)), None, "parked", 0),
        (("--no-park",), None, "skipped", 0),
        (("--fault-policy", "hold"), 2, "parked", EXIT_SAFE_STATE),
    )
    for extra, fault_id, outcome, code in cases:
        made: list[SimulatedMotors] = []
        summary = tmp_path / f"{outcome}-{len(extra)}-{fault_id}.json"
        argv = _teleop_args("--duration", "5", "--summary-json", str(summary), *extra)

        def fault(motors, motor_id=fault_id):
            motors.set_error(motor_id, 1)

        during = None if fault_id is None else fault
        assert _run_teleop(monkeypatch, argv, made, during=during) == code
        report = json.loads(summary.read_text())["park"]
        assert report["outcome"] == outcome, (extra, report)
        assert not any(made[0].is_in_motor_mode(i) for i in model.arm.can_ids)
        if outcome == "parked":
            final = np.asarray(report["final_q_rad"])
            healthy = [j for j, i in enumerate(model.arm.can_ids) if i != fault_id]
            assert np.max(np.abs(final - rest_pose(model))[healthy]) < 0.05
            assert report["ticks"] > 0
            assert report["faulted_ids"] == ([] if fault_id is None else [fault_id])
        if "--can-log" in extra:  # every command sent is in the log: the run's, then parking's
            from throwopt.motors.canlog import read_can_log

            models = {
                i: a or "AK80-9" for i, a in zip(model.arm.can_ids, model.actuators, strict=True)
            }
            commands = [r for r in read_can_log(can_log, models) if r.kind == "command"]
            ticks = json.loads(summary.read_text())["ticks"]
            assert len(commands) == 4 * (ticks + report["ticks"])


def test_a_dry_run_enables_no_motor_and_computes_every_tick(monkeypatch, tmp_path) -> None:
    model = load_model()
    made: list[SimulatedMotors] = []
    summary_path = tmp_path / "dry.json"
    in_motor_mode: list[bool] = []

    def look(motors) -> None:  # half-way through the run
        in_motor_mode.extend(motors.is_in_motor_mode(i) for i in model.arm.can_ids)

    argv = _teleop_args("--duration", "5", "--dry-run", "--summary-json", str(summary_path))
    assert _run_teleop(monkeypatch, argv, made, during=look) == 0
    summary = json.loads(summary_path.read_text())
    assert in_motor_mode == [False] * model.nv
    assert made[0].stats.commands_applied == 0 and summary["motors"]["commands_applied"] == 0
    assert summary["dry_run"]["commands_computed"] == summary["ticks"] > 0
    assert summary["dry_run"]["commands_not_finite"] == 0
    assert summary["park"]["outcome"] == "skipped"
    assert summary["counters"]["motor_faults"] == 0  # the limp motors answered every tick


def test_a_reduced_torque_scales_every_command_sent(monkeypatch, tmp_path) -> None:
    from throwopt.motors.ak80 import parameter_table
    from throwopt.motors.canlog import read_can_log
    from throwopt.teleop.config import ClientConfig

    model = load_model()
    models = {i: a or "AK80-9" for i, a in zip(model.arm.can_ids, model.actuators, strict=True)}
    can_log = tmp_path / "scaled.blf"
    argv = _teleop_args("--duration", "5", "--torque-scale", "0.2", "--can-log", str(can_log))
    assert _run_teleop(monkeypatch, argv, []) == 0
    commands = [r for r in read_can_log(can_log, models) if r.kind == "command"]
    assert commands
    manual_kp = ClientConfig().manual_kp_nm_rad
    for j, can_id in enumerate(model.arm.can_ids):
        table = parameter_table(models[can_id])
        mine = [r.values for r in commands if r.motor_id == can_id]
        lsb_kp, lsb_t = table.max_kp / 4095, 2 * table.max_t_nm / 4095
        assert max(v["kp"] for v in mine) == pytest.approx(0.2 * manual_kp[j], abs=lsb_kp)
        assert max(abs(v["tau_ff_nm"]) for v in mine) <= 0.2 * model.max_tau_nm[j] + lsb_t


def test_a_recorded_session_replays_to_the_same_commands(monkeypatch, tmp_path) -> None:
    """``teleop --record DIR`` keeps the mocap, every tick and the CAN log; ``simulate DIR``
    replays the mocap through the client in lock step: where the arm follows the operator
    (here: the wind-up) it gives the commands the live run sent, tick for tick within its
    clock's jitter, once the two clocks are aligned."""
    from throwopt.cli import main
    from throwopt.motors.canlog import read_can_log
    from throwopt.operator.recording import write_recording
    from throwopt.services.session import read_ticks

    model = load_model()
    record = tmp_path / "session"
    summary_path = tmp_path / "summary.json"
    # the operator's wind-up: the arm moves, slower than the manual command's lead limit
    windup = tmp_path / "windup.csv"
    write_recording(windup, synthetic_recording(0, 3.0).between(0.9, 1.7))
    argv = _teleop_args("--duration", "5", "--record", str(record))
    argv += ["--source", "recording", "--recording", str(windup)]
    argv += ["--summary-json", str(summary_path)]
    assert _run_teleop(monkeypatch, argv, []) == 0
    summary = json.loads(summary_path.read_text())
    ticks = read_ticks(record)
    assert len(ticks) == summary["ticks"] == summary["record"]["messages"]["/teleop/tick"]
    models = {i: a or "AK80-9" for i, a in zip(model.arm.can_ids, model.actuators, strict=True)}
    commands = [r for r in read_can_log(record / "can.blf", models) if r.kind == "command"]
    assert len(commands) == 4 * (summary["ticks"] + summary["park"]["ticks"])
    out = tmp_path / "replay.json"
    assert main(["simulate", str(record), "--mode", "manual", "--json", str(out)]) == 0
    replay = json.loads(out.read_text())["commands"]
    t_sim, q_sim = np.asarray(replay["t_s"]), np.asarray(replay["q_cmd_rad"])
    t_live = np.array([tick["t_s"] for tick in ticks])
    q_live = np.array([tick["q_cmd_rad"] for tick in ticks], dtype=float)

    def error(offset_s: float) -> float:
        t = t_live - t_live[0] + t_sim[0] + offset_s
        inside = t <= t_sim[-1]
        q = np.column_stack([np.interp(t[inside], t_sim, q_sim[:, j]) for j in range(4)])
        return float(np.max(np.abs(q - q_live[inside])))

    # every tick the live run sent, against the replay's at the best clock offset: within
    # what the command moves in the live ticks' jitter and a mocap frame (which frames a tick
    # sees differs by one when its clock is late)
    best = min(error(offset) for offset in np.arange(0.0, 0.3, 0.001))
    rate = float(np.max(np.abs(np.diff(q_sim, axis=0)) / np.diff(t_sim)[:, None]))
    jitter = float(np.max(np.abs(np.diff(t_live) - 0.01)))
    assert np.ptp(q_live, axis=0).max() > 0.1  # the command moved: the two could differ
    assert best <= rate * (jitter + 1.0 / 240.0 + 0.001), (best, rate, jitter)
    # the mocap kept is the stream the client got
    from throwopt.operator.recording import read_recording

    kept = read_recording(record / "mocap.csv")
    made = read_recording(windup)
    n = len(kept)
    assert n > 50 and summary["record"]["frames"] == n
    np.testing.assert_allclose(kept.t_s, made.t_s[:n], atol=1e-6)
    np.testing.assert_allclose(kept.hand_m, made.hand_m[:n], atol=1e-5)
