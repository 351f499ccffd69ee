"""The plan reply's binary form (version 2), its stages attachment, and where a round trip
goes: codec round trips against version 1, a typed error for every bad binary payload, and the
service's stamps over loopback Zenoh."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import threading

import numpy as np
import pytest
import zenoh
from service_doubles import (
    FakePlanner,
    endpoint,
    fake_plan,
    free_port,
    in_process_planner,
    poll,
    session,
    wait_until_served,
)

from throwopt.net.planclient import CPU_STEPS, STEPS, ReplyStages, ZenohPlanner
from throwopt.net.transport import PLAN_KEY
from throwopt.net.wire import ErrorCode, WireError, decode_error, decode_plan, encode_request
from throwopt.net.wire.binary import BINARY_MAGIC, ArrayReader, ArrayWriter
from throwopt.net.wire.plan import decode_plan_reply, encode_plan, plan_version
from throwopt.net.wire.stages import ServiceStages, decode_stages, encode_stages
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan

pytestmark = pytest.mark.timeout(120)

REQUEST = PlanRequest(azimuth_deg=10.0, elevation_deg=25.0, speed_mps=4.0, timeout_ms=500.0)
ARRAYS = ("t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm")
FRAME_ARRAYS = ("t_s", "q_rad", "dq_rad_s", "tau_ff_nm", "kp_nm_rad", "kd_nm_s_rad")


def _same_plan(a: Plan, b: Plan, *, budgets: bool = True) -> None:
    """``a`` and ``b`` carry the same plan (and request; its ``timeout_ms`` unless not
    ``budgets``: the service gives each solve what is left of it)."""
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.frames is not None and b.frames is not None
    for name in FRAME_ARRAYS:
        np.testing.assert_array_equal(getattr(a.frames, name), getattr(b.frames, name), name)
    assert a.frames.release_index == b.frames.release_index
    assert a.request is not None and b.request is not None
    if not budgets:
        a = dataclasses.replace(a, request=dataclasses.replace(a.request, timeout_ms=None))
        b = dataclasses.replace(b, request=dataclasses.replace(b.request, timeout_ms=None))
    assert (a.status, a.message, a.request, a.joint_names, a.iterations) == (
        b.status,
        b.message,
        b.request,
        b.joint_names,
        b.iterations,
    )


@pytest.mark.parametrize("dtype", ["<f4", "<f8"])
def test_the_binary_plan_decodes_to_the_json_plan(dtype):
    plan = fake_plan(REQUEST)
    binary = encode_plan(plan, server="s", samples_dtype=dtype, version=2)
    text = encode_plan(plan, server="s", samples_dtype=dtype, version=1)
    assert binary[:4] == BINARY_MAGIC and text[:1] == b"{"
    from_binary, server = decode_plan_reply(binary)
    assert server == "s"
    _same_plan(from_binary, decode_plan(text))
    # the frames a robot executes travel exactly; float32 samples within float32's rounding
    assert from_binary.frames is not None and plan.frames is not None
    np.testing.assert_array_equal(from_binary.frames.q_rad, plan.frames.q_rad)
    rtol = 6e-8 if dtype == "<f4" else 0.0
    np.testing.assert_allclose(from_binary.q_rad, plan.q_rad, rtol=rtol, atol=0.0)
    # base64 carries 4 bytes in 3: the binary form is at least a fifth smaller
    assert len(binary) < 0.8 * len(text), (len(binary), len(text))


def test_binary_arrays_are_aligned_and_tile_the_data():
    plan = fake_plan(REQUEST, samples=33, frames=3)  # 33 x 4 bytes: not a multiple of 8
    payload = encode_plan(plan, samples_dtype="<f4", version=2)
    (size,) = struct.unpack_from("<I", payload, 4)
    header = json.loads(payload[8 : 8 + size])
    refs = [header["samples"][name] for name in ARRAYS]
    refs += [header["frames"][name] for name in ("t_s", "q_rad", "dq_rad_s", "tau_ff_nm")]
    spans = []
    for ref in refs:
        assert ref["offset"] % 8 == 0, ref
        nbytes = math.prod(ref["shape"]) * int(ref["dtype"][-1])
        spans.append((ref["offset"], ref["offset"] + nbytes))
    spans.sort()
    data_size = len(payload) - 8 - size
    assert spans[0][0] == 0
    for (_, end), (start, _) in zip(spans, spans[1:], strict=False):
        assert 0 <= start - end < 8
    assert 0 <= data_size - spans[-1][1] < 8


def _binary_with(header_edit, data_edit=None) -> bytes:
    """A valid binary plan with its header (and data) changed."""
    payload = encode_plan(fake_plan(REQUEST), version=2)
    reader = ArrayReader(payload, len(payload), "x")
    header = header_edit(json.loads(json.dumps(reader.header)))
    (size,) = struct.unpack_from("<I", payload, 4)
    data = payload[8 + size :]
    if data_edit is not None:
        data = data_edit(data)
    text = json.dumps(header).encode()
    text += b" " * ((-(8 + len(text))) % 8)
    return struct.pack("<4sI", BINARY_MAGIC, len(text)) + text + data


def _set(path: tuple[str, ...], value):
    def edit(header):
        node = header
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
        return header

    return edit


def bad_binary_payloads() -> list[tuple[str, bytes, ErrorCode]]:
    good = encode_plan(fake_plan(REQUEST), version=2)
    malformed = ErrorCode.MALFORMED
    cases = [(f"cut at {cut}", good[:cut], malformed) for cut in range(0, len(good), 997)]
    cases += [
        ("cut by one byte", good[:-1], malformed),
        ("one byte more", good + b"\x00", malformed),
        ("eight bytes more", good + bytes(8), malformed),
        (
            "header length past the end",
            good[:4] + struct.pack("<I", len(good)) + good[8:],
            malformed,
        ),
        ("header length unaligned", good[:4] + struct.pack("<I", 3) + good[8:], malformed),
        ("version 1 in binary", _binary_with(_set(("version",), 1)), ErrorCode.UNSUPPORTED_VERSION),
        ("version 3", _binary_with(_set(("version",), 3)), ErrorCode.UNSUPPORTED_VERSION),
        ("another schema", _binary_with(_set(("schema",), "throwopt.x")), ErrorCode.WRONG_SCHEMA),
        (
            "overlapping arrays",
            _binary_with(_set(("samples", "q_rad", "offset"), 0)),
            malformed,
        ),
        ("unaligned offset", _binary_with(_set(("samples", "t_s", "offset"), 4)), malformed),
        ("negative offset", _binary_with(_set(("samples", "t_s", "offset"), -8)), malformed),
        (
            "offset past the end",
            _binary_with(_set(("samples", "tau_nm", "offset"), 1 << 40)),
            malformed,
        ),
        ("float dtype name", _binary_with(_set(("samples", "q_rad", "dtype"), "<i4")), malformed),
        ("a base64 array", _binary_with(_set(("samples", "q_rad", "data"), "AAAA")), malformed),
        (
            "a shape of 3 dims",
            _binary_with(_set(("samples", "q_rad", "shape"), [1, 2, 3])),
            malformed,
        ),
        (
            "a huge shape",
            _binary_with(_set(("samples", "q_rad", "shape"), [1 << 60, 4])),
            malformed,
        ),
        ("stray bytes", _binary_with(lambda h: h, lambda d: d + bytes(16)), malformed),
        ("no samples", _binary_with(_set(("samples",), None)), malformed),
        (
            "rows that do not match",
            _binary_with(_set(("samples", "q_rad", "shape"), [10, 4])),
            malformed,
        ),
    ]
    text = encode_plan(fake_plan(REQUEST), version=1)
    obj = json.loads(text)
    obj["version"] = 2
    cases.append(("version 2 as JSON", json.dumps(obj).encode(), ErrorCode.UNSUPPORTED_VERSION))
    return cases


@pytest.mark.parametrize(
    ("name", "payload", "code"),
    bad_binary_payloads(),
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_every_bad_binary_plan_is_one_typed_error(name, payload, code):
    with pytest.raises(WireError) as caught:
        decode_plan(payload)
    assert caught.value.code is code, (name, caught.value.code, str(caught.value))
    assert "plan reply" in str(caught.value)


def test_a_version_2_reply_is_no_json_text_and_no_other_version_is_written():
    """A reader that knows only version 1 refuses a version 2 reply as not UTF-8, not as a
    plan it misreads."""
    payload = encode_plan(fake_plan(REQUEST), version=2)
    with pytest.raises(UnicodeDecodeError):
        payload.decode("utf-8")
    with pytest.raises(ValueError, match="version=7"):
        encode_plan(fake_plan(REQUEST), version=7)


def test_the_array_writer_pads_and_the_reader_reads_in_place():
    writer = ArrayWriter()
    a = np.arange(3, dtype=float)  # 12 bytes as float32: 4 bytes of padding
    b = np.arange(6, dtype=float).reshape(2, 3)
    header = {"a": writer.add(a, "<f4"), "b": writer.add(b, "<f8")}
    assert header["a"]["offset"] == 0 and header["b"]["offset"] == 16
    payload = writer.pack(header)
    reader = ArrayReader(payload, 1 << 20, "test")
    got_a = reader.array(reader.header["a"], "a", "test", 1)
    got_b = reader.array(reader.header["b"], "b", "test", 2)
    reader.finish()
    assert got_a.dtype == np.dtype("<f4") and not got_a.flags.writeable
    np.testing.assert_array_equal(got_a, a)
    np.testing.assert_array_equal(got_b, b)
    reader = ArrayReader(payload, 1 << 20, "test")
    reader.array(reader.header["a"], "a", "test", 1)
    with pytest.raises(WireError, match="belong to no array"):
        reader.finish()  # b not read: its bytes are unclaimed
    with pytest.raises(WireError) as caught:
        ArrayReader(payload, len(payload) - 1, "test")
    assert caught.value.code is ErrorCode.TOO_LARGE


@pytest.mark.parametrize(
    ("value", "expected"), [(None, 1), ("1", 1), ("2", 2), (" 2", 2), ("3", None), ("x", None)]
)
def test_the_plan_version_parameter(value, expected):
    if expected is None:
        with pytest.raises(WireError) as caught:
            plan_version(value)
        assert caught.value.code is ErrorCode.UNSUPPORTED_VERSION
    else:
        assert plan_version(value) == expected


STAGES = ServiceStages(
    received_s=100.0,
    queued_s=100.0002,
    solve_start_s=100.0003,
    solve_end_s=100.0043,
    encoded_s=100.0045,
    intake_cpu_ms=0.15,
    solve_cpu_ms=3.9,
    encode_cpu_ms=0.2,
)


def test_stages_round_trip_and_are_strict():
    assert decode_stages(encode_stages(STAGES)) == STAGES
    good = json.loads(encode_stages(STAGES))
    bad = {
        "unknown field": {**good, "extra": 1.0},
        "missing field": {k: v for k, v in good.items() if k != "encoded_s"},
        "stamps out of order": {**good, "solve_end_s": 99.0},
        "not a number": {**good, "solve_cpu_ms": "3"},
        "another version": {**good, "version": 2},
    }
    for name, obj in bad.items():
        try:
            decode_stages(json.dumps(obj).encode())
        except WireError:
            continue
        pytest.fail(f"{name}: decoded without an error")
    with pytest.raises(ValueError):
        dataclasses.replace(STAGES, solve_cpu_ms=math.nan)


def test_the_steps_tile_the_round_trip():
    """The steps are differences of consecutive stamps: they add up to the whole."""
    stages = ReplyStages(
        started_s=99.9990,
        sent_s=99.9991,
        reply_s=100.0049,
        decoded_s=100.0052,
        handed_s=100.00525,
        decode_cpu_ms=0.28,
        service=STAGES,
    )
    wall = stages.wall_ms()
    assert tuple(wall) == STEPS
    assert sum(wall.values()) == pytest.approx(1e3 * (stages.handed_s - stages.started_s), abs=1e-9)
    assert wall["solve"] == pytest.approx(4.0, abs=1e-9)
    assert wall["to_client"] == pytest.approx(0.4, abs=1e-9)
    assert tuple(stages.cpu_ms()) == CPU_STEPS
    alone = dataclasses.replace(stages, service=None).wall_ms()
    assert math.isnan(alone["solve"]) and alone["decode"] == pytest.approx(0.3, abs=1e-9)


def test_a_query_over_zenoh_gets_the_version_it_asks_for_and_the_stages():
    with in_process_planner(FakePlanner) as (service, client):
        binary = ZenohPlanner(client, timeout_s=2.0)
        wait_until_served(binary)
        plan, info = binary.plan_with_info(REQUEST)
        assert plan.status.is_usable and info.stages is not None
        stages, service_stages = info.stages, info.stages.service
        assert service_stages is not None
        # one clock for both sides of one host: each stamp follows the one before
        order = [
            stages.started_s,
            stages.sent_s,
            service_stages.received_s,
            service_stages.queued_s,
            service_stages.solve_start_s,
            service_stages.solve_end_s,
            service_stages.encoded_s,
            stages.reply_s,
            stages.decoded_s,
            stages.handed_s,
        ]
        assert order == sorted(order), order
        assert service_stages.solve_cpu_ms >= 0.0 and stages.decode_cpu_ms > 0.0

        payload = encode_request(REQUEST)
        raw = list(client.get(f"{PLAN_KEY}?plan_version=2", payload=payload, timeout=2.0))
        assert len(raw) == 1 and raw[0].ok is not None
        assert raw[0].ok.encoding == zenoh.Encoding.APPLICATION_OCTET_STREAM
        assert raw[0].ok.payload.to_bytes()[:4] == BINARY_MAGIC
        # a querier that does not ask gets version 1, JSON
        raw = list(client.get(PLAN_KEY, payload=payload, timeout=2.0))
        assert raw[0].ok is not None and raw[0].ok.encoding == zenoh.Encoding.APPLICATION_JSON
        assert json.loads(raw[0].ok.payload.to_bytes())["version"] == 1
        json_plan, json_info = ZenohPlanner(client, timeout_s=2.0, plan_version=1).plan_with_info(
            REQUEST
        )
        _same_plan(plan, json_plan, budgets=False)
        assert json_info.stages is not None and json_info.stages.service is not None
        # a version this side does not write: one error reply that says so
        raw = list(client.get(f"{PLAN_KEY}?plan_version=9", payload=payload, timeout=2.0))
        assert len(raw) == 1 and raw[0].err is not None
        error = decode_error(raw[0].err.payload.to_bytes())
        assert error.code is ErrorCode.UNSUPPORTED_VERSION and "plan_version" in error.message
        assert service.stats.error_replies == 1


def test_the_bench_reports_each_step(tmp_path):
    from throwopt.benchmarks.plan_zenoh import run_zenoh_bench
    from throwopt.services.planner import PlannerService

    port = free_port()
    server = session(listen=[endpoint(port)])
    try:
        with PlannerService(server, FakePlanner, warm_up=False):
            result = run_zenoh_bench(
                endpoint(port),
                6,
                7,
                tmp_path / "bench.json",
                stall_probe=False,
                realtime="off",
                idle_s=0.05,
                n_idle=2,
            )
    finally:
        server.close()
    assert json.loads((tmp_path / "bench.json").read_text())["stages"] == result["stages"]
    stages = result["stages"]
    assert stages["n"] == stages["with_service"] == 6
    assert tuple(stages["wall_ms"]) == STEPS and tuple(stages["cpu_ms"]) == CPU_STEPS
    for name, figures in [*stages["wall_ms"].items(), *stages["cpu_ms"].items()]:
        assert figures["p50"] is not None and 0.0 <= figures["p50"] <= figures["max"], name
    # the steps are parts of the round trip: none longer than the longest round trip
    assert max(f["max"] for f in stages["wall_ms"].values()) <= result["roundtrip_ms"]["max"]
    assert result["plan_version"] == 2 and result["realtime"]["policy"] == "other"
    assert result["after_idle"]["n"] == 2 and result["after_idle"]["stages"]["n"] == 2


def _port_threads(port: object) -> list[threading.Thread]:
    name = f"plan-request-{id(port):x}"
    return [t for t in threading.enumerate() if t.name == name and t.is_alive()]


def test_the_threaded_port_reuses_its_workers_and_a_stuck_query_blocks_no_other():
    from throwopt.planner.result import PlanStatus
    from throwopt.teleop.clock import MonotonicClock
    from throwopt.teleop.plannerport import ThreadedPlannerPort

    release = threading.Event()

    def solve(request: PlanRequest, deadline_s: float) -> Plan:
        if request.azimuth_deg == 99.0:  # a query nobody answers until released
            release.wait(10.0)
        return fake_plan(request)

    clock = MonotonicClock()
    port = ThreadedPlannerPort(solve, clock, idle_exit_s=0.3)
    assert len(_port_threads(port)) == 1  # one worker waits from the start
    for azimuth_deg in (1.0, 2.0, 3.0):
        pending = port.submit(
            dataclasses.replace(REQUEST, azimuth_deg=azimuth_deg), now_s=0.0, deadline_s=1.0
        )
        reply = poll(lambda p=pending: p.poll(clock.now_s()), timeout_s=5.0)
        assert reply.plan.status is PlanStatus.OK
        assert reply.plan.request.azimuth_deg == azimuth_deg
    assert len(_port_threads(port)) == 1  # one after the other: the same worker
    stuck = port.submit(dataclasses.replace(REQUEST, azimuth_deg=99.0), now_s=0.0, deadline_s=1.0)
    other = port.submit(dataclasses.replace(REQUEST, azimuth_deg=4.0), now_s=0.0, deadline_s=1.0)
    assert poll(lambda: other.poll(clock.now_s()), timeout_s=5.0).plan.status is PlanStatus.OK
    assert stuck.poll(clock.now_s()) is None and len(_port_threads(port)) == 2
    release.set()
    assert poll(lambda: stuck.poll(clock.now_s()), timeout_s=5.0) is not None
    # with nothing to do, the workers end
    assert poll(lambda: not _port_threads(port), timeout_s=5.0)


def test_the_server_of_an_unreadable_binary_reply_is_still_named():
    from throwopt.net.wire import plan_server

    payload = encode_plan(fake_plan(REQUEST), server="planner-a", version=2)
    broken = payload[:-8]  # its last array cut short: unreadable as a plan
    with pytest.raises(WireError):
        decode_plan(broken)
    assert plan_server(broken) == "planner-a"
    assert plan_server(b"\x00TPB") == "" and plan_server(b"\xff") == ""
