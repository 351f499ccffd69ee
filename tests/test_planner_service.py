"""The planner service as a separate process on loopback Zenoh: bad input, statuses, a slow
planner, load, two processes on one key, graceful shutdown, and the real planner end to end."""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import json
import threading
import time

import numpy as np
import pytest
import zenoh
from service_doubles import (
    FAILED_AZIMUTH_DEG,
    INVALID_ELEVATION_DEG,
    RAISING_AZIMUTH_DEG,
    TIMEOUT_AZIMUTH_DEG,
    FakePlanner,
    ServedPlanner,
    ServiceProcess,
    endpoint,
    free_port,
    in_process_planner,
    planner_process,
    poll,
    session,
    wait_until_served,
)
from test_wire import MALFORMED

from throwopt.net.planclient import ZenohPlanner
from throwopt.net.transport import PLAN_KEY
from throwopt.net.wire import ErrorCode, decode_error, decode_plan, encode_request
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus

pytestmark = pytest.mark.timeout(120)

REQUEST = PlanRequest(azimuth_deg=10.0, elevation_deg=25.0, speed_mps=4.0)
READY_TIMEOUT_S = 60.0


@pytest.fixture
def service(planner_service: ServedPlanner) -> tuple[ServiceProcess, zenoh.Session, ZenohPlanner]:
    """The fake planner's service process, a session connected to it and a planner on that."""
    zsession = planner_service.session
    return planner_service.process, zsession, ZenohPlanner(zsession, timeout_s=0.5)


def _raw_query(zsession: zenoh.Session, payload: bytes | None, timeout_s: float = 2.0):
    if payload is None:
        return list(zsession.get(PLAN_KEY, timeout=timeout_s))
    return list(zsession.get(PLAN_KEY, payload=payload, timeout=timeout_s))


@pytest.mark.slow
def test_every_malformed_payload_gets_one_error_reply_and_the_service_keeps_serving(service):
    process, zsession, planner = service
    assert len(MALFORMED) > 100
    codes: dict[str, int] = {}
    for label, payload in [*MALFORMED, ("no payload", None)]:
        replies = _raw_query(zsession, payload)
        assert len(replies) == 1, f"{label}: {len(replies)} replies"
        err = replies[0].err
        assert err is not None, f"{label}: not an error reply"
        error = decode_error(err.payload.to_bytes())
        assert error.code is not ErrorCode.INTERNAL, f"{label}: {error}"
        assert error.status is PlanStatus.INVALID and error.message, label
        codes[error.code.value] = codes.get(error.code.value, 0) + 1
    print(f"{len(MALFORMED) + 1} malformed payloads -> error codes {codes}")
    assert {"malformed", "out_of_range", "unsupported_version", "too_large", "wrong_schema"} <= set(
        codes
    )
    plan = planner.plan(REQUEST, timeout_s=1.0)
    assert plan.status is PlanStatus.OK, plan.message
    assert process.process.poll() is None


@pytest.mark.slow
def test_each_status_maps_to_its_reply(service):
    _, zsession, planner = service
    cases = {
        PlanRequest(0.0, 20.0, 5.0): (PlanStatus.OK, False),
        PlanRequest(0.0, 20.0, 30.0): (PlanStatus.INFEASIBLE, False),
        PlanRequest(FAILED_AZIMUTH_DEG, 20.0, 5.0): (PlanStatus.FAILED, True),
        PlanRequest(TIMEOUT_AZIMUTH_DEG, 20.0, 5.0): (PlanStatus.TIMEOUT, True),
        PlanRequest(0.0, INVALID_ELEVATION_DEG, 5.0): (PlanStatus.INVALID, True),
        PlanRequest(RAISING_AZIMUTH_DEG, 20.0, 5.0): (PlanStatus.FAILED, True),
    }
    for request, (status, is_error) in cases.items():
        plan, info = planner.plan_with_info(request, timeout_s=1.0)
        assert plan.status is status, (request, plan.message)
        assert info.got_reply and info.is_error_reply is is_error, request
        assert plan.message or status is PlanStatus.OK
    plan = planner.plan(PlanRequest(RAISING_AZIMUTH_DEG, 20.0, 5.0), timeout_s=1.0)
    assert plan.message.startswith("internal: ") and "exploded" in plan.message
    infeasible = planner.plan(PlanRequest(0.0, 20.0, 30.0), timeout_s=1.0)
    assert infeasible.max_speed_mps == 8.0
    # the raw replies: plan reply vs error reply with the documented codes
    replies = _raw_query(zsession, encode_request(PlanRequest(FAILED_AZIMUTH_DEG, 20.0, 5.0)))
    assert decode_error(replies[0].err.payload.to_bytes()).code is ErrorCode.PLANNER_FAILED
    replies = _raw_query(zsession, encode_request(REQUEST))
    ok_plan = decode_plan(replies[0].ok.payload.to_bytes())
    assert ok_plan.frames is not None and ok_plan.frames.count == 60


