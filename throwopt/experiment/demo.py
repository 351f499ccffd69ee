"""``throwopt demo``: the main job end to end on the embedded default.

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
   planned over Zenoh by a second planner service (started when the live run's has stopped) whose
   deadlines count a budget of priced work, as ``throwopt evaluate``'s planner does
   (``serve planner --budget-clock work``): the same plans on every run and machine (but for
   the queue's wall time the service takes out of each budget, which can move a throw by
   ~0.01 deg), where the wall clock lets a loaded machine's stalls decide which throws get one
   (a lost plan and re-plan can drop the speed rank from 0.976 to 0.905); the ball filmed at
   140 Hz and measured as the study did (:mod:`throwopt.experiment.evaluate`). The live run is
   the real-time test;
4. **the report** — ``DIR/report.md`` with the experiment's figures
   (:mod:`throwopt.experiment.report`) and the live run's telemetry (``live.png``).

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
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from throwopt.errors import ThrowoptError
from throwopt.experiment.live import (
    LIVE_CHECK,
    live_check,
    live_network,
    live_outcome,
    live_scheduling,
    scheduling,
)

__all__ = ["ChildProcess", "DemoError", "DemoResult", "DemoSettings", "free_port", "run_demo"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

LOOPBACK = "127.0.0.1"


class DemoError(ThrowoptError):
    """A part of the demo failed to start or to answer."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOOPBACK, 0))
        return int(sock.getsockname()[1])


def _endpoint(port: int) -> str:
    return f"tcp/{LOOPBACK}:{port}"


