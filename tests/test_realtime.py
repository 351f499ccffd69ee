"""Real-time scheduling of the programs (throwopt.services.realtime).

What this machine allows is probed on its own (a bare ``os.sched_setscheduler`` in a child
process), then compared with what :func:`apply_realtime` reports and with what the OS says of
the process's threads afterwards. Every test that asks for ``SCHED_FIFO`` for real does it in a
child process: the test process keeps its normal scheduler.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import textwrap

import pytest
from service_doubles import ROOT, planner_process

from throwopt.cli import main
from throwopt.errors import ConfigError
from throwopt.services import realtime
from throwopt.services.realtime import (
    PRIORITIES,
    RealtimeRefusedError,
    apply_realtime,
    apply_realtime_to_process,
    parse_cpus,
)

pytestmark = pytest.mark.skipif(
    not hasattr(os, "sched_setscheduler"), reason="needs Linux scheduling calls"
)

PORT = 7761


def _python(code: str, timeout_s: float = 60.0) -> str:
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def _os_allows_fifo(priority: int) -> bool:
    """Whether this machine lets a process take SCHED_FIFO at ``priority``, by asking the OS
    directly in a child process."""
    out = _python(
        f"""
        import os
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({priority}))
            print("yes")
        except PermissionError:
            print("no")
        """
    )
    return out.strip() == "yes"


def refuse_sched_setscheduler(pid: int, policy: int, param: object) -> None:
    """Test double of ``os.sched_setscheduler``: the OS refuses, as for a user without
    CAP_SYS_NICE."""
    raise PermissionError(errno.EPERM, os.strerror(errno.EPERM))


def test_policy_on_this_machine_matches_what_the_os_reports() -> None:
    allowed = _os_allows_fifo(PRIORITIES["teleop"])
    out = _python(
        """
        import json, os, threading
        from throwopt.services.realtime import apply_realtime, normal_priority
        stop = threading.Event()
        early = threading.Thread(target=stop.wait)
        early.start()
        grant = apply_realtime("auto", priority=30)
        later = {}
        def record():
            later["policy"] = os.sched_getscheduler(0)
            later["priority"] = os.sched_getparam(0).sched_priority
        thread = threading.Thread(target=record)
        thread.start(); thread.join()
        with normal_priority() as lowered:
            inside = os.sched_getscheduler(0)
        print(json.dumps({
            "grant": grant.to_json(),
            "main": os.sched_getscheduler(0),
            "main_priority": os.sched_getparam(0).sched_priority,
            "early": os.sched_getscheduler(early.native_id),
            "later": later,
            "lowered": lowered,
            "inside": inside,
            "after": os.sched_getscheduler(0),
            "fifo": os.SCHED_FIFO,
            "other": os.SCHED_OTHER,
        }))
        stop.set()
        """
    )
    seen = json.loads(out)
    grant = seen["grant"]
    expected = seen["fifo"] if allowed else seen["other"]
    assert grant["policy"] == ("fifo" if allowed else "other"), grant
    assert seen["main"] == expected, seen
    assert seen["early"] == expected, "a thread started before the call must be set too"
    assert seen["later"]["policy"] == expected, "a thread started after must inherit it"
    assert seen["after"] == expected, "normal_priority must restore the policy"
    if allowed:
        assert grant["priority"] == 30 and seen["main_priority"] == 30
        assert seen["later"]["priority"] == 30
        assert grant["threads"] >= 2 and grant["refused"] is None
        assert seen["lowered"] is True and seen["inside"] == seen["other"]
    else:
        assert grant["priority"] is None and "SCHED_FIFO" in grant["refused"]
        assert seen["lowered"] is False


def test_another_process_gets_every_thread_set() -> None:
    """The simulated arm's process: set from its parent, by pid."""
    allowed = _os_allows_fifo(PRIORITIES["sim_arm"])
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import threading, time; threading.Thread(target=time.sleep, args=(30,)).start(); "
            "print('up', flush=True); time.sleep(30)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "up"
        grant = apply_realtime_to_process(child.pid, "auto", priority=PRIORITIES["sim_arm"])
        tasks = [int(t) for t in os.listdir(f"/proc/{child.pid}/task")]
        policies = {os.sched_getscheduler(t) for t in tasks}
        assert len(tasks) >= 2
        assert policies == {os.SCHED_FIFO if allowed else os.SCHED_OTHER}, policies
        assert grant.is_realtime is allowed and grant.threads == (len(tasks) if allowed else 0)
        assert os.sched_getscheduler(0) == os.SCHED_OTHER, "the caller must keep its own"
    finally:
        os.kill(child.pid, 9)
        child.wait(10)