@pytest.mark.slow
def test_slow_planner_misses_the_deadline_cleanly():
    port = free_port()
    with planner_process(port, "--test-delay-ms", "60") as process:
        process.wait_event("ready", READY_TIMEOUT_S)
        zsession = session(connect=[endpoint(port)])
        try:
            planner = ZenohPlanner(zsession)
            wait_until_served(planner)
            late = []
            for _ in range(5):
                start = time.perf_counter()
                plan = planner.plan(REQUEST, timeout_s=0.010)
                late.append(1e3 * (time.perf_counter() - start))
                assert plan.status is PlanStatus.TIMEOUT, plan.message
                assert "within 10.0 ms" in plan.message
            print(f"10 ms deadline against a 60 ms planner returned after {max(late):.1f} ms max")
            # it returns at its own deadline, not when the 60 ms planner answers; one return
            # was seen at 54 ms in a full-suite run (a stall of this 2-vCPU VM), hence the median
            assert float(np.median(late)) < 25.0 and max(late) < 100.0, late
            # the late replies that arrive afterwards are not mistaken for the next answer
            plan = planner.plan(REQUEST, timeout_s=1.0)
            assert plan.status is PlanStatus.OK
            assert dataclasses.replace(plan.request, timeout_ms=None) == REQUEST  # (its budget)
        finally:
            zsession.close()


def _percentiles(values_ms: list[float]) -> dict[str, float]:
    array = np.asarray(values_ms)
    return {
        "n": float(array.size),
        "p50": float(np.percentile(array, 50)),
        "p90": float(np.percentile(array, 90)),
        "p99": float(np.percentile(array, 99)),
        "max": float(array.max()),
    }


