"""Real-time scheduling of a program: ``SCHED_FIFO`` and CPU affinity for the whole process.

A live throw is assisted only when the control loop and the planner run when they are due: on
a machine with more runnable threads than cores the normal scheduler lets a tick or a solve
wait hundreds of milliseconds (``docs/handover.md``). :func:`apply_realtime` asks the OS for
real-time priority for **every thread of the process** (each task in ``/proc/self/task``, the
calling thread first) and, if given, pins them to CPUs; threads started afterwards (Zenoh's,
the plan-request worker, the planner's workers) inherit both, as they would under ``chrt -f``.
It runs at the very start of a program, before the session and the threads exist.

The mode (``--realtime``):

* ``auto`` (the default): try; if the OS refuses (no ``CAP_SYS_NICE`` or ``RLIMIT_RTPRIO``,
  not Linux), log one warning line and run at normal priority, as before. A robot's deployment
  that grants the right gets real-time priority without a further option; a laptop without it
  still runs.
* ``on``: real-time priority is required; refused, the program ends with one line and exit
  status 2 (:class:`RealtimeRefusedError`) before it opens anything.
* ``off``: the normal scheduler (an offline experiment, or a shared machine one must not take).

The priorities (:data:`PRIORITIES`; ``--rt-priority`` overrides): the simulated arm's process
35 (it stands for motors that always answer within their 4 ms), the teleop program 30 (its loop
must pre-empt a solve, not wait for it), the planner service 20. What runs at real-time
priority must sleep most of the time, or it starves the machine (``sched_rt_runtime_us`` may
not throttle it), and here each thread does:

* the teleop loop sleeps to each 10 ms tick and spins only its last 1 ms;
* the plan-request worker and Zenoh's threads block on their queues and sockets;
* the planner's workers block on the request queue and solve a short request (a deadline of a
  few ms) at a time; a long request (a deadline over ``--long-request-ms``, or none: seconds of
  solving) is solved at normal priority (:func:`normal_priority`);
* the simulated motors block on the bus for at most one 0.5 ms physics step.

:class:`RealtimeGrant` says what the process got; the programs put it in their JSON lines.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from throwopt.errors import ConfigError

__all__ = [
    "MODES",
    "PRIORITIES",
    "RealtimeGrant",
    "RealtimeRefusedError",
    "add_realtime_arguments",
    "apply_realtime",
    "apply_realtime_to_process",
    "normal_priority",
    "parse_cpus",
    "realtime_from_args",
    "realtime_scope",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The values of ``--realtime`` (see the module docstring).
MODES = ("auto", "on", "off")
#: The ``SCHED_FIFO`` priority of each program (1..99; higher pre-empts lower).
PRIORITIES = {"sim_arm": 35, "teleop": 30, "planner": 20}


class RealtimeRefusedError(ConfigError):
    """``--realtime on`` and the OS refused real-time priority or the CPU affinity."""


@dataclass(frozen=True, slots=True)
class RealtimeGrant:
    """What a process got from :func:`apply_realtime`.

    Attributes:
        mode: The mode asked for (one of :data:`MODES`).
        policy: ``"fifo"`` (``SCHED_FIFO``) or ``"other"`` (the normal scheduler).
        priority: The ``SCHED_FIFO`` priority in force (``None`` under ``"other"``).
        cpus: The CPUs the process runs on (``None``: unknown, not Linux).
        threads: Threads of the process that the call set (later ones inherit it).
        refused: Why the OS refused what was asked (``None``: nothing refused).
    """

    mode: str
    policy: str
    priority: int | None
    cpus: tuple[int, ...] | None
    threads: int
    refused: str | None = None

    @property
    def is_realtime(self) -> bool:
        return self.policy == "fifo"

    def to_json(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "policy": self.policy,
            "priority": self.priority,
            "cpus": None if self.cpus is None else list(self.cpus),
            "threads": self.threads,
            "refused": self.refused,
        }


def parse_cpus(text: str) -> tuple[int, ...]:
    """``"0,1"`` -> ``(0, 1)``: an argparse ``type`` for ``--cpus`` (CPU numbers >= 0)."""
    fields = [f.strip() for f in text.split(",")]
    cpus = []
    for field in fields:
        if not field.isdigit():
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a comma-separated list of CPU numbers (e.g. 0,1)"
            )
        cpus.append(int(field))
    return tuple(sorted(set(cpus)))


def _priority(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= value <= 99:
        raise argparse.ArgumentTypeError(f"{value} must be a SCHED_FIFO priority in 1..99")
    return value


def add_realtime_arguments(parser: argparse.ArgumentParser, program: str) -> None:
    """``--realtime``, ``--rt-priority`` and ``--cpus`` of the program ``program`` (a key of
    :data:`PRIORITIES`)."""
    default = PRIORITIES[program]
    parser.add_argument(
        "--realtime",
        choices=MODES,
        default="auto",
        help="SCHED_FIFO for the whole process: auto tries and, if the OS refuses, warns and "
        "runs at normal priority (default); on: refused is an error (exit 2); off: the normal "
        "scheduler",
    )
    parser.add_argument(
        "--rt-priority",
        type=_priority,
        default=default,
        metavar="N",
        help=f"the SCHED_FIFO priority, 1..99 (default {default}: the teleop program 30 above "
        "the planner service 20)",
    )
    parser.add_argument(
        "--cpus",
        type=parse_cpus,
        default=None,
        metavar="LIST",
        help="pin the process to these CPUs, e.g. 0 or 0,1 (default: every CPU it may use)",
    )


def realtime_from_args(args: argparse.Namespace, program: str) -> RealtimeGrant:
    """:func:`apply_realtime` with the options of ``program`` (a key of :data:`PRIORITIES`;
    its defaults for options ``args`` does not have)."""
    return apply_realtime(
        getattr(args, "realtime", "auto"),
        priority=getattr(args, "rt_priority", PRIORITIES[program]),
        cpus=getattr(args, "cpus", None),
    )


@contextlib.contextmanager
def realtime_scope(args: argparse.Namespace, program: str) -> Iterator[RealtimeGrant]:
    """:func:`realtime_from_args` for a program's ``run``: on the way out every thread of the
    process that holds the granted priority (the inherited ones too) gets the scheduler and
    the CPUs the calling thread had before. A program exits there anyway; a caller that runs
    the program inside its own process (a test) gets that process back as it was."""
    policy, param = _policy_of(0)
    cpus_before = _affinity(0)
    grant = realtime_from_args(args, program)
    try:
        yield grant
    finally:
        if grant.threads:
            _restore(grant, policy, param, cpus_before)


def _policy_of(task: int) -> tuple[int | None, Any]:
    try:
        return os.sched_getscheduler(task), os.sched_getparam(task)
    except (AttributeError, OSError):
        return None, None


def _restore(
    grant: RealtimeGrant, policy: int | None, param: Any, cpus: tuple[int, ...] | None
) -> None:
    if policy is None:
        return
    for task in _tasks(0):
        try:
            now, now_param = _policy_of(task)
            if now != os.SCHED_FIFO or now_param.sched_priority != grant.priority:
                continue
            os.sched_setscheduler(task, policy, param)
            if cpus is not None and grant.cpus is not None and grant.cpus != cpus:
                os.sched_setaffinity(task, set(cpus))
        except OSError as exc:  # a thread that ended meanwhile
            logger.debug("restoring thread %d: %s", task, exc)


def apply_realtime(mode: str, *, priority: int, cpus: Sequence[int] | None = None) -> RealtimeGrant:
    """Ask the OS for ``SCHED_FIFO`` at ``priority`` (and the affinity ``cpus``) for every
    thread of this process, as ``mode`` says (see the module docstring).

    Raises:
        ConfigError: A bad ``mode`` or ``priority``, or a CPU this process may not use.
        RealtimeRefusedError: ``mode="on"`` and the OS refused.
    """
    return apply_realtime_to_process(0, mode, priority=priority, cpus=cpus)


def apply_realtime_to_process(
    pid: int, mode: str, *, priority: int, cpus: Sequence[int] | None = None
) -> RealtimeGrant:
    """:func:`apply_realtime` for the process ``pid`` (0: this one): each of its threads."""
    if mode not in MODES:
        raise ConfigError(f"realtime mode {mode!r} must be one of {', '.join(MODES)}")
    if isinstance(priority, bool) or not isinstance(priority, int) or not 1 <= priority <= 99:
        raise ConfigError(f"priority={priority!r} must be a SCHED_FIFO priority in 1..99")
    tasks = _tasks(pid)
    allowed = _affinity(tasks[0])
    if cpus is not None:
        wanted = tuple(sorted(set(int(c) for c in cpus)))
        if not wanted:
            raise ConfigError("--cpus names no CPU")
        if allowed is not None and not set(wanted) <= set(allowed):
            raise ConfigError(
                f"--cpus {','.join(map(str, wanted))}: this process may use only CPUs "
                f"{','.join(map(str, allowed))}"
            )
    if mode == "off":
        return RealtimeGrant(mode, *_current(tasks[0], allowed), threads=0)
    refused: str | None = None
    done = 0
    try:
        for index, task in enumerate(tasks):
            try:
                if cpus is not None:
                    os.sched_setaffinity(task, set(int(c) for c in cpus))
                os.sched_setscheduler(task, os.SCHED_FIFO, os.sched_param(priority))
                done += 1
            except ProcessLookupError:
                if index == 0:
                    raise
                continue  # a thread that ended meanwhile
    except (PermissionError, OSError, AttributeError, NotImplementedError) as exc:
        refused = _reason(exc, priority, cpus)
    if refused is not None and mode == "on":
        raise RealtimeRefusedError(f"--realtime on: {refused}")
    grant = RealtimeGrant(mode, *_current(tasks[0], _affinity(tasks[0])), done, refused)
    if refused is not None:
        logger.warning("real-time priority refused, running at normal priority: %s", refused)
    else:
        logger.info("SCHED_FIFO priority %d on %d thread(s), cpus %s", priority, done, grant.cpus)
    return grant


@contextlib.contextmanager
def normal_priority() -> Iterator[bool]:
    """The calling thread at the normal scheduler for a ``with`` block (a long piece of work
    a real-time thread must not hold a CPU for), then back; yields whether it changed."""
    try:
        policy = os.sched_getscheduler(0)
        param = os.sched_getparam(0)
    except (AttributeError, OSError):
        yield False
        return
    if policy not in (getattr(os, "SCHED_FIFO", -1), getattr(os, "SCHED_RR", -1)):
        yield False
        return
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError as exc:
        logger.debug("normal priority refused in %s: %s", threading.current_thread().name, exc)
        yield False
        return
    try:
        yield True
    finally:
        try:
            os.sched_setscheduler(0, policy, param)
        except OSError as exc:  # raising back needs the right that lowering did not
            logger.warning("could not restore real-time priority: %s", exc)


def _tasks(pid: int) -> list[int]:
    """The threads of ``pid`` (0: this process), its main or calling thread first."""
    first = threading.get_native_id() if pid == 0 else pid
    folder = f"/proc/{'self' if pid == 0 else pid}/task"
    try:
        others = sorted(int(t) for t in os.listdir(folder) if int(t) != first)
    except (OSError, ValueError):
        others = []
    return [first, *others]


def _affinity(task: int) -> tuple[int, ...] | None:
    try:
        return tuple(sorted(os.sched_getaffinity(task)))
    except (AttributeError, OSError):
        return None


def _current(task: int, cpus: tuple[int, ...] | None) -> tuple[str, int | None, Any]:
    """(policy, priority, cpus) of ``task`` now."""
    try:
        policy = os.sched_getscheduler(task)
        priority = os.sched_getparam(task).sched_priority
    except (AttributeError, OSError):
        return "other", None, cpus
    if policy == getattr(os, "SCHED_FIFO", None):
        return "fifo", int(priority), cpus
    return "other", None, cpus


def _reason(exc: BaseException, priority: int, cpus: Sequence[int] | None) -> str:
    if isinstance(exc, AttributeError | NotImplementedError):
        return "this OS has no SCHED_FIFO through os.sched_setscheduler"
    what = f"SCHED_FIFO priority {priority}"
    if cpus is not None:
        what += f" on cpus {','.join(map(str, cpus))}"
    hint = (
        " (needs root, CAP_SYS_NICE or an rtprio limit: ulimit -r)"
        if isinstance(exc, PermissionError)
        else ""
    )
    return f"{what}: {exc.strerror or exc}{hint}" if isinstance(exc, OSError) else f"{what}: {exc}"
