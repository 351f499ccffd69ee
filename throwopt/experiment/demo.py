"""``throwopt demo``: the main job end to end, on the embedded agile arm or a robot file's.

What runs (every process is started here and stopped here, by its own pid, also on Ctrl-C or an
error):

1. **the planner service** — ``throwopt serve planner`` as a child process, a Zenoh queryable on
   ``throwopt/v1/plan``, listening on ``tcp/127.0.0.1:<free port>`` (multicast scouting off);
2. **the teleop client** — ``throwopt teleop --source synthetic`` as a second child process: a
   synthetic operator's throws back to back, the client at 100 Hz in real time, planning over
   Zenoh, simulated AK80s answering MIT frames on a python-can virtual bus, the arm integrated
   with Pinocchio, telemetry published; this process subscribes to it and shows progress;
3. **the experiment** — recorded (the project's shared data folder beside the checkout,
   ``shared/data/mocap``, or ``DemoSettings.mocap_dir``; when present) and synthetic throws
   replayed through the client and the simulated robot in lock-step, in manual and in assist mode,
   on the robot file's arm (``DemoSettings.robot``: its URDF, joint limits and motor models on
   ideal simulated motors, and its gains, :func:`throwopt.experiment.robotarm.experiment_arm`),
   planned over Zenoh by a second planner service (started when the live run's has stopped) whose
   deadlines count a budget of priced work, as ``throwopt evaluate``'s planner does
   (``serve planner --budget-clock work``): the same plans on every run and machine (but for
   the queue's wall time the service takes out of each budget, which can move a throw by
   ~0.01 deg), where the wall clock lets a loaded machine's stalls decide which throws get one
   (a lost plan and re-plan can drop the speed rank from 0.976 to 0.905); the ball filmed at
   140 Hz and measured as the study did (:mod:`throwopt.experiment.evaluate`). The live run is
   the real-time test;
4. **the report** — ``DIR/report.md`` with the experiment's figures, its arm drawn as the
   experiment ran it (:mod:`throwopt.experiment.report`), and the live run's telemetry
   (``live.png``, :mod:`throwopt.experiment.livetelemetry`).

Both planner services and the teleop client get the robot file too (``--robot``; a planner
factory builds its own planners and gets none). :func:`planner_args`, :func:`teleop_args` and
:func:`demo_arm` say what each part runs, before anything starts.

Scheduling: the live run's planner service and teleop client run with ``--realtime``
``DemoSettings.live_realtime`` (``auto``: ``SCHED_FIFO``, the client at 30 above the service at
20, where the OS allows it; :mod:`throwopt.services.realtime`), and the report says what each
got and its CPU time. The experiment's service runs ``--realtime off``: it is lock-step and
solves back to back for minutes, which at real-time priority would hold a core from everything
else on the machine.

The live run is a check of its own beside the experiment's (:mod:`throwopt.experiment.live`:
the share of detected throws that got an accepted plan, at least 90 %), in the result's
``summary["checks"]`` and the report's checks; one that does not hold is said, and the demo
still returns (the CLI's exit status stays 0).

:func:`run_demo` is the library entry; the CLI (:mod:`throwopt.cli.demo`) prints its progress.
Each child is a :class:`~throwopt.experiment.children.ChildProcess`, stopped by its own pid.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from throwopt.experiment.children import (
    ChildProcess,
    DemoError,
    cpu_used_s,
    endpoint,
    free_port,
    process_cpu_s,
)
from throwopt.experiment.live import (
    LIVE_CHECK,
    LiveNetwork,
    live_check,
    live_network,
    live_outcome,
    live_scheduling,
    scheduling,
)
from throwopt.experiment.livetelemetry import TelemetryLog, plot_live

if TYPE_CHECKING:
    from throwopt.experiment.result import Experiment
    from throwopt.robot.model import RobotModel
    from throwopt.teleop.config import ClientConfig

__all__ = [
    "ChildProcess",
    "DemoError",
    "DemoResult",
    "DemoSettings",
    "demo_arm",
    "free_port",
    "planner_args",
    "run_demo",
    "teleop_args",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


@dataclass(frozen=True, slots=True)
class DemoSettings:
    """What the demo runs.

    Attributes:
        out_dir: Where the report goes.
        live_s: How long the teleop client process runs [s].
        synthetic_trials: Synthetic operators in the experiment.
        recorded_trials: At most this many real recordings (``None``: all found).
        seed: Seed of the synthetic operators.
        planner_factory: ``module:callable`` building planners in the service (``None``: the
            real ``throwopt.planner.Planner``).
        mocap_dir: Folder holding ``csv_throwaligned/`` (``None``:
            :data:`throwopt.operator.recording.DEFAULT_MOCAP_DIR`, the project's shared data
            folder beside the checkout, ``shared/data/mocap``).
        max_speed_mps: Reachable ball speed used as the envelope in every direction [m/s];
            ``None``: the planner's envelope table.
        planner_latency_s: In the lock-step experiment, count this planning latency instead of
            the measured round trip [s].
        experiment_budget_clock: What the experiment's planner service counts its deadlines by
            (``serve planner --budget-clock``): ``"work"`` (the default, as ``throwopt
            evaluate``) or ``"wall"`` (with the measured latency: the wall clock throughout).
        start_timeout_s: How long a child may take to get ready [s].
        extra_pythonpath: Prepended to the children's PYTHONPATH (tests: their doubles).
        live_realtime: ``--realtime`` of the live run's two programs (``auto``, ``on``, ``off``).
        secure: The live run over mutual TLS and access control (:func:`~.live.live_network`).
        robot: The robot configuration file (``None``: the embedded default): the arm of the
            lock-step experiment (:func:`demo_arm`) and ``--robot`` of the teleop client and
            both planner services.
    """

    out_dir: Path = Path("demo-out")
    live_s: float = 8.0
    synthetic_trials: int = 8
    recorded_trials: int | None = 4
    seed: int = 20240607
    planner_factory: str | None = None
    mocap_dir: Path | None = None
    max_speed_mps: float | None = None
    planner_latency_s: float | None = None
    experiment_budget_clock: str = "work"
    start_timeout_s: float = 120.0
    extra_pythonpath: tuple[str, ...] = ()
    live_realtime: str = "auto"
    secure: bool = False
    robot: Path | None = None


@dataclass(frozen=True, slots=True)
class DemoResult:
    """What the demo did (``summary``: the experiment's, its ``checks`` with the live run's)."""

    report_path: Path
    figures: tuple[Path, ...]
    summary: dict[str, Any]
    live: dict[str, Any]
    pids: dict[str, int]
    timings_s: dict[str, float] = field(default_factory=dict)


def demo_arm(settings: DemoSettings) -> tuple[RobotModel, ClientConfig]:
    """The model and client settings the lock-step experiment runs: the robot file's arm
    (``settings.robot``; ``None``: the embedded default) on ideal simulated motors, with the
    file's gains (:func:`~throwopt.experiment.robotarm.experiment_arm`).

    Raises:
        RobotFileError: the file cannot be used (one line), also for a joint whose limits
            reach outside its motor's codec position range
            (:func:`~throwopt.motors.bringup.check_motor_ranges`).
    """
    from throwopt.experiment.robotarm import experiment_arm
    from throwopt.motors.bringup import check_motor_ranges
    from throwopt.robot.robotfile import robot_from_options

    return experiment_arm(check_motor_ranges(robot_from_options(settings.robot)))


def planner_args(
    settings: DemoSettings,
    listen: str,
    *,
    budget_clock: str,
    realtime: str,
    network_args: Sequence[str] = (),
) -> list[str]:
    """``throwopt serve planner``'s arguments: listening on ``listen``, scheduled as
    ``realtime`` says, with ``network_args`` (the live run's security), the robot file
    (``--robot``) and its deadlines counted by ``budget_clock``; a planner factory of the
    settings builds its own planners and counts its own time."""
    args = ["serve", "planner", "--listen", listen, "--realtime", realtime, *network_args]
    if settings.planner_factory:
        return [*args, "--planner-factory", settings.planner_factory]
    if settings.robot is not None:
        args += ["--robot", str(settings.robot)]
    return [*args, "--budget-clock", budget_clock]


def teleop_args(
    settings: DemoSettings,
    *,
    connect: str,
    listen: str,
    name: str,
    network_args: Sequence[str] = (),
) -> list[str]:
    """``throwopt teleop``'s arguments for the live run: a synthetic operator for
    ``settings.live_s``, planning through ``connect``, listening on ``listen``, its telemetry
    under ``name``, on the robot file's arm (``--robot``)."""
    args = [
        "teleop",
        "--source",
        "synthetic",
        "--seed",
        str(settings.seed),
        "--duration",
        f"{settings.live_s:g}",
        "--connect",
        connect,
        "--listen",
        listen,
        "--name",
        name,
        "--realtime",
        settings.live_realtime,
        *network_args,
    ]
    if settings.max_speed_mps is not None:
        args += ["--max-speed-mps", f"{settings.max_speed_mps:g}"]
    if settings.robot is not None:
        args += ["--robot", str(settings.robot)]
    return args


class _Children:
    """The demo's child processes, each stopped by its own pid (:meth:`stop_all`)."""

    def __init__(self, settings: DemoSettings) -> None:
        self.settings = settings
        self.env: dict[str, str] = {}
        if settings.extra_pythonpath:
            self.env["PYTHONPATH"] = os.pathsep.join(
                [*settings.extra_pythonpath, os.environ.get("PYTHONPATH", "")]
            )
        self.started: list[ChildProcess] = []
        self.pids: dict[str, int] = {}

    def start(self, key: str, args: Sequence[str], name: str) -> ChildProcess:
        child = ChildProcess(args, name=name, env=self.env)
        self.started.append(child)
        self.pids[key] = child.pid
        return child

    def stop_all(self) -> None:
        for child in reversed(self.started):
            code = child.stop()
            logger.info("%s pid %d exited with %s", child.name, child.pid, code)


def _live_run(
    settings: DemoSettings,
    children: _Children,
    network: LiveNetwork,
    stack: contextlib.ExitStack,
    tell: Callable[[str], None],
    timings: dict[str, float],
    start: float,
) -> tuple[dict[str, Any], TelemetryLog]:
    """Steps 1 and 2: the live run's planner service and teleop client; returns what the
    client counted and its telemetry. The Zenoh session and subscriber it opens are closed by
    ``stack``."""
    from throwopt.net.transport import SessionSettings, open_session, telemetry_key

    planner_ep, teleop_ep = network.planner_endpoint, network.teleop_endpoint
    planner = children.start(
        "planner",
        planner_args(
            settings,
            planner_ep,
            budget_clock="wall",
            realtime=settings.live_realtime,
            network_args=network.args("planner"),
        ),
        "planner service",
    )
    tell(f"[1/4] planner service: pid {planner.pid}, {planner_ep} (warming up)")
    planner_ready = planner.wait_event("ready", settings.start_timeout_s)
    timings["planner_ready"] = time.perf_counter() - start
    tell(
        f"      ready after {timings['planner_ready']:.1f} s, "
        f"{scheduling(planner_ready.get('realtime'))}"
    )
    log = TelemetryLog()
    session = open_session(
        SessionSettings(connect=(planner_ep, teleop_ep), config_path=network.config("monitor"))
    )
    stack.callback(session.close)
    name = f"demo-{uuid.uuid4().hex[:6]}"
    subscriber = session.declare_subscriber(telemetry_key(name), log.on_sample)
    stack.callback(_undeclare, subscriber)
    teleop = children.start(
        "teleop",
        teleop_args(
            settings,
            connect=planner_ep,
            listen=teleop_ep,
            name=name,
            network_args=network.args("teleop"),
        ),
        "teleop client",
    )
    tell(
        f"[2/4] teleop client: pid {teleop.pid}, {teleop_ep}, synthetic operator, "
        f"{settings.live_s:g} s live at 100 Hz"
    )
    teleop.wait_event("ready", settings.start_timeout_s)
    live_start = time.monotonic()
    cpu_at_start = {"teleop": process_cpu_s(teleop.pid), "planner": process_cpu_s(planner.pid)}
    stopped: dict[str, Any] | None = None
    while stopped is None:
        try:
            stopped = teleop.wait_event("stopped", 1.0)
        except DemoError:
            if not teleop.is_running:
                raise
            c = log.counts()
            alpha = log.alpha[-1] if log.alpha else math.nan
            tell(
                f"      t={time.monotonic() - live_start:4.1f} s  ticks {c['ticks']:4d}  "
                f"alpha {alpha:4.2f}  throws {c['throws']}  plan replies {c['replies']}  "
                f"accepted {c['accepted']}  dropped {c['dropped']}"
            )
        if time.monotonic() - live_start > settings.live_s + 60.0:
            raise DemoError("the teleop client did not stop after its duration")
    cpu_at_end = {"teleop": process_cpu_s(teleop.pid), "planner": process_cpu_s(planner.pid)}
    live_wall_s = time.monotonic() - live_start
    teleop.stop()
    counters = stopped.get("counters", {})
    live = {
        "counters": counters,
        "ticks": stopped.get("ticks"),
        "late_ticks": stopped.get("late_ticks"),
        "telemetry": log.counts(),
        "check": live_check(counters),
        "realtime": {
            "teleop": stopped.get("realtime"),
            "planner": planner_ready.get("realtime"),
        },
        # each process's CPU time over the live run, from /proc (None: not Linux)
        "cpu_s": {key: cpu_used_s(cpu_at_start[key], cpu_at_end[key]) for key in cpu_at_start},
        "live_wall_s": live_wall_s,
    }
    timings["live"] = time.perf_counter() - start
    tell(
        f"      teleop stopped: {live['telemetry']}, late ticks {live['late_ticks']}, "
        f"{scheduling(stopped.get('realtime'))}"
    )
    planner.stop()
    logger.info("live planner service pid %d stopped", planner.pid)
    return live, log


def _experiment(
    settings: DemoSettings,
    children: _Children,
    arm: tuple[RobotModel, ClientConfig],
    stack: contextlib.ExitStack,
    tell: Callable[[str], None],
) -> Experiment:
    """Step 3: the lock-step experiment on ``arm`` (model, client settings), planned over
    Zenoh by a planner service of its own. Its Zenoh session is closed by ``stack``."""
    from throwopt.experiment.evaluate import run_experiment
    from throwopt.experiment.trials import recorded_trials, synthetic_trials
    from throwopt.net.planclient import ZenohPlanner
    from throwopt.net.transport import SessionSettings, open_session
    from throwopt.planner.request import PlanRequest
    from throwopt.planner.result import Plan

    experiment_ep = endpoint(free_port())
    experiment_planner = children.start(
        "experiment_planner",
        planner_args(
            settings,
            experiment_ep,
            budget_clock=settings.experiment_budget_clock,
            realtime="off",  # lock-step, solving back to back: never at real-time priority
        ),
        "experiment planner service",
    )
    tell(
        f"[3/4] planner service for the experiment: pid {experiment_planner.pid}, "
        f"{experiment_ep} (its deadlines count {settings.experiment_budget_clock} time)"
    )
    experiment_planner.wait_event("ready", settings.start_timeout_s)
    experiment_session = open_session(SessionSettings(connect=(experiment_ep,)))
    stack.callback(experiment_session.close)
    zenoh_planner = ZenohPlanner(experiment_session)

    def solve(request: PlanRequest, deadline_s: float) -> Plan:
        # lock-step: the wall clock is not the robot's; wait for the service's answer, and
        # give the solver the whole deadline as in `throwopt evaluate` (in-process): the
        # service would keep its reply margin and the queue's time out of `timeout_ms`, but
        # here the transport runs outside the simulated robot's clock (the live run above
        # is the real-time test)
        if request.timeout_ms is not None:
            request = dataclasses.replace(request, timeout_ms=request.timeout_ms + 2.0)
        return zenoh_planner.plan(request, timeout_s=max(deadline_s, 5.0))

    trials = synthetic_trials(settings.synthetic_trials, settings.seed + 1)
    skipped: list[str] = []
    if settings.recorded_trials != 0:
        recorded, message = recorded_trials(settings.mocap_dir, limit=settings.recorded_trials)
        trials = recorded + trials
        if message:
            skipped.append(message)
            tell(f"      {message}")
    tell(f"      experiment: {len(trials)} trials x (manual, assist), planned over Zenoh")

    def progress(index: int, count: int, result: Any) -> None:
        a, m = result.assist, result.manual
        tell(
            f"      [{index + 1}/{count}] {result.trial.name:12s} hand "
            f"{result.trial.hand.azimuth_deg:+6.1f} deg  manual {m.azimuth_deg:+7.1f} deg "
            f"{m.speed_mps:5.2f} m/s  assist {a.azimuth_deg:+7.1f} deg {a.speed_mps:5.2f} "
            f"m/s  plan {a.plan_outcome or '-'}"
            + (
                f", re-plan {a.replan_outcome} ({a.replan_change_pct:+.1f} %)"
                if a.replan_outcome
                else ""
            )
        )

    model, config = arm
    return run_experiment(
        trials,
        model=model,
        config=config,
        solve=solve,
        max_speed_mps=settings.max_speed_mps,
        planner_latency_s=settings.planner_latency_s,
        skipped=skipped,
        progress=progress,
    )


def _undeclare(subscriber: Any) -> None:
    with contextlib.suppress(Exception):  # its session may be gone already
        subscriber.undeclare()


def _live_markdown(settings: DemoSettings, live: dict[str, Any], pids: dict[str, int]) -> str:
    """The report's section on the live run and on the experiment's planner service."""
    if settings.planner_factory:
        counted = "the planner factory's own time"
    else:
        counted = f"{settings.experiment_budget_clock} time"
        if settings.experiment_budget_clock == "work":
            counted += (
                " (a 10 ms budget of priced work, as `throwopt evaluate`'s planner: the same "
                "plans on every run and machine, but for the queue's wall time the service "
                "takes out of each budget)"
            )
    return (
        "## The live run\n\n"
        f"Planner service pid {pids['planner']} and teleop client pid {pids['teleop']} as "
        f"separate processes over Zenoh on 127.0.0.1; {settings.live_s:g} s of a synthetic "
        f"operator. Telemetry: {live['telemetry']}; client counters: {live['counters']}.\n\n"
        + live_outcome(live["counters"])
        + " "
        + live_scheduling(live)
        + f"\n\nThe experiment above was planned over Zenoh by a second planner service (pid "
        f"{pids['experiment_planner']}) whose deadlines count {counted}; the live run's "
        "service counts the wall clock, as beside a robot."
    )


def run_demo(settings: DemoSettings, *, say: Callable[[str], None] | None = None) -> DemoResult:
    """Run the demo (see the module docstring); ``say`` gets the progress lines.

    Raises:
        RobotFileError: ``settings.robot`` cannot be used (before anything starts).
        DemoError: a child did not start or the planner never answered.
    """
    from throwopt.experiment.report import FIGURES, write_report
    from throwopt.jsonio import write_json

    tell = say or (lambda line: logger.info("%s", line))
    timings: dict[str, float] = {}
    start = time.perf_counter()
    arm = demo_arm(settings)
    out = Path(settings.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    network = live_network(free_port(), free_port(), secure=settings.secure)
    children = _Children(settings)
    with contextlib.ExitStack() as stack:  # Zenoh closed last-opened first, then every child
        stack.callback(children.stop_all)
        live, log = _live_run(settings, children, network, stack, tell, timings, start)
        experiment = _experiment(settings, children, arm, stack, tell)
        timings["experiment"] = time.perf_counter() - start
        tell("[4/4] report")
        live_png = plot_live(log, out / "live.png")
        report = write_report(
            experiment,
            out,
            model=arm[0],
            title="throwopt demo: manual vs assisted throwing",
            extra_markdown=_live_markdown(settings, live, children.pids),
            extra_figures=(live_png.name,),
            extra_checks={LIVE_CHECK: live["check"]},
        )
        pids = children.pids
        write_json(out / "demo.json", {**experiment.to_json(), "live": live, "pids": pids})
        timings["total"] = time.perf_counter() - start
        figures = tuple(out / f for f in (*FIGURES, live_png.name))
        summary = {
            **experiment.summary,
            "checks": {**experiment.summary["checks"], LIVE_CHECK: live["check"]},
        }
        return DemoResult(report, figures, summary, live, pids, timings)