def _load(planners: list[ZenohPlanner], threads_per_client: int, per_thread: int, period_s: float):
    """Every client's threads query at once, each every ``period_s`` (0: back to back)."""
    results: list[tuple[PlanStatus, float, PlanRequest, PlanRequest | None]] = []
    lock = threading.Lock()

    def worker(planner: ZenohPlanner, seed: int) -> None:
        rng = np.random.default_rng(seed)
        next_s = time.perf_counter() + float(rng.uniform(0, period_s))
        for _ in range(per_thread):
            delay_s = next_s - time.perf_counter()
            if delay_s > 0:
                time.sleep(delay_s)  # pacing of an open-loop load, not synchronisation
            next_s += period_s
            request = PlanRequest(float(rng.uniform(-60, 60)), 20.0, float(rng.uniform(1, 7)))
            plan, info = planner.plan_with_info(request)
            with lock:
                results.append((plan.status, info.roundtrip_ms, request, plan.request))

    threads = [
        threading.Thread(target=worker, args=(planner, 10 * i + j))
        for i, planner in enumerate(planners)
        for j in range(threads_per_client)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(90)
    assert len(results) == len(threads) * per_thread
    bad = [r for r in results if r[0] is not PlanStatus.OK]
    assert not bad, f"{len(bad)} lost or failed replies, e.g. {bad[:3]}"
    # the echo carries the solver's budget (the query's, less the queue and the reply margin)
    assert all(
        got is not None and dataclasses.replace(got, timeout_ms=None) == sent
        for _, _, sent, got in results
    ), "a reply answered another request"
    return _percentiles([r[1] for r in results])


@pytest.mark.slow
def test_several_clients_and_threads_lose_no_replies():
    port = free_port()
    with planner_process(port, "--workers", "2") as process:
        process.wait_event("ready", READY_TIMEOUT_S)
        sessions = [session(connect=[endpoint(port)]) for _ in range(3)]
        try:
            planners = [ZenohPlanner(s, timeout_s=1.0) for s in sessions]
            for planner in planners:
                wait_until_served(planner)
            # 3 clients x 2 threads, each a query every 20 ms (300 queries/s in all)
            paced = _load(planners, 2, 50, 0.020)
            print(f"load paced: 3 sessions x 2 threads x 50 queries at 50 Hz, roundtrip_ms {paced}")
            # the same back to back: saturation, no reply may be lost
            saturated = _load(planners, 3, 40, 0.0)
            print(f"load saturated: 3 sessions x 3 threads x 40 queries, roundtrip_ms {saturated}")
            # what is held is that no reply is lost or crossed (in _load); the round trip is
            # printed, and measured by `throwopt bench plan --via zenoh`, not here
            assert paced["n"] == 3 * 2 * 50 and saturated["n"] == 3 * 3 * 40, (paced, saturated)
        finally:
            for zsession in sessions:
                zsession.close()


@pytest.mark.slow
def test_two_planner_processes_serve_one_key():
    ports = [free_port(), free_port()]
    first = planner_process(ports[0], "--name", "planner-a")
    second = planner_process(ports[1], "--name", "planner-b")
    try:
        first.wait_event("ready", READY_TIMEOUT_S)
        second.wait_event("ready", READY_TIMEOUT_S)
        zsession = session(connect=[endpoint(p) for p in ports])
        try:
            planner = ZenohPlanner(zsession, timeout_s=1.0)
            wait_until_served(planner)

            def both_answer() -> set[str]:
                replies = list(
                    zsession.get(
                        PLAN_KEY,
                        payload=encode_request(REQUEST),
                        target=zenoh.QueryTarget.ALL,
                        consolidation=zenoh.ConsolidationMode.NONE,
                        timeout=1.0,
                    )
                )
                return {json.loads(r.ok.payload.to_bytes())["server"] for r in replies if r.ok}

            servers = poll(lambda: both_answer() == {"planner-a", "planner-b"}, timeout_s=10.0)
            assert servers, "both processes should answer a query sent to all queryables"
            # an ordinary query goes to one of them and gets exactly one answer
            replies = list(zsession.get(PLAN_KEY, payload=encode_request(REQUEST), timeout=1.0))
            assert len(replies) == 1 and replies[0].ok is not None
            # one dies: the other carries on
            first.kill()
            served_by_b = poll(
                lambda: planner.plan_with_info(REQUEST, timeout_s=0.5)[1].server == "planner-b",
                timeout_s=10.0,
            )
            assert served_by_b
            statuses = [planner.plan_with_info(REQUEST)[0].status for _ in range(50)]
            assert statuses.count(PlanStatus.OK) == 50
        finally:
            zsession.close()
    finally:
        first.kill()
        second.kill()


@pytest.mark.slow
def test_a_hedged_query_takes_the_first_usable_plan_of_two_planners():
    # one planner answers at once and never has a plan, the other takes 20 ms per plan
    ports = [free_port(), free_port()]
    broken = planner_process(
        ports[0], "--name", "planner-broken", factory="service_doubles:BrokenPlanner"
    )
    slow = planner_process(ports[1], "--name", "planner-slow", "--test-delay-ms", "20")
    try:
        broken.wait_event("ready", READY_TIMEOUT_S)
        slow.wait_event("ready", READY_TIMEOUT_S)
        zsession = session(connect=[endpoint(p) for p in ports])
        try:

            def servers() -> set[str]:
                replies = zsession.get(
                    PLAN_KEY,
                    payload=encode_request(REQUEST),
                    target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE,
                    timeout=1.0,
                )
                return {
                    decode_error(r.err.payload.to_bytes()).server
                    if r.err
                    else json.loads(r.ok.payload.to_bytes())["server"]
                    for r in replies
                }

            # both reachable (each answers a query sent to all)
            assert poll(lambda: servers() == {"planner-broken", "planner-slow"}, timeout_s=20.0)
            hedged = ZenohPlanner(zsession, timeout_s=0.5, target="all")
            # the broken planner's error reply comes first every time: it is passed over
            results = [hedged.plan_with_info(REQUEST) for _ in range(20)]
            assert [plan.status for plan, _ in results] == [PlanStatus.OK] * 20
            assert {info.server for _, info in results} == {"planner-slow"}
            # nothing usable from either: the first error says why
            plan, info = hedged.plan_with_info(PlanRequest(FAILED_AZIMUTH_DEG, 20.0, 5.0))
            assert plan.status is PlanStatus.FAILED and info.is_error_reply
            assert plan.message.startswith("planner_failed: fake"), plan.message
            # and within the deadline nothing usable: the broken planner's answer, not silence
            # (18 ms: the slow one sleeps 20 ms; this test failed once in a full run of the
            # suite with 10 ms here, and passed alone three times after)
            plan = hedged.plan(REQUEST, timeout_s=0.018)
            assert plan.status is PlanStatus.FAILED and "broken on purpose" in plan.message
        finally:
            zsession.close()
    finally:
        broken.kill()
        slow.kill()
    with pytest.raises(ValueError, match="target"):
        ZenohPlanner(zsession, target="first")


@pytest.mark.slow
def test_bench_plan_via_zenoh_hedged_over_two_planners(tmp_path):
    from throwopt.cli import main

    ports = [free_port(), free_port()]
    processes = [planner_process(p, "--name", f"planner-{i}") for i, p in enumerate(ports)]
    try:
        for process in processes:
            process.wait_event("ready", READY_TIMEOUT_S)
        out = tmp_path / "bench.json"
        args = ["bench", "plan", "--via", "zenoh", "--n", "12", "--json", str(out)]
        for port in ports:
            args += ["--connect", endpoint(port)]
        assert main([*args, "--target", "all"]) == 0
        result = json.loads(out.read_text())
        assert result["n"] == 12 and result["ok"] == 12 and result["target"] == "all"
        assert set(result["servers"]) <= {"planner-0", "planner-1"}
        assert sum(result["servers"].values()) == 12
        assert result["connect"] == [endpoint(p) for p in ports]
        assert set(result["roundtrip_ms"]) == {"p50", "p90", "p99", "max"}
        assert result["roundtrip_ms"]["p50"] <= result["roundtrip_ms"]["max"]
        # the time outside the solve: positive, and within the whole round trip
        outside = result["outside_solve_ms"]
        assert 0.0 < outside["p50"] <= outside["max"] <= result["roundtrip_ms"]["max"]
        # the machine's stalls beside the queries, and the queries none of them touched
        stalls = result["stalls"]
        assert stalls["count"] >= 0 and 0.0 <= stalls["share"] < 1.0
        assert stalls["touched"] + result["n_untouched"] == 12
        if result["n_untouched"]:
            assert result["roundtrip_untouched_ms"]["max"] <= result["roundtrip_ms"]["max"]
        assert main([*args[:5], "2", *args[6:], "--no-stall-probe"]) == 0
        result = json.loads(out.read_text())
        assert result["n"] == 2 and result["stalls"] is None and result["n_untouched"] is None
    finally:
        for process in processes:
            process.kill()


@pytest.mark.slow
def test_sigterm_stops_gracefully():
    port = free_port()
    process = planner_process(port)
    try:
        process.wait_event("ready", READY_TIMEOUT_S)
        zsession = session(connect=[endpoint(port)])
        try:
            planner = ZenohPlanner(zsession, timeout_s=0.5)
            wait_until_served(planner)
        finally:
            zsession.close()
        assert process.terminate() == 0
        stopped = process.wait_event("stopped", 5.0)
        assert stopped["received"] >= 1 and stopped["plan_replies"] >= 1
    finally:
        process.kill()


HAS_PLANNER = importlib.util.find_spec("throwopt.planner") is not None and hasattr(
    importlib.import_module("throwopt.planner"), "Planner"
)


@pytest.mark.skipif(not HAS_PLANNER, reason="throwopt.planner.Planner is not written yet")
@pytest.mark.slow
def test_real_planner_over_zenoh_matches_a_local_solve():
    from throwopt.planner.factory import default_planner

    port = free_port()
    with planner_process(port, "--samples-dtype", "f8", factory=None) as process:
        process.wait_event("ready", 120.0)
        zsession = session(connect=[endpoint(port)])
        try:
            remote = ZenohPlanner(zsession, timeout_s=5.0)
            request = PlanRequest(azimuth_deg=0.0, elevation_deg=20.0, speed_mps=3.0)
            plan = poll(lambda: remote.plan(request), timeout_s=30.0)
            local = default_planner().solve(request)  # what the service runs
            assert plan.status is local.status, (plan.message, local.message)
            if local.status.is_usable:
                assert plan.frames is not None and local.frames is not None
                np.testing.assert_allclose(plan.frames.q_rad, local.frames.q_rad, atol=1e-6)
                np.testing.assert_array_equal(plan.q_rad.shape, local.q_rad.shape)
            rtts = [
                remote.plan_with_info(request, timeout_s=1.0)[1].roundtrip_ms for _ in range(20)
            ]
            print(f"real planner via zenoh: roundtrip_ms {_percentiles(rtts)}")
            # a re-plan (its warm start travels as float32) continues a mid-throw plan
            moving = PlanRequest(
                37.544,
                -34.919,
                4.527,
                (2.4759, -0.0315, 1.097, 1.5831),
                (-5.4651, -0.2967, -5.2413, -4.6131),
            )
            running = poll(lambda: remote.plan(moving), timeout_s=30.0)
            assert running.status.is_usable and running.frames is not None, running.message
            replan = running.continuation(6, speed_mps=1.03 * moving.speed_mps, timeout_ms=1000.0)
            continued = remote.plan(replan)
            assert continued.status.is_usable, continued.message
            assert continued.frames is not None and continued.release is not None
            assert continued.frames.release_index == running.frames.release_index - 6
            assert continued.request is not None and continued.request.release_frames == 14
            speed = float(np.linalg.norm(continued.release.ball_velocity_mps))
            assert speed == pytest.approx(replan.speed_mps, rel=1e-4)
            np.testing.assert_allclose(continued.q_rad[0], running.q_rad[60], atol=1e-6)
        finally:
            zsession.close()


class _RecordingSlowPlanner(FakePlanner):
    """FakePlanner that takes ``solve_s`` per solve and records the budgets it was given."""

    def __init__(self, solve_s: float, budgets: list[float | None]) -> None:
        super().__init__()
        self.solve_s = solve_s
        self.budgets = budgets

    def solve(self, request: PlanRequest) -> Plan:
        self.budgets.append(request.timeout_ms)
        time.sleep(self.solve_s)  # stands in for the solver's work
        return super().solve(request)


def test_the_planner_gets_what_is_left_of_the_request_deadline():
    """timeout_ms is the querier's whole budget: the solver gets it less the queue wait and the
    reply margin, and a request that waited it out is answered planner_timeout at once."""
    budgets: list[float | None] = []
    with in_process_planner(
        lambda: _RecordingSlowPlanner(0.15, budgets), workers=1, reply_margin_ms=3.0
    ) as (_, client):
        planner = ZenohPlanner(client, timeout_s=1.0)
        wait_until_served(planner)
        budgets.clear()
        first = dataclasses.replace(REQUEST, timeout_ms=400.0)
        second = dataclasses.replace(REQUEST, azimuth_deg=11.0, timeout_ms=40.0)
        results: dict[str, Plan] = {}

        def ask(name: str, request: PlanRequest) -> None:
            results[name] = planner.plan(request, timeout_s=1.0)

        threads = [threading.Thread(target=ask, args=("first", first))]
        threads[0].start()
        assert poll(lambda: len(budgets) == 1, timeout_s=5.0)
        # the one worker is busy for 150 ms: the second request waits longer than its 40 ms
        threads.append(threading.Thread(target=ask, args=("second", second)))
        threads[1].start()
        for thread in threads:
            thread.join(10.0)
        assert results["first"].status is PlanStatus.OK
        assert budgets[0] is not None and 350.0 < budgets[0] <= 400.0 - 3.0
        assert len(budgets) == 1, "the request without time left must not reach the planner"
        assert results["second"].status is PlanStatus.TIMEOUT
        assert "waited" in results["second"].message
        # a request without a deadline of its own gets the query's: the service solves no
        # longer than the querier waits
        budgets.clear()
        assert planner.plan(REQUEST, timeout_s=0.5).status is PlanStatus.OK
        assert REQUEST.timeout_ms is None and budgets[0] is not None
        assert 400.0 < budgets[0] <= 500.0 - 3.0


@pytest.mark.slow
def test_the_warm_up_query_checks_that_a_planner_answers(caplog):
    """``ZenohPlanner.warm_up`` (the teleop client's start): with a planner on the key it gets
    that planner's answer; with none it says so in the log and returns (at once: Zenoh knows
    that no queryable matches), so that the client starts without it."""
    port = free_port()
    zsession = session(connect=[endpoint(port)])
    try:
        planner = ZenohPlanner(zsession)
        with caplog.at_level("WARNING", logger="throwopt.net.planclient"):
            started = time.perf_counter()
            alone = planner.warm_up(timeout_s=0.3)
            waited_s = time.perf_counter() - started
        assert not alone.got_reply and alone.server == ""
        assert waited_s < 1.0
        assert "no planner on throwopt/v1/plan answered the warm-up" in caplog.text
        with planner_process(port, "--name", "planner-warm") as service:
            service.wait_event("ready", READY_TIMEOUT_S)
            answered = poll(
                lambda: (info := planner.warm_up(timeout_s=1.0)).got_reply and info,
                timeout_s=20.0,
            )
            assert answered and answered.server == "planner-warm", answered
            assert not answered.is_error_reply
    finally:
        zsession.close()


@pytest.mark.slow
def test_a_service_on_the_work_clock_plans_as_the_in_process_work_planner():
    """``serve planner --budget-clock work`` (the demo's experiment): the same plan as
    ``throwopt evaluate``'s in-process planner on its work clock, for a hard mid-throw start
    with a 10 ms budget, whatever the machine's stalls."""
    from throwopt.robot.model import load_model
    from throwopt.sim.lockstep import planner_for_latency

    request = PlanRequest(
        -1.9, -35.656, 5.782, (3.0215, 0.3092, -0.0136, 1.8477), (-1.2325, -0.5215, 0.11, -4.311)
    )
    local = planner_for_latency(load_model(), 0.01)(
        dataclasses.replace(request, timeout_ms=10.0), 0.01
    )
    port = free_port()
    with planner_process(
        port, "--samples-dtype", "f8", "--budget-clock", "work", factory=None
    ) as process:
        process.wait_event("ready", 120.0)
        zsession = session(connect=[endpoint(port)])
        try:
            remote = ZenohPlanner(zsession, timeout_s=5.0)
            # a generous query budget: the service keeps its queue and reply margin out of it
            plans = [
                poll(
                    lambda: remote.plan(dataclasses.replace(request, timeout_ms=20.0)),
                    timeout_s=30.0,
                )
                for _ in range(2)
            ]
        finally:
            zsession.close()
    assert local.status.is_usable, local.message
    for plan in plans:
        assert plan.status is local.status and plan.iterations == local.iterations, plan.message
        assert plan.frames is not None and local.frames is not None
        np.testing.assert_allclose(plan.frames.q_rad, local.frames.q_rad, atol=1e-9)


class _LongWithoutDeadlinePlanner(FakePlanner):
    """FakePlanner that takes ``long_s`` for a request without a deadline (the planner's 10 s
    default: fatrop and IPOPT may run), and answers others at once; records what it started."""

    def __init__(self, long_s: float, started: list[PlanRequest]) -> None:
        super().__init__()
        self.long_s = long_s
        self.started = started

    def solve(self, request: PlanRequest) -> Plan:
        self.started.append(request)
        if request.timeout_ms is None:
            time.sleep(self.long_s)  # stands in for a long solve
        return super().solve(request)


def _ask_without_deadline(zsession: zenoh.Session, request: PlanRequest, into: list) -> None:
    """A raw query of ``request`` as it is (no deadline), its replies appended to ``into``."""
    replies = zsession.get(PLAN_KEY, payload=encode_request(request), timeout=10.0)
    into.extend((time.perf_counter(), reply) for reply in replies)


def test_long_requests_cannot_hold_every_worker():
    """Two requests without a deadline (each may run fatrop/IPOPT for seconds) held both
    workers while a teleop client's 10 ms requests waited and expired unanswered. At most
    workers - 1 workers now solve long requests; the short ones go first."""
    started: list[PlanRequest] = []
    factory = functools.partial(_LongWithoutDeadlinePlanner, 1.0, started)
    with in_process_planner(factory, workers=2) as (_, client):
        planner = ZenohPlanner(client, timeout_s=1.0)
        wait_until_served(planner)
        started.clear()
        long_replies: list = []
        longs = [
            threading.Thread(
                target=_ask_without_deadline,
                args=(client, dataclasses.replace(REQUEST, azimuth_deg=az), long_replies),
            )
            for az in (1.0, 2.0)
        ]
        for thread in longs:
            thread.start()
        assert poll(lambda: len(started) == 1, timeout_s=5.0)
        time.sleep(0.05)  # the second long request is queued by now, not started
        assert len(started) == 1
        # the short lane is free: plans within a throw's deadline, one after the other
        for az in (5.0, 6.0, 7.0):
            plan = planner.plan(dataclasses.replace(REQUEST, azimuth_deg=az), timeout_s=0.2)
            assert plan.status is PlanStatus.OK, plan.message
        for thread in longs:
            thread.join(10.0)
        # both long requests were answered, one after the other on the one long worker
        assert len(long_replies) == 2 and all(r.ok is not None for _, r in long_replies)
        assert abs(long_replies[1][0] - long_replies[0][0]) >= 0.9
        assert sorted(r.azimuth_deg for r in started if r.timeout_ms is None) == [1.0, 2.0]


def test_lanes_take_short_requests_first_and_bound_the_long_ones():
    from throwopt.services.lanes import RequestLanes

    lanes = RequestLanes(capacity=2, long_workers=1, long_request_ms=1000.0)
    long_a = (None, dataclasses.replace(REQUEST, azimuth_deg=1.0), 0.0)
    long_b = (None, dataclasses.replace(REQUEST, azimuth_deg=2.0, timeout_ms=1000.1), 0.0)
    long_c = (None, dataclasses.replace(REQUEST, azimuth_deg=4.0), 0.0)
    short = (None, dataclasses.replace(REQUEST, azimuth_deg=3.0, timeout_ms=1000.0), 0.0)
    assert lanes.put(long_a) is None and lanes.put(long_b) is None  # type: ignore[arg-type]
    assert lanes.put(long_c) == "full"  # type: ignore[arg-type]
    # the long lane is full, the short one has its own room (long requests piling up made
    # the short ones "busy" while a worker was free)
    assert lanes.put(short) is None  # type: ignore[arg-type]
    assert lanes.get(0.0) == (short, False)
    assert lanes.get(0.0) == (long_a, True)
    assert lanes.get(0.01) is None  # the one long worker is busy
    lanes.done()
    assert lanes.get(0.0) == (long_b, True)
    lanes.done()
    assert lanes.get(0.0) is None
    assert lanes.put(short) is None  # type: ignore[arg-type]
    assert lanes.drain() == [short]
    # closed: a query that arrives while the service stops is refused, not left waiting
    assert lanes.put(short) == "closed"  # type: ignore[arg-type]


def test_lanes_give_a_lone_request_to_the_worker_that_took_the_last_one():
    """With one shared condition the two workers took requests that came one at a time in
    turn, each finding its planner's arrays out of the CPU's caches; the worker that took the
    last request now takes the next, and the other still takes one that comes while the first
    is busy."""
    from throwopt.services.lanes import RequestLanes

    lanes = RequestLanes(capacity=8, long_workers=1, long_request_ms=1000.0)
    taken: list[tuple[int, float]] = []
    free = {0: threading.Event(), 1: threading.Event()}
    stop = threading.Event()

    def worker(index: int) -> None:
        while not stop.is_set():
            got = lanes.get(0.05, index)
            if got is None:
                continue
            (_, request, _), _ = got
            taken.append((index, request.azimuth_deg))
            free[index].wait(5.0)  # busy until the test frees it
            free[index].clear()

    def item(az: float):
        return (None, dataclasses.replace(REQUEST, azimuth_deg=az, timeout_ms=10.0), 0.0)

    # worker 1 starts waiting first: the longest-waiting worker, the one a shared condition
    # favours; worker 0 took a request before
    assert lanes.put(item(0.0)) is None  # type: ignore[arg-type]
    assert lanes.get(0.0, 0) is not None
    threads = [threading.Thread(target=worker, args=(i,)) for i in (1, 0)]
    try:
        for thread in threads:
            thread.start()
            time.sleep(0.12)  # past a poll's timeout: both wait, worker 1 the longer
        for k in range(1, 11):
            assert lanes.put(item(float(k))) is None  # type: ignore[arg-type]
            assert poll(lambda k=k: len(taken) == k, timeout_s=5.0)
            free[taken[-1][0]].set()
            time.sleep(0.06 if k % 3 == 0 else 0.002)  # now and then past the poll timeout
        assert [w for w, _ in taken] == [0] * 10, taken
        # two at once: worker 0 is busy with the first, worker 1 takes the second
        assert lanes.put(item(11.0)) is None  # type: ignore[arg-type]
        assert poll(lambda: len(taken) == 11, timeout_s=5.0)
        assert lanes.put(item(12.0)) is None  # type: ignore[arg-type]
        assert poll(lambda: len(taken) == 12, timeout_s=5.0)
        assert sorted(w for w, _ in taken[10:]) == [0, 1], taken
    finally:
        stop.set()
        for event in free.values():
            event.set()
        for thread in threads:
            thread.join(5.0)


def test_a_solve_still_running_at_stop_is_answered_shutting_down():
    """stop() joins the workers for ``timeout_s``; a query still being solved then got
    silence (the service exited with it unanswered). It is now answered shutting_down, and the
    solve's late result is dropped."""
    started: list[PlanRequest] = []
    replies: list = []
    factory = functools.partial(_LongWithoutDeadlinePlanner, 1.5, started)
    with in_process_planner(factory, workers=1) as (service, client):
        wait_until_served(ZenohPlanner(client, timeout_s=1.0))
        started.clear()
        asking = threading.Thread(target=_ask_without_deadline, args=(client, REQUEST, replies))
        asking.start()
        assert poll(lambda: started, timeout_s=5.0)
        stop_s = time.perf_counter()
        service.stop(timeout_s=0.2)
        asking.join(5.0)
        assert len(replies) == 1, replies
        at_s, reply = replies[0]
        assert reply.err is not None and at_s - stop_s < 1.0
        error = decode_error(reply.err.payload.to_bytes())
        assert (
            error.code is ErrorCode.SHUTTING_DOWN and "before this solve finished" in error.message
        )
        time.sleep(1.6)  # the solve ends: its result must not be sent as a second reply
        assert service.stats.plan_replies == 1  # the warm-up query's only


def test_without_a_planner_the_bench_and_the_query_say_so(tmp_path):
    """``bench plan --via zenoh`` with nobody on the key reported 0 of n ok and exit 0, and a
    query that Zenoh ended at once said "no reply within 15.7 ms" after 0.9 ms."""
    from throwopt.benchmarks.plan_zenoh import run_zenoh_bench
    from throwopt.errors import ConfigError

    port = free_port()
    with pytest.raises(ConfigError, match="no planner answered on throwopt/v1/plan"):
        run_zenoh_bench(endpoint(port), 2, 1, tmp_path / "b.json", wait_s=0.3)
    assert not (tmp_path / "b.json").exists()
    zsession = session(connect=[endpoint(port)])
    try:
        plan = ZenohPlanner(zsession).plan(REQUEST, timeout_s=0.5)
    finally:
        zsession.close()
    assert plan.status is PlanStatus.TIMEOUT
    assert "no planner answered on throwopt/v1/plan" in plan.message
    assert "no planner service reachable" in plan.message


@pytest.mark.slow
def test_plan_via_zenoh_uses_every_connect_endpoint(tmp_path):
    """``plan --via zenoh --connect A --connect B`` used B only: with the planner at A, the
    query found nobody."""
    from throwopt.cli import main

    live, dead = free_port(), free_port()
    with planner_process(live, "--name", "planner-a") as process:
        process.wait_event("ready", READY_TIMEOUT_S)
        out = tmp_path / "plan.json"
        argv = ["plan", "--azimuth-deg", "0", "--elevation-deg", "20", "--speed-mps", "4"]
        argv += ["--via", "zenoh", "--connect", endpoint(live), "--connect", endpoint(dead)]
        assert main([*argv, "--timeout-ms", "3000", "--json", str(out)]) == 0
        assert json.loads(out.read_text())["status"] == "ok"


class _NotAPlanPlanner(FakePlanner):
    """A planner (say, from --planner-factory) that returns something other than a Plan for
    azimuth 99: the reply mapping itself raised, outside any handler, and the worker died."""

    def solve(self, request: PlanRequest) -> Plan:
        if request.azimuth_deg == 99.0:
            return object()  # type: ignore[return-value]
        return super().solve(request)


def test_a_planner_answer_that_is_not_a_plan_is_internal_and_the_worker_lives():
    with in_process_planner(_NotAPlanPlanner, workers=1) as (service, client):
        planner = ZenohPlanner(client, timeout_s=1.0)
        wait_until_served(planner)
        odd = planner.plan(dataclasses.replace(REQUEST, azimuth_deg=99.0), timeout_s=1.0)
        assert odd.status is PlanStatus.FAILED and "internal" in odd.message, odd.message
        # the one worker still serves
        assert planner.plan(REQUEST, timeout_s=1.0).status is PlanStatus.OK
        assert service.stats.by_code.get("internal") == 1
