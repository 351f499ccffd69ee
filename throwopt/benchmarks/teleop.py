"""``throwopt bench teleop --json OUT``: the real-time client loop, next to an empty paced loop.

Runs :class:`throwopt.teleop.client.TeleopClient` in real time at 100 Hz (:func:`throwopt.teleop.client.run`
paced by :class:`throwopt.teleop.clock.RateLimiter` on :class:`throwopt.teleop.clock.MonotonicClock`), with a
mocap thread pushing a synthetic operator's frames at their own rate into a
:class:`~throwopt.teleop.source.QueueSource`, the real AK80 driver and codec, and the simulated AK80s
with their real-time physics:

- ``--robot process`` (default): in their own process (:class:`throwopt.sim.process.
  SimulatedRobotProcess`) on a :class:`throwopt.sim.loopback.LoopbackBus` (TCP on 127.0.0.1), so
  the physics does not compete with the loop for the GIL;
- ``--robot thread``: a physics thread in this process on a python-can ``virtual`` bus (kept for
  comparison: its GIL contention is what the process removes).

Each repeat (``--repeats``, default 3) runs, under the same conditions (robot running, mocap
thread feeding, same clock, limiter and real-time settings), first an **empty loop** (the rate
limiter and nothing else) and then the **teleop loop**, ``--duration-s`` each. The empty loop is
the floor the machine itself sets (OS timer and scheduler, hypervisor stalls); the teleop loop
minus that floor is our own cost. Figures, per loop:

- **period error** ``|t_k - t_{k-1} - period|`` over consecutive tick starts [ms]
  (``period_jitter_ms``);
- **tick work**: from the tick's start to the limiter's sleep [ms] (for the teleop loop:
  retarget, detect, blend, CAN encode and send, the wait for the four replies);
- **wake error**: how long after its tick the clock handed control back [ms] (the OS/VM part);
- for the teleop loop, **faults**: ticks whose motor replies missed ``--reply-timeout-ms`` (on a
  machine that stalls for longer than that, they do); the bench counts them and clears the
  client's safe state at once, so the run goes on measuring the teleop step;
- for the teleop loop, **mocap-to-CAN latency**: from the arrival of the newest mocap frame a
  tick used to the moment that tick's CAN frames were sent [ms] (it includes the wait for the
  next tick, up to a period), and **tick-to-CAN**: from the tick's start to the send [ms].

Top-level figures are the medians over the repeats of each run's percentile; ``runs`` holds
every run. ``target`` says whether the target p99 <= 1 ms holds and, if not, whether the empty
loop already misses it (then no change to the loop body can meet it on this machine).

JSON::

    {"rate_hz", "duration_s", "repeats", "mode", "robot", "ticks", "late_ticks",
     "skipped_ticks", "faults",
     "period_jitter_ms": {"p50", "p90", "p99", "max"},
     "latency_ms": {"median", "p90", "p99", "max"},
     "tick_to_can_ms", "tick_work_ms", "wake_error_ms", "reply_wait_ms": {"p50", "p90", "p99",
     "max"},
     "empty_loop": {"ticks", "late_ticks", "skipped_ticks", "period_jitter_ms", "tick_work_ms",
     "wake_error_ms"},
     "target": {"p99_ms", "is_met", "is_met_by_empty_loop", "verdict"},
     "runs": [{"teleop": {...}, "empty_loop": {...}}, ...],
     "realtime": {"cpus", "fifo_priority", "is_gc_frozen", "is_gc_disabled", "refused"},
     "spin_s", "gil_switch_interval_s", "robot_pid", "robot_t_s"}
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import threading
import uuid
from collections.abc import Mapping, Sequence
from typing import Any

import can
import numpy as np

from throwopt.errors import ConfigError
from throwopt.jsonio import write_json
from throwopt.motors.ak80 import MotorReply
from throwopt.motors.command import MotorCommand
from throwopt.motors.driver import AK80Driver
from throwopt.operator.config import DetectorConfig
from throwopt.operator.intent import ThrowDetector
from throwopt.operator.retarget import Calibration, Retargeter
from throwopt.options import non_negative_int, positive_float
from throwopt.robot.model import load_model
from throwopt.sim.motors import SimulatedMotors
from throwopt.sim.physics import ArmSimulator
from throwopt.sim.process import SimulatedRobotProcess
from throwopt.teleop.blend import BlendConfig
from throwopt.teleop.client import TeleopClient, TickReport
from throwopt.teleop.client import run as run_loop
from throwopt.teleop.clock import (
    DEFAULT_SPIN_S,
    Clock,
    MonotonicClock,
    RateLimiter,
    RealtimeSettings,
    realtime_section,
)
from throwopt.teleop.config import ClientConfig
from throwopt.teleop.plannerport import ThreadedPlannerPort
from throwopt.teleop.source import QueueSource
from throwopt.teleop.speedmap import SpeedMap

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "TARGET_P99_MS",
    "add_arguments",
    "measure",
    "median_of_runs",
    "period_errors_ms",
    "run",
    "summarize_ms",
    "verdict",
]

TARGET_P99_MS = 1.0
"""The target: period jitter p99 <= 1 ms at 100 Hz."""

_KEYS = {"p50": 50.0, "p90": 90.0, "p99": 99.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", default=None, metavar="PATH", help="write the result as JSON")
    parser.add_argument(
        "--duration-s", type=float, default=3.0, help="how long each loop runs per repeat [s]"
    )
    parser.add_argument(
        "--repeats", type=int, default=3, help="empty + teleop runs; figures are medians"
    )
    parser.add_argument("--rate-hz", type=positive_float, default=100.0, help="control rate [Hz]")
    parser.add_argument("--seed", type=non_negative_int, default=5, help="synthetic operator seed")
    parser.add_argument(
        "--reply-timeout-ms", type=float, default=4.0, help="motor reply deadline per tick [ms]"
    )
    parser.add_argument(
        "--robot",
        choices=("process", "thread"),
        default="process",
        help="simulated robot in its own process (default) or as a thread in this one",
    )
    parser.add_argument(
        "--spin-ms",
        type=float,
        default=DEFAULT_SPIN_S * 1e3,
        help="busy-wait before each tick [ms] (0: OS sleep only)",
    )
    parser.add_argument(
        "--cpu",
        type=int,
        action="append",
        default=None,
        metavar="N",
        help="pin the loop thread to CPU N (repeatable; default: no pinning)",
    )
    parser.add_argument(
        "--fifo-priority",
        type=int,
        default=None,
        metavar="P",
        help="run the loop thread SCHED_FIFO at priority P (1..99) if permitted",
    )
    parser.add_argument(
        "--keep-gc",
        action="store_true",
        help="leave the cyclic GC on during the loops (default: frozen and off)",
    )
    parser.add_argument(
        "--mode",
        choices=("manual", "assist"),
        default="manual",
        help="assist needs throwopt.planner.Planner (planned on a worker thread)",
    )


# ------------------------------------------------------------------------------------ figures
def summarize_ms(values_ms: Sequence[float] | np.ndarray) -> dict[str, float]:
    """p50, p90, p99 and max of ``values_ms`` (NaN for no values) [ms]."""
    values = np.asarray(values_ms, dtype=float)
    if values.size == 0:
        return dict.fromkeys((*_KEYS, "max"), float("nan"))
    out = {name: float(np.percentile(values, q)) for name, q in _KEYS.items()}
    out["max"] = float(values.max())
    return out


def period_errors_ms(tick_starts_s: Sequence[float] | np.ndarray, period_s: float) -> np.ndarray:
    """``|t_k - t_{k-1} - period|`` [ms] for consecutive tick starts ``t`` [s]."""
    times = np.asarray(tick_starts_s, dtype=float)
    if times.size < 2:
        return np.zeros(0)
    return np.abs(np.diff(times) - period_s) * 1e3


def median_of_runs(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Element-wise median over runs of the same shape (nested dicts of numbers), ignoring
    NaN (a run without a value); labels (str, bool, None) are taken from the first run."""
    if not runs:
        raise ConfigError("median_of_runs needs at least one run")
    first = runs[0]
    out: dict[str, Any] = {}
    for key, value in first.items():
        if isinstance(value, Mapping):
            out[key] = median_of_runs([run[key] for run in runs])
        elif isinstance(value, bool) or value is None or isinstance(value, str):
            out[key] = value
        else:
            values = np.array([float(run[key]) for run in runs])
            finite = values[np.isfinite(values)]
            out[key] = float(np.median(finite)) if finite.size else float("nan")
    return out


