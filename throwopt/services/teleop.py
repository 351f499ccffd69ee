"""The headless teleop client program: mocap in, MIT frames out, plans over Zenoh, telemetry.

Parts (each injected into :class:`throwopt.teleop.client.TeleopClient`):

* **mocap source** (``--source``, :mod:`throwopt.services.mocap`): ``recording`` (a CSV
  replayed in real time), ``synthetic`` (the synthetic operator: seeded throws back to back),
  ``zenoh`` (ArmFrames from ``throwopt/v1/mocap/<operator>``, e.g. from ``throwopt bridge``) or
  ``natnet`` (OptiTrack live: :class:`throwopt.services.natnet.NatNetSource`; needs the
  ``natnet`` package, imported lazily; its protocol path through natnet 0.3.0 is tested against
  a fake Motive server on 127.0.0.1, a real Motive server is not);
* **planner port**: :class:`throwopt.net.planclient.ZenohPlanner` on a worker thread
  (:class:`throwopt.teleop.plannerport.ThreadedPlannerPort`), deadline 10 ms by default; a late, failed or
  rejected plan leaves the arm in manual control (the client core decides);
* **motors** (``--can-interface``/``--can-channel``, :mod:`throwopt.services.arm`): python-can.
  The default is the ``virtual`` interface with :class:`throwopt.sim.motors.SimulatedMotors`
  driving a real-time :class:`throwopt.sim.physics.ArmSimulator` on the same channel; any other
  interface (``socketcan``, ``pcan``...) talks to real motors;
* **telemetry** (:mod:`throwopt.services.telemetry`): every tick on
  ``throwopt/v1/telemetry/<name>`` (:class:`throwopt.net.wire.Telemetry`:
  t, alpha, q_cmd, mode, events; in the HOLD safe state mode ``safe``, alpha 0 and q_cmd the
  position held; under EXIT, nothing commanded, alpha and q_cmd null) and the state on
  ``throwopt/v1/status/<name>``: ``running`` (with ``mode`` and ``mocap``: ``ok`` or
  ``lost``), ``safe`` (with the ``fault``, its ``fault_t_s``, the ``policy`` and ``mocap``),
  each published at every change and again every ``status_interval_s`` (1 s) so that a monitor
  that joins later learns it, and ``stopped`` with the counters at the end. Every status
  carries ``t_s``, the client clock when it was published.

**The operator's status line** (``--status-line-s``, default every 1 s of the ticks' time; 0:
none), on stderr beside the log (stdout carries the program's JSON lines): ticks, late ticks,
throws detected, plans accepted / late / failed / rejected, re-plans taken, the last plan
query's solve time and round trip against its deadline, and alpha
(:func:`throwopt.services.statusline.status_line`). Each plan or re-plan that is late, failed
or rejected is logged as one warning with its query's numbers: the service's solve time (from
the plan reply), the round trip, queue and transport (the round trip less the solve), the
deadline (:func:`throwopt.services.statusline.plan_line`).

Telemetry events: the detector's (``throw_started``, ``forecast_updated``, ``throw_ended``), the
peak meter's (``peak_measured``), the mocap stream's (``mocap_lost`` after
``--mocap-timeout-ms`` without a frame, ``mocap_restored``; :class:`throwopt.teleop.intake.MocapLost`),
the plan's fate in the client (``plan_accepted``, ``plan_late``, ``plan_failed``,
``plan_rejected``), the re-plan's (``replan_requested``, then ``replan_accepted``,
``replan_late``, ``replan_failed`` or ``replan_rejected``), what the wire saw
(``plan_reply:<status>``, ``plan_no_reply``) and ``fault``.

**Scheduling** (``--realtime``, ``--rt-priority``, ``--cpus``;
:mod:`throwopt.services.realtime`): by default the whole process asks for ``SCHED_FIFO`` at
priority 30 (above the planner service's 20) before anything starts, and runs at normal
priority with one warning line if the OS refuses. The ``ready`` line and the summary say what
it got (``realtime``), and the summary the process's CPU time (``cpu_s``: user + system, its
own threads; ``children_cpu_s``: the simulated arm's process once it has ended).

**The end of a run** (its ``--duration``, SIGTERM, SIGINT): the arm is parked first
(:mod:`throwopt.teleop.park`): lowered from where the motors last measured it to the hanging
pose along a Ruckig trajectory of about 1 rad/s, with the manual gains and the inverse
dynamics as feed-forward, and held there; only then do the motors leave motor mode, so a real
arm does not fall. After a motor fault under ``--fault-policy hold`` the other motors park it
and the faulted one gets no torque; under ``exit`` the motors let go at the fault. The
summary's ``park`` says how it went (``parked``, ``timeout``, ``fault``, ``no_state``, or
``skipped``: under ``exit``, or with ``--no-park``, for an arm on a support).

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
import resource
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from throwopt.errors import ConfigError, ThrowoptError
from throwopt.jsonio import check_output_path
from throwopt.motors.bringup import check_motor_ranges
from throwopt.motors.firsttest import DryRunMotors
from throwopt.net.planclient import ZenohPlanner
from throwopt.net.transport import (
    endpoints_in_effect,
    open_session,
    process_name,
    settings_from_args,
)
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.profile import OperatorProfile, read_profile
from throwopt.operator.recording import Recording
from throwopt.operator.retarget import Calibration, Retargeter
from throwopt.robot.model import RobotModel
from throwopt.robot.robotfile import Gains, RobotFile, robot_from_options
from throwopt.services.arm import ArmConnection
from throwopt.services.mocap import ZenohMocapSource, source_from_args
from throwopt.services.natnet import NatNetSource
from throwopt.services.realtime import RealtimeGrant, realtime_scope
from throwopt.services.session import SessionRecorder
from throwopt.services.signals import stop_on_signals
from throwopt.services.statusline import QueryLog, plan_line, status_line
from throwopt.services.telemetry import ReportingPlanner, TelemetryPublisher
from throwopt.teleop.client import TeleopClient, TickReport
from throwopt.teleop.client import run as run_client
from throwopt.teleop.clock import (
    Clock,
    MonotonicClock,
    RateLimiter,
    RealtimeSettings,
    realtime_section,
)
from throwopt.teleop.config import ClientConfig, FaultPolicy
from throwopt.teleop.inflight import PlanOutcome
from throwopt.teleop.park import ParkConfig, park
from throwopt.teleop.plannerport import ThreadedPlannerPort
from throwopt.teleop.source import MocapSource
from throwopt.teleop.speedmap import SpeedMap, SpeedMapping

__all__ = ["EXIT_SAFE_STATE", "TeleopService", "build_client", "run"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The exit status of a run that a motor fault brought to the client's safe state.
EXIT_SAFE_STATE = 3
#: The GIL switch interval of the teleop process [s] (Python's default is 5 ms): the client
#: loop, the simulated motors and Zenoh share the GIL, and motor replies must be read in time.
SWITCH_INTERVAL_S = 0.0005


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
        say: Gets the operator's status line (see the module docstring); ``None``: no line.
        status_line_s: How often ``say`` gets it, in the ticks' time [s].
        queries: The plan queries' numbers (the :class:`ReportingPlanner`'s), for the status
            line and for the line logged on each plan not taken.
    """

    def __init__(
        self,
        client: TeleopClient,
        publisher: TelemetryPublisher,
        clock: Clock,
        *,
        rate_hz: float = 100.0,
        status_interval_s: float = 1.0,
        say: Callable[[str], None] | None = None,
        status_line_s: float = 1.0,
        queries: QueryLog | None = None,
    ) -> None:
        if not (math.isfinite(status_interval_s) and status_interval_s > 0.0):
            raise ConfigError(f"status_interval_s={status_interval_s} must be > 0 s")
        if not (math.isfinite(status_line_s) and status_line_s > 0.0):
            raise ConfigError(f"status_line_s={status_line_s} must be > 0 s")
        self.say = say
        self.status_line_s = float(status_line_s)
        self.queries = queries
        self._start_s: float | None = None
        self._line_s = -math.inf
        self._last_report: TickReport | None = None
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
        self._last_report = report
        self._log_plans_not_taken(report)
        if self._start_s is None:
            self._start_s = report.t_s
        if self.say is not None and report.t_s - self._line_s >= self.status_line_s - 1e-9:
            self._line_s = report.t_s
            self.say(self.status_line(report))

    def status_line(self, report: TickReport) -> str:
        """The operator's status line after the tick of ``report``."""
        start_s = report.t_s if self._start_s is None else self._start_s
        return status_line(
            elapsed_s=report.t_s - start_s,
            counters=self.client.counters,
            late_ticks=self.limiter.late_count,
            alpha=math.nan if report.output is None else float(report.output.alpha),
            last_query=None if self.queries is None else self.queries.last_ended(),
            mode=self.client.config.mode,
        )

    def _log_plans_not_taken(self, report: TickReport) -> None:
        """One warning per plan or re-plan not taken this tick, with its query's numbers."""
        taken = (None, PlanOutcome.ACCEPTED)
        for kind, outcome, message in (
            ("plan", report.plan_outcome, report.plan_message),
            ("re-plan", report.replan_outcome, report.replan_message),
        ):
            if outcome in taken:
                continue
            record = None if self.queries is None else self.queries.sent_before(report.t_s)
            logger.warning("%s", plan_line(kind, str(outcome), message, record))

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
        if self.say is not None and self._last_report is not None:
            self.say(self.status_line(self._last_report))  # the run's last counts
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
    queries: QueryLog | None = None,
    profile: OperatorProfile | None = None,
    gains: Gains | None = None,
) -> TeleopClient:
    """The client core with the Zenoh planner port on a worker thread (each query's numbers
    recorded in ``queries``, if given; ``gains``: the robot file's, else the defaults)."""
    port = None
    if planner is not None:
        reporting = ReportingPlanner(
            planner, publisher, queries=queries, clock=None if queries is None else clock
        )
        port = ThreadedPlannerPort(reporting, clock)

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
    if gains is not None:
        config = dataclasses.replace(
            config,
            manual_kp_nm_rad=gains.manual_kp_nm_rad,
            manual_kd_nm_s_rad=gains.manual_kd_nm_s_rad,
            hold_kp_nm_rad=gains.hold_kp_nm_rad,
            hold_kd_nm_s_rad=gains.hold_kd_nm_s_rad,
        )
    return TeleopClient(
        model,
        source=source,
        motors=motors,
        clock=clock,
        retargeter=Retargeter(model, calibration),
        detector=ThrowDetector(None if profile is None else profile.detector_config()),
        speed_map=SpeedMap(
            envelope, SpeedMapping() if profile is None else SpeedMapping().for_profile(profile)
        ),
        planner=port,
        config=config,
        initial_q_rad=initial_q_rad,
    )