def test_refused_auto_warns_once_and_runs_at_normal_priority(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(os, "sched_setscheduler", refuse_sched_setscheduler)
    before = os.sched_getscheduler(0)
    with caplog.at_level("WARNING", logger=realtime.__name__):
        grant = apply_realtime("auto", priority=30)
    assert grant.policy == "other" and grant.priority is None and grant.threads == 0
    assert grant.refused is not None and "Operation not permitted" in grant.refused
    assert "CAP_SYS_NICE" in grant.refused
    warnings = [r for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "normal priority" in warnings[0].getMessage()
    assert os.sched_getscheduler(0) == before
    with pytest.raises(RealtimeRefusedError, match="--realtime on: SCHED_FIFO priority 30"):
        apply_realtime("on", priority=30)


def test_no_scheduling_call_is_refused_too(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(os, "sched_setscheduler")
    grant = apply_realtime("auto", priority=20)
    assert grant.policy == "other" and grant.refused is not None
    assert "this OS has no SCHED_FIFO" in grant.refused
    with pytest.raises(RealtimeRefusedError):
        apply_realtime("on", priority=20)


def test_off_asks_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "sched_setscheduler", refuse_sched_setscheduler)
    grant = apply_realtime("off", priority=20)
    assert grant.refused is None and grant.threads == 0 and grant.policy == "other"
    assert grant.cpus == tuple(sorted(os.sched_getaffinity(0)))


@pytest.mark.parametrize(
    ("mode", "priority", "cpus", "match"),
    [
        ("maybe", 20, None, "must be one of auto, on, off"),
        ("auto", 0, None, "1..99"),
        ("auto", 100, None, "1..99"),
        ("auto", True, None, "1..99"),
        ("auto", 20, (), "names no CPU"),
        ("auto", 20, (10_000,), "may use only CPUs"),
    ],
)
def test_bad_values_raise(mode: str, priority: int, cpus: tuple[int, ...] | None, match: str):
    with pytest.raises(ConfigError, match=match):
        apply_realtime(mode, priority=priority, cpus=cpus)


def test_parse_cpus() -> None:
    assert parse_cpus("1,0,1") == (0, 1)
    assert parse_cpus(" 0 ") == (0,)
    for text in ("", "a", "0,,1", "-1", "1.5", "0;1"):
        with pytest.raises(Exception, match="comma-separated list of CPU numbers"):
            parse_cpus(text)


@pytest.fixture
def restore_process_settings():
    """``main()`` sets the GIL switch interval; put this process's back."""
    interval = sys.getswitchinterval()
    yield
    sys.setswitchinterval(interval)


@pytest.mark.parametrize(
    "argv",
    [
        ["serve", "planner", "--listen", f"tcp/127.0.0.1:{PORT}", "--realtime", "on"],
        ["teleop", "--connect", f"tcp/127.0.0.1:{PORT}", "--realtime", "on", "--duration", "1"],
    ],
)
def test_cli_on_refused_is_one_line_and_exit_2(
    argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    restore_process_settings: None,
) -> None:
    monkeypatch.setattr(os, "sched_setscheduler", refuse_sched_setscheduler)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "error: --realtime on: SCHED_FIFO priority" in err[0]
    program = "planner" if argv[0] == "serve" else "teleop"
    assert f"priority {PRIORITIES[program]}:" in err[0]


@pytest.mark.parametrize(
    "extra",
    [
        ["--realtime", "maybe"],
        ["--rt-priority", "0"],
        ["--rt-priority", "100"],
        ["--rt-priority", "x"],
        ["--cpus", "a,b"],
        ["--cpus", ""],
        ["--cpus", "-1"],
    ],
)
@pytest.mark.parametrize("program", [["serve", "planner"], ["teleop"]])
def test_cli_bad_values_exit_2(
    program: list[str], extra: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exited:
        main([*program, *extra])
    assert exited.value.code == 2
    assert extra[0] in capsys.readouterr().err


def test_cli_cpu_not_on_this_machine_exit_2(
    capsys: pytest.CaptureFixture[str], restore_process_settings: None
) -> None:
    assert main(["serve", "planner", "--listen", f"tcp/127.0.0.1:{PORT}", "--cpus", "4096"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cpus 4096: this process may use only CPUs" in err[0], err


def test_planner_service_says_what_it_got() -> None:
    """The ready and stopped lines carry the grant; the OS agrees with it, thread by thread."""
    allowed = _os_allows_fifo(PRIORITIES["planner"])
    with planner_process(PORT + 1, "--workers", "2") as service:
        ready = service.wait_event("ready", 60.0)
        tasks = [int(t) for t in os.listdir(f"/proc/{service.pid}/task")]
        policies = {os.sched_getscheduler(t) for t in tasks}
        assert service.terminate() == 0
        stopped = service.wait_event("stopped", 10.0)
    grant = ready["realtime"]
    assert grant["mode"] == "auto" and grant == stopped["realtime"]
    assert grant["policy"] == ("fifo" if allowed else "other")
    assert grant["priority"] == (PRIORITIES["planner"] if allowed else None)
    # the workers and Zenoh's threads started after the call: each inherited it
    assert len(tasks) >= 3
    assert policies == {os.SCHED_FIFO if allowed else os.SCHED_OTHER}, policies
    assert stopped["cpu_s"] > 0.0


def test_scope_gives_the_process_back_as_it_was() -> None:
    """A program run inside another process (as the tests do) leaves no thread real-time."""
    allowed = _os_allows_fifo(PRIORITIES["teleop"])
    out = _python(
        """
        import argparse, json, os, threading
        from throwopt.services.realtime import realtime_scope
        stop = threading.Event()
        with realtime_scope(argparse.Namespace(), "teleop") as grant:
            inside = os.sched_getscheduler(0)
            thread = threading.Thread(target=stop.wait)  # inherits it, outlives the scope
            thread.start()
        print(json.dumps({
            "policy": grant.policy,
            "inside": inside,
            "main": os.sched_getscheduler(0),
            "thread": os.sched_getscheduler(thread.native_id),
            "fifo": os.SCHED_FIFO,
            "other": os.SCHED_OTHER,
        }))
        stop.set()
        """
    )
    seen = json.loads(out)
    assert seen["policy"] == ("fifo" if allowed else "other")
    assert seen["inside"] == (seen["fifo"] if allowed else seen["other"])
    assert seen["main"] == seen["thread"] == seen["other"], seen