def verdict(teleop_p99_ms: float, empty_p99_ms: float, target_p99_ms: float) -> dict[str, Any]:
    """Whether the target holds, and what sets the p99 when it does not."""
    is_met = bool(teleop_p99_ms <= target_p99_ms)
    is_met_by_empty = bool(empty_p99_ms <= target_p99_ms)
    if is_met:
        text = f"met: teleop p99 {teleop_p99_ms:.3f} ms <= {target_p99_ms:g} ms"
    elif not is_met_by_empty:
        text = (
            f"not met on this machine: teleop p99 {teleop_p99_ms:.3f} ms, and an empty paced "
            f"loop already has p99 {empty_p99_ms:.3f} ms > {target_p99_ms:g} ms (the machine's "
            "floor: no change to the loop body can meet the target here)"
        )
    else:
        text = (
            f"not met: teleop p99 {teleop_p99_ms:.3f} ms > {target_p99_ms:g} ms while an empty "
            f"loop holds p99 {empty_p99_ms:.3f} ms (the loop body is the cost)"
        )
    return {
        "p99_ms": target_p99_ms,
        "is_met": is_met,
        "is_met_by_empty_loop": is_met_by_empty,
        "verdict": text,
    }


def _loop_figures(
    starts_s: Sequence[float],
    work_s: Sequence[float],
    wake_s: Sequence[float],
    limiter: RateLimiter,
) -> dict[str, Any]:
    return {
        "ticks": len(starts_s),
        "late_ticks": limiter.late_count,
        "skipped_ticks": limiter.skipped_ticks,
        "period_jitter_ms": summarize_ms(period_errors_ms(starts_s, limiter.period_s)),
        "tick_work_ms": summarize_ms(np.asarray(work_s) * 1e3),
        "wake_error_ms": summarize_ms(np.asarray(wake_s) * 1e3),
    }


