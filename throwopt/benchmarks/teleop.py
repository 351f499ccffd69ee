"""``throwopt bench teleop --json OUT``: the real-time client loop for a few seconds.

Runs :class:`throwopt.client.TeleopClient` in real time at 100 Hz (:func:`throwopt.client.run`
paced by :class:`throwopt.clock.RateLimiter` on the monotonic clock), with a mocap thread pushing a
synthetic operator's frames at their own rate into a :class:`~throwopt.client.QueueSource`, the
real AK80 driver and codec, and the simulated AK80s with their real-time physics:

- ``--robot process`` (default): in their own process (:class:`throwopt.simprocess.
  SimulatedRobotProcess`) on a :class:`throwopt.simprocess.LoopbackBus` (TCP on 127.0.0.1), so
  the physics does not compete with the loop for the GIL;
- ``--robot thread``: the earlier set-up, a physics thread in this process on a python-can
  ``virtual`` bus (kept for comparison: its GIL contention is what the process removes).

Measured:

- **period jitter**: ``|t_k - t_{k-1} - period|`` over the ticks [ms], p50 / p99 / max;
- **mocap-to-CAN latency**: from the arrival of the newest mocap frame a tick used to the moment
  that tick's CAN frames were sent [ms] (it includes the wait for the next tick: up to a period).

JSON::

    {"rate_hz", "duration_s", "ticks", "late_ticks", "skipped_ticks", "mode", "robot",
     "period_jitter_ms": {"p50", "p90", "p99", "max"},
     "latency_ms": {"median", "p90", "p99", "max"},
     "tick_work_ms": {"median", "p99", "max"}, "reply_wait_ms": {"median", "p99", "max"},
     "faults", "spin_s", "gil_switch_interval_s", "robot_pid", "robot_t_s"}
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import logging
import sys
import threading
import uuid
from collections.abc import Sequence
from typing import Any

import can
import numpy as np

from throwopt.ak80 import MotorReply
from throwopt.blend import BlendConfig
from throwopt.cli._common import write_json
from throwopt.client import (
    ClientConfig,
    QueueSource,
    TeleopClient,
    ThreadedPlannerPort,
    TickReport,
)
from throwopt.client import run as run_loop
from throwopt.clock import MonotonicClock, RateLimiter
from throwopt.command import MotorCommand
from throwopt.driver import AK80Driver
from throwopt.intent import DetectorConfig, ThrowDetector
from throwopt.model import load_model
from throwopt.physics import ArmSimulator
from throwopt.retarget import Calibration, Retargeter
from throwopt.simbus import SimulatedMotors
from throwopt.simprocess import SimulatedRobotProcess
from throwopt.speedmap import SpeedMap

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["add_arguments", "measure", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", default=None, metavar="PATH", help="write the result as JSON")
    parser.add_argument("--duration-s", type=float, default=3.0, help="how long to run [s]")
    parser.add_argument("--rate-hz", type=float, default=100.0, help="control rate [Hz]")
    parser.add_argument("--seed", type=int, default=5, help="synthetic operator seed")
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
        "--spin-ms", type=float, default=1.0, help="busy-wait before each tick [ms]"
    )
    parser.add_argument(
        "--mode",
        choices=("manual", "assist"),
        default="manual",
        help="assist needs throwopt.planner.Planner (planned on a worker thread)",
    )


def _percentiles(values: np.ndarray, keys: dict[str, float]) -> dict[str, float]:
    if values.size == 0:
        return dict.fromkeys(keys, float("nan"))
    return {name: float(np.percentile(values, q)) for name, q in keys.items()}


def measure(
    *,
    duration_s: float = 3.0,
    rate_hz: float = 100.0,
    seed: int = 5,
    mode: str = "manual",
    robot: str = "process",
    spin_s: float = 1e-3,
    switch_s: float | None = None,
    reply_timeout_s: float = 0.004,
) -> dict[str, Any]:
    """Run the loop for ``duration_s`` [s] and return the figures (see the module docstring).

    Args:
        robot: ``"process"`` or ``"thread"`` (see the module docstring).
        spin_s: The clock's final busy-wait before each tick [s].
        switch_s: GIL switch interval during the run [s]; ``None``: 0.2 ms with the physics
            thread in this process (it must hand the GIL over fast), else Python's default.
    """
    from throwopt.synthetic import random_operator, random_throw, synthesize_throw

    if robot not in ("process", "thread"):
        raise ValueError(f"robot={robot!r} must be 'process' or 'thread'")
    model = load_model()
    rng = np.random.default_rng(seed)
    synthetic = synthesize_throw(random_throw(rng), random_operator(rng), rng)
    recording = synthetic.recording
    calibration = Calibration.from_still(recording)
    q0 = Retargeter(model, calibration).retarget(recording.frame(0))
    clock = MonotonicClock(spin_s=spin_s)
    stop = threading.Event()
    reports: list[TickReport] = []
    fresh: list[TickReport] = []
    work_s: list[float] = []
    reply_wait_s: list[float] = []
    buses: list[can.BusABC] = []
    motors: SimulatedMotors | None = None
    process: SimulatedRobotProcess | None = None
    robot_t_s = float("nan")
    robot_pid: int | None = None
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
            from throwopt.cli.simulate import real_planner

            planner = ThreadedPlannerPort(real_planner(model), clock)
        period = 1.0 / rate_hz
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
        limiter = RateLimiter(rate_hz, clock, name="teleop bench")

        frames_seen = [0]

        def on_tick(report: TickReport) -> None:
            work_s.append(clock.now_s() - report.t_s)
            if client.counters.frames > frames_seen[0]:  # a new frame was used this tick
                fresh.append(report)
            frames_seen[0] = client.counters.frames
            reports.append(report)

        gc_was_enabled = gc.isenabled()
        switch_interval_s = sys.getswitchinterval()
        gc.collect()
        gc.disable()
        sys.setswitchinterval(switch_s)
        try:
            run_loop(client, limiter, duration_s=duration_s, on_tick=on_tick)
        finally:
            sys.setswitchinterval(switch_interval_s)
            if gc_was_enabled:
                gc.enable()
        stop.set()
        feeder.join(timeout=1.0)
        if process is not None:
            robot_t_s = process.snapshot().t_s
    finally:
        stop.set()
        if motors is not None and motors.is_running:
            motors.stop()
        for bus in buses:
            bus.shutdown()
        if process is not None:
            process.stop()
    times = np.array([r.t_s for r in reports])
    jitter_ms = np.abs(np.diff(times) - 1.0 / rate_hz) * 1e3
    latency_ms = np.array(
        [
            (r.commands_sent_s - r.latest_frame_arrival_s) * 1e3
            for r in fresh
            if r.commands_sent_s is not None and r.latest_frame_arrival_s is not None
        ]
    )
    return {
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "mode": mode,
        "robot": robot,
        "ticks": len(reports),
        "late_ticks": limiter.late_count,
        "skipped_ticks": limiter.skipped_ticks,
        "period_jitter_ms": {
            **_percentiles(jitter_ms, {"p50": 50, "p90": 90, "p99": 99}),
            "max": float(jitter_ms.max()) if jitter_ms.size else float("nan"),
        },
        "latency_ms": {
            **_percentiles(latency_ms, {"median": 50, "p90": 90, "p99": 99}),
            "max": float(latency_ms.max()) if latency_ms.size else float("nan"),
        },
        "tick_work_ms": {
            **_percentiles(np.array(work_s) * 1e3, {"median": 50, "p99": 99}),
            "max": float(max(work_s) * 1e3) if work_s else float("nan"),
        },
        "reply_wait_ms": {
            **_percentiles(np.array(reply_wait_s) * 1e3, {"median": 50, "p99": 99}),
            "max": float(max(reply_wait_s) * 1e3) if reply_wait_s else float("nan"),
        },
        "faults": client.counters.motor_faults,
        "spin_s": spin_s,
        "gil_switch_interval_s": switch_s,
        "robot_pid": robot_pid,
        "robot_t_s": robot_t_s,
    }


class _TimedReplies:
    """The driver, timing how long each tick waits for the motors' replies."""

    def __init__(self, driver: AK80Driver, clock: MonotonicClock, out: list[float]) -> None:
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


def run(args: argparse.Namespace) -> int:
    result = measure(
        duration_s=args.duration_s,
        rate_hz=args.rate_hz,
        seed=args.seed,
        mode=args.mode,
        robot=args.robot,
        spin_s=args.spin_ms * 1e-3,
        reply_timeout_s=args.reply_timeout_ms * 1e-3,
    )
    jitter = result["period_jitter_ms"]
    latency = result["latency_ms"]
    print(
        f"teleop loop at {result['rate_hz']:.0f} Hz for {result['duration_s']:.1f} s "
        f"(robot: {result['robot']}): {result['ticks']} ticks, {result['late_ticks']} late, "
        f"{result['faults']} faults"
    )
    print(
        f"  period jitter: p50 {jitter['p50']:.3f} ms, p90 {jitter['p90']:.3f} ms, "
        f"p99 {jitter['p99']:.3f} ms, "
        f"max {jitter['max']:.3f} ms"
    )
    print(
        f"  mocap frame -> CAN frame: median {latency['median']:.2f} ms, p90 {latency['p90']:.2f} "
        f"ms, p99 {latency['p99']:.2f} ms"
    )
    write_json(args.json, result)
    return 0