class ChildProcess:
    """``throwopt <args>`` as a child process; its JSON stdout lines are collected as events.

    Stopped only through its own pid: SIGTERM, then SIGKILL if it does not exit in time.
    """

    def __init__(self, args: Sequence[str], *, name: str, env: dict[str, str] | None = None):
        full_env = dict(os.environ)
        full_env["PYTHONUNBUFFERED"] = "1"
        full_env.update(env or {})
        self.name = name
        self.args = list(args)
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import sys; from throwopt.cli import main; sys.exit(main())",
                *self.args,
            ],
            env=full_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.seen: list[dict[str, Any]] = []
        self.stderr: list[str] = []
        self._threads = [
            threading.Thread(target=self._pump_stdout, daemon=True),
            threading.Thread(target=self._pump_stderr, daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        logger.info("%s started, pid %d: throwopt %s", name, self.pid, " ".join(self.args))

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    @property
    def is_running(self) -> bool:
        return self.process.poll() is None

    def _pump_stdout(self) -> None:
        assert self.process.stdout is not None  # set by Popen(stdout=PIPE)
        for line in self.process.stdout:
            with contextlib.suppress(ValueError):
                event = json.loads(line)
                if isinstance(event, dict):
                    self.events.put(event)

    def _pump_stderr(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.stderr.append(line)
            del self.stderr[:-200]

    def wait_event(self, name: str, timeout_s: float) -> dict[str, Any]:
        """The first event ``{"event": name}``; raises :class:`DemoError` after ``timeout_s``."""
        for event in self.seen:
            if event.get("event") == name:
                return event
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                event = self.events.get(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                if not self.is_running and self.events.empty():
                    break
                continue
            self.seen.append(event)
            if event.get("event") == name:
                return event
        tail = "".join(self.stderr[-15:])
        raise DemoError(
            f"{self.name} (pid {self.pid}) gave no {name!r} within {timeout_s:.0f} s "
            f"(exit code {self.process.poll()}); its last error output:\n{tail}"
        )

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGTERM this pid, wait; SIGKILL this pid if needed. Returns the exit code."""
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                logger.warning("%s pid %d ignored SIGTERM: SIGKILL", self.name, self.pid)
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGKILL)
                self.process.wait(timeout_s)
        for thread in self._threads:
            thread.join(2.0)
        return self.process.returncode


def _used(start_s: float | None, end_s: float | None) -> float | None:
    return None if start_s is None or end_s is None else end_s - start_s


def _cpu_s(pid: int) -> float | None:
    """The CPU time the process ``pid`` has used so far (user + system, its threads) [s], from
    ``/proc/PID/stat``; ``None`` where that cannot be read."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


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


@dataclass(frozen=True, slots=True)
class DemoResult:
    """What the demo did (``summary``: the experiment's, its ``checks`` with the live run's)."""

    report_path: Path
    figures: tuple[Path, ...]
    summary: dict[str, Any]
    live: dict[str, Any]
    pids: dict[str, int]
    timings_s: dict[str, float] = field(default_factory=dict)


class _TelemetryLog:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.t_s: list[float] = []
        self.alpha: list[float] = []
        self.pitch_rad: list[float] = []
        self.events: list[tuple[float, str]] = []

    def on_sample(self, sample: Any) -> None:
        from throwopt.net.wire import WireError, decode_telemetry

        try:
            tick = decode_telemetry(sample.payload.to_bytes())
        except WireError:
            return
        with self.lock:
            self.t_s.append(tick.t_s)
            self.alpha.append(tick.alpha)
            self.pitch_rad.append(tick.q_cmd_rad[0] if tick.q_cmd_rad else math.nan)
            for event in tick.events:
                self.events.append((tick.t_s, event))

    def counts(self) -> dict[str, int]:
        with self.lock:
            names = [e for _, e in self.events]
        return {
            "ticks": len(self.t_s),
            "throws": sum(n == "throw_started" for n in names),
            "accepted": sum(n == "plan_accepted" for n in names),
            "replies": sum(n.startswith("plan_reply:") for n in names),
            "dropped": sum(n in ("plan_late", "plan_failed", "plan_rejected") for n in names),
        }


def _plot_live(log: _TelemetryLog, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    with log.lock:
        t = np.array(log.t_s, dtype=float)
        alpha = np.array(log.alpha, dtype=float)
        pitch = np.degrees(np.array(log.pitch_rad, dtype=float))
        events = list(log.events)
    t0 = t[0] if t.size else 0.0
    fig, (ax_a, ax_q) = plt.subplots(2, 1, figsize=(9, 4.6), sharex=True)
    ax_a.plot(t - t0, alpha, color="#d62728")
    ax_a.set_ylabel("alpha")
    ax_a.set_ylim(-0.05, 1.1)
    ax_q.plot(t - t0, pitch, color="k", lw=1)
    ax_q.set_ylabel("shoulder pitch cmd [deg]")
    ax_q.set_xlabel("time since the client started [s]")
    styles = {"throw_started": ("#1f77b4", "--"), "plan_accepted": ("#2ca02c", "-")}
    for when, name in events:
        if name in styles:
            colour, ls = styles[name]
            for ax in (ax_a, ax_q):
                ax.axvline(when - t0, color=colour, ls=ls, lw=0.8)
    ax_a.set_title(
        "Live run (teleop and planner as separate processes over Zenoh): alpha and "
        "shoulder pitch\nblue dashed: throw detected, green: plan accepted",
        fontsize=9,
    )
    for ax in (ax_a, ax_q):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_demo(settings: DemoSettings, *, say: Callable[[str], None] | None = None) -> DemoResult:
    """Run the demo (see the module docstring); ``say`` gets the progress lines.

    Raises:
        DemoError: a child did not start or the planner never answered.
    """
    from throwopt.experiment.evaluate import run_experiment
    from throwopt.experiment.report import write_report
    from throwopt.experiment.trials import recorded_trials, synthetic_trials
    from throwopt.net.planclient import ZenohPlanner
    from throwopt.net.transport import SessionSettings, open_session, telemetry_key
    from throwopt.planner.request import PlanRequest
    from throwopt.planner.result import Plan

    tell = say or (lambda line: logger.info("%s", line))
    timings: dict[str, float] = {}
    start = time.perf_counter()
    out = Path(settings.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    network = live_network(free_port(), free_port(), secure=settings.secure)
    planner_ep, teleop_ep = network.planner_endpoint, network.teleop_endpoint
    env: dict[str, str] = {}
    if settings.extra_pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(
            [*settings.extra_pythonpath, os.environ.get("PYTHONPATH", "")]
        )
    children: list[ChildProcess] = []
    pids: dict[str, int] = {}
    session = None
    experiment_session = None
    subscriber = None
    log = _TelemetryLog()

    def start_planner(
        endpoint: str, key: str, name: str, budget_clock: str, realtime: str
    ) -> ChildProcess:
        """``throwopt serve planner`` on ``endpoint``, its deadlines counted by
        ``budget_clock`` (a planner factory of the settings' counts its own), scheduled as
        ``realtime`` says."""
        args = ["serve", "planner", "--listen", endpoint, "--realtime", realtime]
        args += network.args("planner") if key == "planner" else []  # the live run's
        if settings.planner_factory:
            args += ["--planner-factory", settings.planner_factory]
        else:
            args += ["--budget-clock", budget_clock]
        child = ChildProcess(args, name=name, env=env)
        children.append(child)
        pids[key] = child.pid
        return child

    try:
        planner = start_planner(
            planner_ep, "planner", "planner service", "wall", settings.live_realtime
        )
        tell(f"[1/4] planner service: pid {planner.pid}, {planner_ep} (warming up)")
        planner_ready = planner.wait_event("ready", settings.start_timeout_s)
        timings["planner_ready"] = time.perf_counter() - start
        tell(
            f"      ready after {timings['planner_ready']:.1f} s, "
            f"{scheduling(planner_ready.get('realtime'))}"
        )

        session = open_session(
            SessionSettings(connect=(planner_ep, teleop_ep), config_path=network.config("monitor"))
        )
        name = f"demo-{uuid.uuid4().hex[:6]}"
        subscriber = session.declare_subscriber(telemetry_key(name), log.on_sample)
        teleop = ChildProcess(
            [
                "teleop",
                "--source",
                "synthetic",
                "--seed",
                str(settings.seed),
                "--duration",
                f"{settings.live_s:g}",
                "--connect",
                planner_ep,
                "--listen",
                teleop_ep,
                "--name",
                name,
                "--realtime",
                settings.live_realtime,
                *network.args("teleop"),
            ]
            + (
                []
                if settings.max_speed_mps is None
                else ["--max-speed-mps", f"{settings.max_speed_mps:g}"]
            ),
            name="teleop client",
            env=env,
        )
        children.append(teleop)
        pids["teleop"] = teleop.pid
        tell(
            f"[2/4] teleop client: pid {teleop.pid}, {teleop_ep}, synthetic operator, "
            f"{settings.live_s:g} s live at 100 Hz"
        )
        teleop.wait_event("ready", settings.start_timeout_s)
        live_start = time.monotonic()
        cpu_at_start = {"teleop": _cpu_s(teleop.pid), "planner": _cpu_s(planner.pid)}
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
        cpu_at_end = {"teleop": _cpu_s(teleop.pid), "planner": _cpu_s(planner.pid)}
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
            "cpu_s": {key: _used(cpu_at_start[key], cpu_at_end[key]) for key in cpu_at_start},
            "live_wall_s": live_wall_s,
        }
        timings["live"] = time.perf_counter() - start
        tell(
            f"      teleop stopped: {live['telemetry']}, late ticks {live['late_ticks']}, "
            f"{scheduling(stopped.get('realtime'))}"
        )

        planner.stop()
        logger.info("live planner service pid %d stopped", planner.pid)
        experiment_ep = _endpoint(free_port())
        experiment_planner = start_planner(
            experiment_ep,
            "experiment_planner",
            "experiment planner service",
            settings.experiment_budget_clock,
            "off",  # lock-step, solving back to back: never at real-time priority
        )
        tell(
            f"[3/4] planner service for the experiment: pid {experiment_planner.pid}, "
            f"{experiment_ep} (its deadlines count {settings.experiment_budget_clock} time)"
        )
        experiment_planner.wait_event("ready", settings.start_timeout_s)
        experiment_session = open_session(SessionSettings(connect=(experiment_ep,)))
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

        experiment = run_experiment(
            trials,
            solve=solve,
            max_speed_mps=settings.max_speed_mps,
            planner_latency_s=settings.planner_latency_s,
            skipped=skipped,
            progress=progress,
        )
        timings["experiment"] = time.perf_counter() - start
        tell("[4/4] report")
        live_png = _plot_live(log, out / "live.png")
        extra = (
            "## The live run\n\n"
            f"Planner service pid {pids['planner']} and teleop client pid {pids['teleop']} as "
            f"separate processes over Zenoh on 127.0.0.1; {settings.live_s:g} s of a synthetic "
            f"operator. Telemetry: {live['telemetry']}; client counters: {live['counters']}.\n\n"
            + live_outcome(live["counters"])
            + " "
            + live_scheduling(live)
            + f"\n\nThe experiment above was planned over Zenoh by a second planner service (pid "
            f"{pids['experiment_planner']}) whose deadlines count "
            + (
                "the planner factory's own time"
                if settings.planner_factory
                else f"{settings.experiment_budget_clock} time"
                + (
                    " (a 10 ms budget of priced work, as `throwopt evaluate`'s planner: the same "
                    "plans on every run and machine, but for the queue's wall time the service "
                    "takes out of each budget)"
                    if settings.experiment_budget_clock == "work"
                    else ""
                )
            )
            + "; the live run's service counts the wall clock, as beside a robot."
        )
        report = write_report(
            experiment,
            out,
            title="throwopt demo: manual vs assisted throwing",
            extra_markdown=extra,
            extra_figures=(live_png.name,),
            extra_checks={LIVE_CHECK: live["check"]},
        )
        from throwopt.experiment.report import FIGURES
        from throwopt.jsonio import write_json

        write_json(out / "demo.json", {**experiment.to_json(), "live": live, "pids": pids})
        timings["total"] = time.perf_counter() - start
        figures = tuple(out / f for f in (*FIGURES, live_png.name))
        summary = {
            **experiment.summary,
            "checks": {**experiment.summary["checks"], LIVE_CHECK: live["check"]},
        }
        return DemoResult(report, figures, summary, live, pids, timings)
    finally:
        if subscriber is not None:
            with contextlib.suppress(Exception):
                subscriber.undeclare()
        if session is not None:
            session.close()
        if experiment_session is not None:
            experiment_session.close()
        for child in reversed(children):
            code = child.stop()
            logger.info("%s pid %d exited with %s", child.name, child.pid, code)