def _empty_loop(clock: Clock, rate_hz: float, duration_s: float) -> dict[str, Any]:
    """The rate limiter alone for ``duration_s`` [s]: the machine's floor."""
    limiter = RateLimiter(rate_hz, clock, name="empty bench loop")
    starts: list[float] = []
    work: list[float] = []
    wake: list[float] = []
    start = clock.now_s()
    limiter.reset()
    while True:
        now = clock.now_s()
        if now - start >= duration_s - 1e-12:
            break
        if starts:
            wake.append(limiter.last_wake_error_s)
        starts.append(now)
        work.append(clock.now_s() - now)
        limiter.sleep()
    return _loop_figures(starts, work, wake, limiter)


# ---------------------------------------------------------------------------------- the bench
def measure(
    *,
    duration_s: float = 3.0,
    rate_hz: float = 100.0,
    seed: int = 5,
    mode: str = "manual",
    robot: str = "process",
    spin_s: float = DEFAULT_SPIN_S,
    switch_s: float | None = None,
    reply_timeout_s: float = 0.004,
    repeats: int = 1,
    realtime: RealtimeSettings | None = None,
) -> dict[str, Any]:
    """Run the empty and the teleop loop ``repeats`` times, ``duration_s`` [s] each, and return
    the figures (see the module docstring).

    Args:
        robot: ``"process"`` or ``"thread"`` (see the module docstring).
        spin_s: The clock's final busy-wait before each tick [s].
        switch_s: GIL switch interval during the run [s]; ``None``: 0.2 ms with the physics
            thread in this process (it must hand the GIL over fast), else Python's default.
        repeats: How many (empty loop, teleop loop) pairs to run (>= 1).
        realtime: What to ask the OS for the loop thread (default: GC frozen and off, no
            pinning, the normal scheduler).
    """
    from throwopt.operator.synthetic import random_operator, random_throw, synthesize_throw

    if robot not in ("process", "thread"):
        raise ConfigError(f"robot={robot!r} must be 'process' or 'thread'")
    if repeats < 1:
        raise ConfigError(f"repeats={repeats} must be >= 1")
    if not duration_s > 0.0:
        raise ConfigError(f"duration_s={duration_s} must be > 0 s")
    realtime = realtime if realtime is not None else RealtimeSettings(disable_gc=True)
    model = load_model()
    rng = np.random.default_rng(seed)
    synthetic = synthesize_throw(random_throw(rng), random_operator(rng), rng)
    recording = synthetic.recording
    calibration = Calibration.from_still(recording)
    q0 = Retargeter(model, calibration).retarget(recording.frame(0))
    clock = MonotonicClock(spin_s=spin_s)
    stop = threading.Event()
    runs: list[dict[str, Any]] = []
    buses: list[can.BusABC] = []
    motors: SimulatedMotors | None = None
    process: SimulatedRobotProcess | None = None
    feeder: threading.Thread | None = None
    robot_t_s = float("nan")
    robot_pid: int | None = None
    faults = 0
    realtime_status: dict[str, Any] = {}
    if switch_s is None:
        switch_s = 2e-4 if robot == "thread" else sys.getswitchinterval()
    try:
        if robot == "process":
            process = SimulatedRobotProcess(
                [float(x) for x in q0],
                can_ids=model.arm.can_ids,
                models=[a or "AK80-9" for a in model.actuators],
            )
            process.start()
            robot_pid = process.pid
            client_bus: can.BusABC = process.open_bus()
        else:
            channel = f"throwopt-bench-teleop-{uuid.uuid4().hex}"
            motor_bus = can.Bus(interface="virtual", channel=channel)
            buses.append(motor_bus)
            client_bus = can.Bus(interface="virtual", channel=channel)
            motors = SimulatedMotors(
                motor_bus,
                ArmSimulator(model, q0),
                can_ids=model.arm.can_ids,
                models=[a or "AK80-9" for a in model.actuators],
                clock=clock.now_s,
            )
            motors.start()
        buses.append(client_bus)
        driver = AK80Driver.for_robot(client_bus, model, clock=clock.now_s)
        driver.enter_motor_mode(timeout_s=0.5)
        source = QueueSource(clock)
        planner = None
        if mode == "assist":
            from throwopt.sim.lockstep import real_planner

            planner = ThreadedPlannerPort(real_planner(model), clock)
        period = 1.0 / rate_hz
        reply_wait_s: list[float] = []
        timed_driver = _TimedReplies(driver, clock, reply_wait_s)
        client = TeleopClient(
            model,
            source=source,
            motors=timed_driver,
            clock=clock,
            retargeter=Retargeter(model, calibration),
            # the client plans from the first forecast only: no refits inside the loop
            detector=ThrowDetector(DetectorConfig(refit_interval_s=1e6)),
            speed_map=SpeedMap(lambda az, el: 7.0),
            planner=planner,
            config=ClientConfig(
                mode=mode,
                period_s=period,
                blend=_blend_config(period),
                reply_timeout_s=reply_timeout_s,
                # the client is not ticked between repeats: no loss of mocap to watch for
                mocap_timeout_s=None,
            ),
            initial_q_rad=q0,
        )

        def feed() -> None:
            start = clock.now_s()
            t0 = float(recording.t_s[0])
            index = 0
            while not stop.is_set():
                position = index % len(recording)
                lap = index // len(recording)
                offset_s = float(recording.t_s[position]) - t0
                due = start + lap * (recording.duration_s + 0.01) + offset_s
                wait_s = due - clock.now_s()
                if wait_s > 0.0:
                    stop.wait(wait_s)  # OS sleep: no spinning that would steal the loop's GIL
                    continue
                frame = recording.frame(position)
                if lap:  # the recording again, later: time keeps going forward
                    frame = dataclasses.replace(
                        frame, t_s=frame.t_s + lap * (recording.duration_s + 0.01)
                    )
                source.push(frame)
                index += 1

        feeder = threading.Thread(target=feed, name="bench-mocap", daemon=True)
        feeder.start()

        switch_interval_s = sys.getswitchinterval()
        sys.setswitchinterval(switch_s)
        try:
            with realtime_section(realtime) as status:
                realtime_status = dataclasses.asdict(status)
                for _ in range(repeats):
                    empty = _empty_loop(clock, rate_hz, duration_s)
                    source.poll(clock.now_s())  # frames that queued meanwhile: not this run's
                    reply_wait_s.clear()
                    if client.is_safe_state:  # a fault in the previous run: start afresh
                        client.clear_fault()
                    teleop = _teleop_loop(client, clock, rate_hz, duration_s, reply_wait_s)
                    runs.append({"teleop": teleop, "empty_loop": empty})
        finally:
            sys.setswitchinterval(switch_interval_s)
        faults = client.counters.motor_faults
        stop.set()
        feeder.join(timeout=1.0)
        if process is not None:
            robot_t_s = process.snapshot().t_s
    finally:
        stop.set()
        if feeder is not None and feeder.is_alive():
            feeder.join(timeout=1.0)
        if motors is not None and motors.is_running:
            motors.stop()
        for bus in buses:
            bus.shutdown()
        if process is not None:
            process.stop()
    teleop_median = median_of_runs([r["teleop"] for r in runs])
    empty_median = median_of_runs([r["empty_loop"] for r in runs])
    return {
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "repeats": repeats,
        "mode": mode,
        "robot": robot,
        **teleop_median,
        "faults": faults,  # over all runs (the per-run median is in runs[i]["teleop"])
        "empty_loop": empty_median,
        "target": verdict(
            teleop_median["period_jitter_ms"]["p99"],
            empty_median["period_jitter_ms"]["p99"],
            TARGET_P99_MS,
        ),
        "runs": runs,
        "realtime": realtime_status,
        "spin_s": spin_s,
        "gil_switch_interval_s": switch_s,
        "robot_pid": robot_pid,
        "robot_t_s": robot_t_s,
    }