def run(args: argparse.Namespace) -> int:
    """Run the teleop client until ``--duration`` or SIGTERM/SIGINT; returns the exit status:
    0, or :data:`EXIT_SAFE_STATE` when a motor fault brought the client to its safe state (see
    the module docstring)."""
    if args.summary_json:  # the numbers are checked by their argparse types
        check_output_path(args.summary_json, what="--summary-json")
    if getattr(args, "can_log", None):
        check_output_path(args.can_log, what="--can-log")
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    path = getattr(args, "profile", None)  # the operator's, read before anything starts
    profile = None if path is None else read_profile(path)
    # the robot file, and the flags given over it (--can-interface, --can-channel, --torque-scale)
    robot = check_motor_ranges(  # no command inside the limits can saturate a motor's codec
        robot_from_options(
            getattr(args, "robot", None),
            can_interface=getattr(args, "can_interface", None),
            can_channel=getattr(args, "can_channel", None),
            torque_scale=getattr(args, "torque_scale", None),
        )
    )
    # before any thread starts: the session's, the planner port's and the arm's inherit it
    with realtime_scope(args, "teleop") as grant:
        return _run(args, profile, grant, robot)


def _run(
    args: argparse.Namespace,
    profile: OperatorProfile | None,
    grant: RealtimeGrant,
    robot: RobotFile,
) -> int:
    """:func:`run` once the process has its scheduling (``grant``)."""
    model = robot.model
    clock = MonotonicClock()
    name = args.name or process_name("teleop")
    with stop_on_signals(threading.Event(), logger=logger) as stop:
        session = open_session(settings_from_args(args))
        closers: list[Any] = []
        arm: ArmConnection | None = None
        recorder = None
        try:
            publisher = TelemetryPublisher(session, name)
            closers.append(publisher)
            can_log = getattr(args, "can_log", None)
            if getattr(args, "record", None):
                recorder = SessionRecorder(args.record, argv=sys.argv, robot=robot)
                publisher.recorder = recorder
                can_log = can_log or recorder.can_log_path
            planner = _planner(args, session)  # warmed up before the operator's clock starts
            queries = QueryLog()
            # the arm (a simulated one starts a process) before the source starts its clock
            arm = ArmConnection(
                model,
                clock,
                interface=robot.can.interface,
                channel=robot.can.channel,
                bitrate=None if robot.can.interface == "virtual" else robot.can.bitrate,
                sim_arm=getattr(args, "sim_arm", "inline"),
                realtime=grant,
                can_log=can_log,
                torque_scale=robot.torque_scale,
                dry_run=getattr(args, "dry_run", False),
            )
            source, still = source_from_args(args, session, clock)
            if isinstance(source, ZenohMocapSource | NatNetSource):
                closers.append(source)
            if recorder is not None:
                source = recorder.tap(source)
            calibration = _calibration(still)
            if calibration is None and profile is not None:
                calibration = profile.calibration()
            # the manual command starts where the arm is and moves to the operator from there
            q_start = arm.enter_motor_mode()
            client = build_client(
                model,
                source=source,
                motors=arm.motors,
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
                queries=queries,
                profile=profile,
                gains=robot.gains,
            )
            service = TeleopService(
                client,
                publisher,
                clock,
                say=None if args.status_line_s == 0 else _say,
                status_line_s=args.status_line_s or 1.0,
                queries=queries,
            )
            summary = _serve(service, name, args, stop, grant)
            if arm.simulated is not None:
                summary["motors"] = dataclasses.asdict(arm.simulated.stats)
            summary["torque_scale"] = robot.torque_scale
            if isinstance(arm.motors, DryRunMotors):
                summary["dry_run"] = {
                    "commands_computed": arm.motors.commands_computed,
                    "commands_not_finite": arm.motors.commands_not_finite,
                }
            if arm.robot_realtime is not None:
                summary["sim_arm_realtime"] = arm.robot_realtime.to_json()
            # nobody commands the motors once the program ends: parked at the hanging pose
            # (throwopt.teleop.park), then out of motor mode, whether the client ran to its
            # end or holds after a fault (HOLD holds while the client runs; no park then)
            summary["park"] = _park(args, client, arm, model, clock, q_start)
            arm.safe_stop()
            arm.close()  # the simulated arm's process ends: its CPU time is counted
            if recorder is not None:  # after the CAN log's close
                summary["record"] = {"directory": str(recorder.directory)} | recorder.close()
            summary.update(_cpu_times())
            print(json.dumps(summary), flush=True)
            _write_summary(args.summary_json, summary)
        finally:
            _release(arm, closers)
            if recorder is not None:
                recorder.close()
            session.close()
    if client.is_safe_state:
        logger.error(
            "teleop ends in its safe state after a motor fault: exit status %d", EXIT_SAFE_STATE
        )
        return EXIT_SAFE_STATE
    return 0


