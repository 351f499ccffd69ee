"""The headless teleop client program: mocap in, MIT frames out, plans over Zenoh, telemetry.

Parts (each injected into :class:`throwopt.teleop.client.TeleopClient`):

* **mocap source** (``--source``): ``recording`` (a CSV replayed in real time),
  ``synthetic`` (the synthetic operator: seeded throws back to back), ``zenoh`` (ArmFrames from
  ``throwopt/v1/mocap/<operator>``, e.g. from ``throwopt bridge``) or ``natnet`` (OptiTrack live:
  :class:`throwopt.services.natnet.NatNetSource`, re-exported here; needs the ``natnet`` package,
  imported lazily; its protocol path through natnet 0.3.0 is tested against a fake Motive server
  on 127.0.0.1, a real Motive server is not);
* **planner port**: :class:`throwopt.net.planclient.ZenohPlanner` on a worker thread
  (:class:`throwopt.teleop.client.ThreadedPlannerPort`), deadline 10 ms by default; a late, failed or
  rejected plan leaves the arm in manual control (the client core decides);
* **motors** (``--can-interface``/``--can-channel``): python-can. The default is the ``virtual``
  interface with :class:`throwopt.sim.motors.SimulatedMotors` driving a real-time
  :class:`throwopt.sim.physics.ArmSimulator` on the same channel; any other interface
  (``socketcan``, ``pcan``...) talks to real motors;
* **telemetry**: every tick on ``throwopt/v1/telemetry/<name>`` (:class:`throwopt.net.wire.Telemetry`:
  t, alpha, q_cmd, mode, events; in the HOLD safe state mode ``safe``, alpha 0 and q_cmd the
  position held; under EXIT, nothing commanded, alpha and q_cmd null) and the state on
  ``throwopt/v1/status/<name>``: ``running`` (with ``mode`` and ``mocap``: ``ok`` or
  ``lost``), ``safe`` (with the ``fault``, its ``fault_t_s``, the ``policy`` and ``mocap``),
  each published at every change and again every ``status_interval_s`` (1 s) so that a monitor
  that joins later learns it, and ``stopped`` with the counters at the end. Every status
  carries ``t_s``, the client clock when it was published.

Telemetry events: the detector's (``throw_started``, ``forecast_updated``, ``throw_ended``), the
peak meter's (``peak_measured``), the mocap stream's (``mocap_lost`` after
``--mocap-timeout-ms`` without a frame, ``mocap_restored``; :class:`throwopt.teleop.client.MocapLost`),
the plan's fate in the client (``plan_accepted``, ``plan_late``, ``plan_failed``,
``plan_rejected``), the re-plan's (``replan_requested``, then ``replan_accepted``,
``replan_late``, ``replan_failed`` or ``replan_rejected``), what the wire saw
(``plan_reply:<status>``, ``plan_no_reply``) and ``fault``.

Exit status of ``throwopt teleop``: 0 when it ran to its end (``--duration``, SIGTERM, SIGINT)
without a motor fault; 3 (:data:`EXIT_SAFE_STATE`) when a motor fault brought it to its safe
state (it held or let go of the arm until the end; a supervisor must not take that run for a
good one); 2 for bad options or input, as every ``throwopt`` command. Either way the motors are
taken out of motor mode at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import re
import signal
import sys
import threading
import uuid
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import can
import numpy as np
import zenoh

from throwopt.errors import ConfigError, ThrowoptError
from throwopt.jsonio import check_output_path
from throwopt.motors.driver import AK80Driver
from throwopt.net.planclient import TARGETS, ZenohPlanner
from throwopt.net.transport import (
    add_zenoh_arguments,
    mocap_key,
    open_session,
    process_name,
    settings_from_args,
    status_key,
    telemetry_key,
)
from throwopt.net.wire import (
    Telemetry,
    WireError,
    decode_arm_frame,
    encode_status,
    encode_telemetry,
)
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.recording import ArmFrame, Recording, read_recording
from throwopt.operator.retarget import Calibration, Retargeter
from throwopt.options import non_negative_float, non_negative_int, option_type, positive_float
from throwopt.planner.result import Plan, PlanRequest
from throwopt.robot.model import RobotModel, load_model
from throwopt.services.natnet import NatNetSource
from throwopt.teleop.client import (
    ClientConfig,
    FaultPolicy,
    MocapSource,
    QueueSource,
    ReceivedFrame,
    RecordingSource,
    TeleopClient,
    ThreadedPlannerPort,
    TickReport,
)
from throwopt.teleop.client import run as run_client
from throwopt.teleop.clock import (
    Clock,
    MonotonicClock,
    RateLimiter,
    RealtimeSettings,
    realtime_section,
)
from throwopt.teleop.speedmap import SpeedMap, SpeedMapping

__all__ = [
    "EXIT_SAFE_STATE",
    "NatNetSource",
    "SimulatedArm",
    "TelemetryPublisher",
    "TeleopService",
    "ZenohMocapSource",
    "add_arguments",
    "run",
    "synthetic_recording",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

SOURCES = ("recording", "synthetic", "zenoh", "natnet")
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
#: The exit status of a run that a motor fault brought to the client's safe state.
EXIT_SAFE_STATE = 3


#: The longest synthetic recording made at once [s] (about 300 throws).
MAX_SYNTHETIC_S = 1800.0
#: The longest plan deadline the client accepts [ms]: a throw is over long before.
MAX_DEADLINE_MS = 1000.0


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


# --------------------------------------------------------------------------------------------
# sources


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
    """ArmFrames arriving on ``throwopt/v1/mocap/<operator>``; unreadable samples are counted
    and logged, never raised."""

    def __init__(self, session: zenoh.Session, operator: str, clock: Clock) -> None:
        self._queue = QueueSource(clock)
        self.rejected = 0
        self._subscriber = session.declare_subscriber(mocap_key(operator), self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            _, frame = decode_arm_frame(sample.payload.to_bytes())
        except WireError as exc:
            self.rejected += 1
            logger.warning("mocap sample rejected: %s", exc)
            return
        self._queue.push(frame)

    def poll(self, now_s: float) -> Sequence[ReceivedFrame]:
        return self._queue.poll(now_s)

    def close(self) -> None:
        self._subscriber.undeclare()


# --------------------------------------------------------------------------------------------
# telemetry and the planner port's wire events


class TelemetryPublisher:
    """Publishes each tick and each state change of one client (session not owned)."""

    def __init__(self, session: zenoh.Session, name: str) -> None:
        self.name = name
        self._telemetry = session.declare_publisher(telemetry_key(name))
        self._status = session.declare_publisher(status_key(name))
        self._extra: deque[str] = deque()
        self.published = 0

    def add_event(self, event: str) -> None:
        """An event from another thread (the planner port), sent with the next tick."""
        self._extra.append(event)

    def tick(self, report: TickReport) -> None:
        events = [_snake(type(e).__name__) for e in report.events]
        if report.plan_outcome is not None:
            events.append(f"plan_{report.plan_outcome.value}")
        if report.replan is not None:
            events.append("replan_requested")
        if report.replan_outcome is not None:
            events.append(f"replan_{report.replan_outcome.value}")
        while self._extra:
            events.append(self._extra.popleft())
        if report.fault is not None:
            events.append("fault")
        output = report.output
        if output is None:
            mode, alpha, q_cmd = "safe", math.nan, (math.nan,) * 4
            if report.hold_q_rad is not None:  # HOLD: nothing of a plan, the position held
                alpha, q_cmd = 0.0, tuple(report.hold_q_rad)
        else:
            mode, alpha, q_cmd = output.phase.value, output.alpha, tuple(output.q_cmd_rad)
        sample = Telemetry(
            self.name, report.t_s, alpha, tuple(map(float, q_cmd)), mode, tuple(events)
        )
        self._telemetry.put(encode_telemetry(sample))
        self.published += 1

    def status(self, state: str, **details: Any) -> None:
        self._status.put(encode_status(self.name, state, **details))

    def close(self) -> None:
        self._telemetry.undeclare()
        self._status.undeclare()


class _ReportingPlanner:
    """The Zenoh planner as a planner function, reporting what the wire saw."""

    def __init__(self, planner: ZenohPlanner, publisher: TelemetryPublisher) -> None:
        self.planner = planner
        self.publisher = publisher

    def __call__(self, request: PlanRequest, deadline_s: float) -> Plan:
        plan, info = self.planner.plan_with_info(request, timeout_s=deadline_s)
        if info.got_reply:
            self.publisher.add_event(f"plan_reply:{plan.status.value}")
        else:
            self.publisher.add_event("plan_no_reply")
        logger.info(
            "plan %s in %.1f ms from %s", plan.status.value, info.roundtrip_ms, info.server or "-"
        )
        return plan


# --------------------------------------------------------------------------------------------
# the simulated arm


class SimulatedArm:
    """The driver and the simulated motors, with the physics kept at the loop's clock.

    Each call first advances the physics to ``clock.now_s()`` (in the simulator's own steps),
    then lets the motors answer the frames waiting on the virtual bus: the robot runs in real
    time without a second thread competing for the GIL with the control loop. The ball is put
    into the head ``ball_load_s`` after the start, once the motors hold the arm (as in
    ``throwopt simulate``).
    """

    def __init__(
        self,
        driver: AK80Driver,
        motors: Any,
        simulator: Any,
        clock: Clock,
        *,
        ball_load_s: float = 0.5,
    ) -> None:
        self.driver = driver
        self.motors = motors
        self.simulator = simulator
        self.clock = clock
        self._last_s = clock.now_s()
        self._load_ball_at_s: float | None = self._last_s + ball_load_s

    def _catch_up(self) -> None:
        now_s = self.clock.now_s()
        elapsed_s = min(now_s - self._last_s, 0.05)  # a stalled loop does not explode physics
        if elapsed_s > 0.0:
            self.simulator.advance(elapsed_s)
        self._last_s = now_s
        if self._load_ball_at_s is not None and now_s >= self._load_ball_at_s:
            self.simulator.load_ball()
            self._load_ball_at_s = None

    def send_commands(self, commands: Sequence[Any]) -> None:
        self._catch_up()
        self.driver.send_commands(commands)
        self.motors.poll(timeout_s=0.0)

    def collect_replies(self, *, timeout_s: float | None = None) -> tuple[Any, ...]:
        return self.driver.collect_replies(timeout_s=timeout_s)

    def safe_stop(self) -> tuple[int, ...]:
        sent = self.driver.safe_stop()
        self.motors.poll(timeout_s=0.0)
        return sent

    def enter_motor_mode(self) -> tuple[Any, ...]:
        from throwopt.motors.ak80 import SpecialFrame

        self.driver.send_special(SpecialFrame.ENTER_MOTOR_MODE)
        self.motors.poll(timeout_s=0.0)
        return self.driver.collect_replies(timeout_s=0.05)


# --------------------------------------------------------------------------------------------
# the service


class TeleopService:
    """The client core, paced in real time, publishing telemetry.

    The status (``running`` or ``safe``, see the module docstring) is published at every
    change and again every ``status_interval_s`` of the ticks' time.

    Args:
        client: The assembled client core.
        publisher: Telemetry and status.
        clock: The loop's clock.
        rate_hz: Control rate [Hz].
        status_interval_s: The longest time between two status messages [s].
    """

    def __init__(
        self,
        client: TeleopClient,
        publisher: TelemetryPublisher,
        clock: Clock,
        *,
        rate_hz: float = 100.0,
        status_interval_s: float = 1.0,
    ) -> None:
        if not (math.isfinite(status_interval_s) and status_interval_s > 0.0):
            raise ConfigError(f"status_interval_s={status_interval_s} must be > 0 s")
        self.client = client
        self.publisher = publisher
        self.clock = clock
        self.limiter = RateLimiter(rate_hz, clock, name="teleop")
        self.status_interval_s = float(status_interval_s)
        self._status_key: tuple[str, str] | None = None
        self._status_s = -math.inf
        self._fault: tuple[str | None, float] | None = None  # the fault and its tick time

    def _on_tick(self, report: TickReport) -> None:
        self.publisher.tick(report)
        if not report.is_safe_state:
            self._fault = None
        elif self._fault is None:
            self._fault = (report.fault, report.t_s)
        self.publish_status(report.t_s)

    def publish_status(self, t_s: float, *, force: bool = False) -> bool:
        """Publish the client's status at ``t_s`` [s] if it changed, if the last one is
        ``status_interval_s`` old, or if ``force``; returns whether it was published."""
        client = self.client
        mocap = "lost" if client.is_mocap_lost else "ok"
        details: dict[str, Any]
        if client.is_safe_state:
            fault, fault_t_s = self._fault if self._fault is not None else (None, t_s)
            state = "safe"
            details = {
                "fault": fault,
                "fault_t_s": fault_t_s,
                "policy": client.config.fault_policy.value,
            }
        else:
            state, details = "running", {"mode": client.config.mode}
        key = (state, mocap)
        if not force and key == self._status_key and t_s - self._status_s < self.status_interval_s:
            return False
        self.publisher.status(state, mocap=mocap, t_s=float(t_s), **details)
        self._status_key = key
        self._status_s = float(t_s)
        return True

    def run(self, *, duration_s: float | None, stop: threading.Event | None = None) -> int:
        """Run until ``duration_s`` [s] or ``stop``; returns the ticks run."""
        self.publish_status(self.clock.now_s(), force=True)
        ticks = run_client(
            self.client, self.limiter, duration_s=duration_s, stop=stop, on_tick=self._on_tick
        )
        self.publisher.status(
            "stopped",
            t_s=self.clock.now_s(),
            ticks=ticks,
            late_ticks=self.limiter.late_count,
            is_safe_state=self.client.is_safe_state,
            counters=dataclasses.asdict(self.client.counters),
        )
        return ticks


def build_client(
    model: RobotModel,
    *,
    source: MocapSource,
    motors: Any,
    clock: Clock,
    planner: ZenohPlanner | None,
    publisher: TelemetryPublisher,
    mode: str = "assist",
    deadline_s: float = 0.010,
    fault_policy: FaultPolicy = FaultPolicy.HOLD,
    max_speed_mps: float | None = None,
    calibration: Calibration | None = None,
    initial_q_rad: np.ndarray | None = None,
    replan: bool = True,
    mocap_timeout_s: float | None = 0.1,
) -> TeleopClient:
    """The client core with the Zenoh planner port on a worker thread."""
    port = None
    if planner is not None:
        port = ThreadedPlannerPort(_ReportingPlanner(planner, publisher), clock)

    from throwopt.planner.envelope import reachable_speed

    shipped = None if max_speed_mps is not None else reachable_speed(model.urdf_path)

    def envelope(azimuth_deg: float, elevation_deg: float) -> float:
        if shipped is not None:
            return shipped(azimuth_deg, elevation_deg)
        return 7.0 if max_speed_mps is None else max_speed_mps

    config = ClientConfig(
        mode=mode,
        deadline_s=deadline_s,
        fault_policy=fault_policy,
        replan=replan,
        mocap_timeout_s=mocap_timeout_s,
    )
    return TeleopClient(
        model,
        source=source,
        motors=motors,
        clock=clock,
        retargeter=Retargeter(model, calibration),
        detector=ThrowDetector(),
        speed_map=SpeedMap(envelope, SpeedMapping()),
        planner=port,
        config=config,
        initial_q_rad=initial_q_rad,
    )


# --------------------------------------------------------------------------------------------
# program


def open_can_bus(interface: str, channel: str | None) -> can.BusABC:
    """A python-can bus; a missing interface or adapter is a :class:`ConfigError` that says
    which."""
    try:
        return can.Bus(interface=interface, channel=channel)
    except (can.CanError, OSError, ImportError, NotImplementedError, ValueError) as exc:
        raise ConfigError(
            f"cannot open the CAN bus (--can-interface {interface}, --can-channel {channel}): "
            f"{type(exc).__name__}: {exc}"
        ) from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``throwopt teleop``."""
    add_zenoh_arguments(parser, default_connect=(DEFAULT_CONNECT,))
    parser.add_argument("--source", choices=SOURCES, default="synthetic", help="mocap source")
    parser.add_argument("--recording", default=None, metavar="CSV", help="for --source recording")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="for --source synthetic")
    parser.add_argument("--operator", default="operator", help="for --source zenoh: key segment")
    parser.add_argument("--natnet-server", default="127.0.0.1", help="for --source natnet")
    parser.add_argument(
        "--natnet-port", type=int, default=1510, help="for --source natnet: Motive's command port"
    )
    parser.add_argument(
        "--natnet-local",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="for --source natnet: this machine's address on Motive's network",
    )
    parser.add_argument(
        "--natnet-bodies",
        default="1,2,3",
        metavar="UA,FA,HAND",
        help="for --source natnet: rigid body ids of the upper arm, forearm and hand",
    )
    parser.add_argument(
        "--natnet-up-axis",
        choices=("z", "y"),
        default="z",
        help="for --source natnet: Motive's up axis (y: converted to the recording frame's z-up)",
    )
    parser.add_argument(
        "--duration", type=positive_float, default=None, metavar="S", help="run time [s]"
    )
    parser.add_argument(
        "--mode",
        dest="client_mode",
        choices=("manual", "assist"),
        default="assist",
        help="manual: copy the operator only; assist: plan and blend throws (default)",
    )
    parser.add_argument(
        "--deadline-ms",
        type=option_type(
            float,
            lambda v: 0.0 < v <= MAX_DEADLINE_MS,
            f"in (0, {MAX_DEADLINE_MS:g}] ms",
            "a number",
        ),
        default=10.0,
        help=f"plan deadline [ms] (default 10, at most {MAX_DEADLINE_MS:g})",
    )
    parser.add_argument(
        "--plan-target",
        choices=tuple(TARGETS),
        default="best",
        help="ask one planner (best) or every planner on the key and take the first usable plan "
        "(all: hedged, for two or more planner services)",
    )
    parser.add_argument("--fault-policy", choices=[p.value for p in FaultPolicy], default="hold")
    parser.add_argument(
        "--mocap-timeout-ms",
        type=option_type(
            float,
            lambda v: 10.0 < v <= 1000.0,
            "in (10, 1000] ms (longer than the 10 ms control period)",
            "a number",
        ),
        default=100.0,
        help="the mocap stream counts as lost after this long without a frame: the arm holds, "
        "no new plan starts, telemetry says mocap_lost (default 100; ClientConfig.mocap_timeout_s)",
    )
    parser.add_argument(
        "--no-replan",
        action="store_true",
        help="do not re-plan the running plan to the hand's measured peak speed "
        "(ClientConfig.replan)",
    )
    parser.add_argument(
        "--max-speed-mps",
        type=positive_float,
        default=None,
        help="robot speed ceiling of the speed map [m/s] (default: the planner's envelope table)",
    )
    parser.add_argument(
        "--can-interface", default="virtual", help="python-can interface (virtual: simulated arm)"
    )
    parser.add_argument("--can-channel", default=None, help="python-can channel")
    parser.add_argument(
        "--warm-up-s",
        type=non_negative_float,
        default=1.0,
        metavar="S",
        help="assist mode: wait up to S seconds at start for one throwaway plan, so that the "
        "first throw's query is not the first (0: none)",
    )
    parser.add_argument("--name", default=None, help="client name in the telemetry keys")
    parser.add_argument("--summary-json", default=None, metavar="PATH", help="write the counters")