def _teleop_loop(
    client: TeleopClient,
    clock: Clock,
    rate_hz: float,
    duration_s: float,
    reply_wait_s: list[float],
) -> dict[str, Any]:
    limiter = RateLimiter(rate_hz, clock, name="teleop bench")
    reports: list[TickReport] = []
    fresh: list[TickReport] = []
    work: list[float] = []
    wake: list[float] = []
    frames_seen = [client.counters.frames]
    faults_before = client.counters.motor_faults
    safe_ticks = [0]

    def on_tick(report: TickReport) -> None:
        work.append(clock.now_s() - report.t_s)
        if reports:
            wake.append(limiter.last_wake_error_s)  # of the sleep before this tick
        if client.counters.frames > frames_seen[0]:  # a new frame was used this tick
            fresh.append(report)
        frames_seen[0] = client.counters.frames
        reports.append(report)
        if report.is_safe_state:  # a motor fault (a reply late past its deadline): counted,
            safe_ticks[0] += 1  # then manual control resumes so the run keeps measuring
            client.clear_fault()  # the teleop step rather than the safe state's

    run_loop(client, limiter, duration_s=duration_s, on_tick=on_tick)
    figures = _loop_figures([r.t_s for r in reports], work, wake, limiter)
    figures["faults"] = client.counters.motor_faults - faults_before
    figures["safe_ticks"] = safe_ticks[0]
    latency_ms = [
        (r.commands_sent_s - r.latest_frame_arrival_s) * 1e3
        for r in fresh
        if r.commands_sent_s is not None and r.latest_frame_arrival_s is not None
    ]
    latency = summarize_ms(latency_ms)
    figures["latency_ms"] = {
        "median": latency["p50"],
        "p90": latency["p90"],
        "p99": latency["p99"],
        "max": latency["max"],
    }
    figures["tick_to_can_ms"] = summarize_ms(
        [(r.commands_sent_s - r.t_s) * 1e3 for r in reports if r.commands_sent_s is not None]
    )
    figures["reply_wait_ms"] = summarize_ms(np.asarray(reply_wait_s) * 1e3)
    return figures