def _park(
    args: argparse.Namespace,
    client: TeleopClient,
    arm: ArmConnection,
    model: RobotModel,
    clock: MonotonicClock,
    q_start: np.ndarray,
) -> dict[str, Any]:
    """Lower the arm to its hanging pose before the motors leave motor mode (``--no-park``:
    not; after a fault under HOLD by the healthy motors; under EXIT they let go at the fault);
    what it did, for the summary."""
    if args.no_park:
        logger.warning("--no-park: the motors leave motor mode where the arm is")
        return {"outcome": "skipped", "reason": "--no-park"}
    if getattr(args, "dry_run", False):
        return {"outcome": "skipped", "reason": "--dry-run: no motor was enabled"}
    faulted: tuple[int, ...] = ()
    if client.is_safe_state:
        if client.config.fault_policy is FaultPolicy.EXIT:
            return {"outcome": "skipped", "reason": "the motors left motor mode at the fault"}
        fault = client.safe_state.fault
        missing = getattr(fault, "missing_ids", None)
        if missing:
            faulted = tuple(int(i) for i in missing)
        elif fault is not None and fault.motor_id is not None:
            faulted = (int(fault.motor_id),)
        logger.error("a motor fault: the other motors lower the arm without motor(s) %s", faulted)
    # before its first tick the client has measured nothing: where motor mode found the arm
    measured = client.safe_state.measured or (q_start, np.zeros(model.nv))
    gains = ParkConfig(
        kp_nm_rad=client.config.manual_kp_nm_rad, kd_nm_s_rad=client.config.manual_kd_nm_s_rad
    )
    report = park(arm.motors, clock, model, measured, config=gains, faulted_ids=faulted)
    if report.outcome == "parked":
        logger.info("parked in %.2f s (%d ticks)", report.duration_s, report.ticks)
    return report.to_json() | {"faulted_ids": list(faulted)}