def run(args: argparse.Namespace) -> int:
    """Run the teleop client until ``--duration`` or SIGTERM/SIGINT; returns the exit status:
    0, or :data:`EXIT_SAFE_STATE` when a motor fault brought the client to its safe state (see
    the module docstring)."""
    from throwopt.sim.motors import SimulatedMotors
    from throwopt.sim.physics import ArmSimulator

    # the numbers are checked by their argparse types
    if args.summary_json:
        check_output_path(args.summary_json, what="--summary-json")
    # the client loop, the simulated motors' thread and Zenoh share the GIL: hand it over
    # within 0.5 ms instead of Python's 5 ms so that motor replies are read in time
    sys.setswitchinterval(0.0005)
    model = load_model()
    clock = MonotonicClock()
    name = args.name or process_name("teleop")
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        logger.info("signal %d: stopping", signum)
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    session = open_session(settings_from_args(args))
    buses: list[can.BusABC] = []
    in_motor_mode: Any = None  # the motors, while they are in motor mode
    motors_sim: SimulatedMotors | None = None
    closers: list[Any] = []
    try:
        publisher = TelemetryPublisher(session, name)
        closers.append(publisher)
        planner = None
        if args.client_mode == "assist":
            planner = ZenohPlanner(
                session, timeout_s=args.deadline_ms / 1e3, target=args.plan_target
            )
            if args.warm_up_s > 0:  # before the operator's clock starts
                planner.warm_up(timeout_s=args.warm_up_s)
        recording: Recording | None = None
        source: MocapSource
        if args.source == "recording":
            if not args.recording:
                raise ConfigError("--source recording needs --recording CSV")
            recording = read_recording(args.recording)
            if len(recording) < 2:
                raise ConfigError(f"--recording {args.recording}: {len(recording)} frame(s)")
        if recording is not None:
            source = RecordingSource(recording, start_s=clock.now_s())
        elif args.source == "synthetic":
            synthetic = SyntheticSource(args.seed, start_s=clock.now_s())
            recording = synthetic.first  # for the calibration
            source = synthetic
        elif args.source == "zenoh":
            zsource = ZenohMocapSource(session, args.operator, clock)
            closers.append(zsource)
            source = zsource
        else:
            from throwopt.services.bridge import natnet_source_from_args

            natnet_source = natnet_source_from_args(clock, args)
            closers.append(natnet_source)
            source = natnet_source
        calibration = None
        if recording is not None:
            try:
                calibration = Calibration.from_still(recording)
            except ThrowoptError:
                calibration = None
        q0 = np.clip(np.zeros(model.nv), model.min_q_rad, model.max_q_rad)
        channel = args.can_channel or (
            f"throwopt-teleop-{uuid.uuid4().hex}" if args.can_interface == "virtual" else None
        )
        client_bus = open_can_bus(args.can_interface, channel)
        buses.append(client_bus)
        driver = AK80Driver.for_robot(client_bus, model)
        motors: Any = driver
        if args.can_interface == "virtual":
            motor_bus = can.Bus(interface="virtual", channel=channel)
            buses.append(motor_bus)
            simulator = ArmSimulator(model, q0, with_ball=False)
            motors_sim = SimulatedMotors(
                motor_bus,
                simulator,
                can_ids=model.arm.can_ids,
                models=[a or "AK80-9" for a in model.actuators],
            )
            motors = SimulatedArm(driver, motors_sim, simulator, clock)
        in_motor_mode = motors  # before: a motor that fails to answer leaves the others in it
        # the manual command starts where the arm is and moves to the operator from there
        q_start = _measured_position(model, motors.enter_motor_mode(), q0)
        client = build_client(
            model,
            source=source,
            motors=motors,
            clock=clock,
            planner=planner,
            publisher=publisher,
            mode=args.client_mode,
            deadline_s=args.deadline_ms / 1e3,
            fault_policy=FaultPolicy(args.fault_policy),
            max_speed_mps=args.max_speed_mps,
            calibration=calibration,
            initial_q_rad=q_start,
            replan=not args.no_replan,
            mocap_timeout_s=args.mocap_timeout_ms / 1e3,
        )
        service = TeleopService(client, publisher, clock)
        print(json.dumps({"event": "ready", "name": name, "mode": args.client_mode}), flush=True)
        # the collector stays on (a long-running process), only frozen objects are spared
        with realtime_section(RealtimeSettings(freeze_gc=True)):
            ticks = service.run(duration_s=args.duration, stop=stop)
        summary = {
            "event": "stopped",
            "name": name,
            "ticks": ticks,
            "late_ticks": service.limiter.late_count,
            "is_safe_state": client.is_safe_state,
            "counters": dataclasses.asdict(client.counters),
        }
        if motors_sim is not None:
            summary["motors"] = dataclasses.asdict(motors_sim.stats)
        # nobody commands the motors once the program ends: out of motor mode, whether the
        # client ran to its end or holds after a fault (HOLD holds while the client runs)
        motors.safe_stop()
        in_motor_mode = None
        print(json.dumps(summary), flush=True)
        if args.summary_json:  # checked before the run; a disk that filled since is one line
            try:
                Path(args.summary_json).write_text(json.dumps(summary, indent=1) + "\n")
            except OSError as exc:
                raise ConfigError(f"--summary-json {args.summary_json}: {exc.strerror}") from exc
    finally:
        if in_motor_mode is not None:  # left on an exception: the motors must not keep the
            # last command
            logger.error("teleop stopped on an error: taking the motors out of motor mode")
            try:
                in_motor_mode.safe_stop()
            except Exception:  # the original error is the one to see; this one is logged
                logger.exception("could not take the motors out of motor mode")
        for closer in reversed(closers):
            try:
                closer.close()
            except Exception as exc:  # closing must not hide the original error
                logger.debug("close: %s", exc)
        for bus in buses:
            bus.shutdown()
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if client.is_safe_state:
        logger.error(
            "teleop ends in its safe state after a motor fault: exit status %d", EXIT_SAFE_STATE
        )
        return EXIT_SAFE_STATE
    return 0


def _measured_position(
    model: RobotModel, replies: Sequence[Any], fallback: np.ndarray
) -> np.ndarray:
    """The arm's position from the motors' replies to "enter motor mode" [rad] (inside the
    joint limits); ``fallback`` when they do not give one position per joint."""
    q = np.array([float(getattr(r, "position_rad", math.nan)) for r in replies])
    if q.shape != (model.nv,) or not np.all(np.isfinite(q)):
        logger.warning(
            "no position per joint from the motors at the start: starting at %s", fallback
        )
        return np.array(fallback, dtype=float)
    return np.clip(q, model.min_q_rad, model.max_q_rad)