class _TimedReplies:
    """The driver, timing how long each tick waits for the motors' replies."""

    def __init__(self, driver: AK80Driver, clock: Clock, out: list[float]) -> None:
        self.driver = driver
        self.clock = clock
        self.out = out

    def send_commands(self, commands: Sequence[MotorCommand]) -> None:
        self.driver.send_commands(commands)

    def collect_replies(self, *, timeout_s: float | None = None) -> tuple[MotorReply, ...]:
        start = self.clock.now_s()
        try:
            return self.driver.collect_replies(timeout_s=timeout_s)
        finally:
            self.out.append(self.clock.now_s() - start)

    def safe_stop(self) -> tuple[int, ...]:
        return self.driver.safe_stop()


def _blend_config(period_s: float) -> BlendConfig:
    return BlendConfig(period_s=period_s)


def _line(name: str, figures: Mapping[str, float], unit: str = "ms") -> str:
    return (
        f"  {name:<26s} p50 {figures['p50']:7.3f}  p90 {figures['p90']:7.3f}  "
        f"p99 {figures['p99']:7.3f}  max {figures['max']:7.3f} {unit}"
    )


def run(args: argparse.Namespace) -> int:
    realtime = RealtimeSettings(
        cpus=tuple(args.cpu) if args.cpu else None,
        fifo_priority=args.fifo_priority,
        freeze_gc=True,
        disable_gc=not args.keep_gc,
    )
    result = measure(
        duration_s=args.duration_s,
        rate_hz=args.rate_hz,
        seed=args.seed,
        mode=args.mode,
        robot=args.robot,
        spin_s=args.spin_ms * 1e-3,
        reply_timeout_s=args.reply_timeout_ms * 1e-3,
        repeats=args.repeats,
        realtime=realtime,
    )
    empty = result["empty_loop"]
    latency = result["latency_ms"]
    print(
        f"teleop loop at {result['rate_hz']:.0f} Hz, {result['repeats']} x "
        f"{result['duration_s']:.1f} s (robot: {result['robot']}, spin "
        f"{result['spin_s'] * 1e3:.2f} ms); medians over the repeats:"
    )
    print(
        f"  teleop: {result['ticks']:.0f} ticks, {result['late_ticks']:.0f} late, "
        f"{result['skipped_ticks']:.0f} skipped; {result['faults']} faults in all"
    )
    print(_line("empty loop period error", empty["period_jitter_ms"]))
    print(_line("teleop period error", result["period_jitter_ms"]))
    print(_line("empty loop wake error", empty["wake_error_ms"]))
    print(_line("teleop wake error", result["wake_error_ms"]))
    print(_line("teleop tick work", result["tick_work_ms"]))
    print(_line("  of which reply wait", result["reply_wait_ms"]))
    print(_line("tick start -> CAN frame", result["tick_to_can_ms"]))
    print(
        _line(
            "mocap frame -> CAN frame",
            {"p50": latency["median"], **{k: latency[k] for k in ("p90", "p99", "max")}},
        )
    )
    for message in result["realtime"].get("refused", ()):
        print(f"  real-time setting refused: {message}")
    print(f"  target p99 <= {result['target']['p99_ms']:g} ms: {result['target']['verdict']}")
    write_json(args.json, result)
    return 0