def _say(line: str) -> None:
    """The operator's status line, on stderr beside the log (stdout has the JSON lines)."""
    print(line, file=sys.stderr, flush=True)


def _planner(args: argparse.Namespace, session: zenoh.Session) -> ZenohPlanner | None:
    """The Zenoh planner of ``--mode assist`` (None in manual mode), after one throwaway plan
    of up to ``--warm-up-s`` (0: none)."""
    if args.client_mode != "assist":
        return None
    planner = ZenohPlanner(session, timeout_s=args.deadline_ms / 1e3, target=args.plan_target)
    if args.warm_up_s > 0:
        planner.warm_up(timeout_s=args.warm_up_s)
    return planner


def _calibration(still: Recording | None) -> Calibration | None:
    """The retargeting's calibration from the still start of ``still`` (None without one)."""
    if still is None:
        return None
    try:
        return Calibration.from_still(still)
    except ThrowoptError:
        return None


def _cpu_times() -> dict[str, float]:
    """This process's CPU time and its ended children's [s] (user + system)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {
        "cpu_s": round(own.ru_utime + own.ru_stime, 3),
        "children_cpu_s": round(children.ru_utime + children.ru_stime, 3),
    }


def _serve(
    service: TeleopService,
    name: str,
    args: argparse.Namespace,
    stop: threading.Event,
    grant: RealtimeGrant,
) -> dict[str, Any]:
    """Say ``ready``, run ``service`` until ``--duration`` or ``stop``; returns the summary."""
    realtime = grant.to_json()
    ready = {"event": "ready", "name": name, "mode": args.client_mode, "realtime": realtime}
    ready |= endpoints_in_effect(settings_from_args(args))  # listen, connect
    print(json.dumps(ready), flush=True)
    # the collector stays on (a long-running process), only frozen objects are spared
    with realtime_section(RealtimeSettings(freeze_gc=True)):
        ticks = service.run(duration_s=args.duration, stop=stop)
    client = service.client
    return {
        "event": "stopped",
        "name": name,
        "ticks": ticks,
        "late_ticks": service.limiter.late_count,
        "is_safe_state": client.is_safe_state,
        "counters": dataclasses.asdict(client.counters),
        "realtime": realtime,
    }


def _write_summary(path: str | None, summary: dict[str, Any]) -> None:
    """``--summary-json``: checked before the run; a disk that filled since is one line."""
    if not path:
        return
    try:
        Path(path).write_text(json.dumps(summary, indent=1) + "\n")
    except OSError as exc:
        raise ConfigError(f"--summary-json {path}: {exc.strerror}") from exc


def _release(arm: ArmConnection | None, closers: list[Any]) -> None:
    """What :func:`run` opened, on every way out: the motors out of motor mode if an error left
    them in it, the sources and the publisher closed, the buses shut down."""
    if arm is not None:
        arm.stop_if_in_motor_mode()
    for closer in reversed(closers):
        try:
            closer.close()
        except Exception as exc:  # closing must not hide the original error
            logger.debug("close: %s", exc)
    if arm is not None:
        arm.close()
