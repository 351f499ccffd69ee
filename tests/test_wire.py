"""The wire schema: round trips, sizes, and a typed error for every bad payload."""

from __future__ import annotations

import base64
import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from service_doubles import fake_plan

from throwopt.net.wire import (
    MAX_REQUEST_BYTES,
    ErrorCode,
    ErrorReply,
    Telemetry,
    WireError,
    decode_arm_frame,
    decode_error,
    decode_plan,
    decode_request,
    decode_telemetry,
    encode_arm_frame,
    encode_error,
    encode_plan,
    encode_request,
    encode_telemetry,
    error_for_status,
    is_reply_status,
)
from throwopt.operator.recording import ArmFrame
from throwopt.planner.request import PlanRequest
from throwopt.planner.result import Plan, PlanStatus

REQUEST = PlanRequest(
    azimuth_deg=12.5,
    elevation_deg=30.0,
    speed_mps=4.25,
    start_q_rad=(0.1, 0.2, -0.3, 1.4),
    start_dq_rad_s=(0.0, 0.5, 0.0, -1.0),
    agility=0.75,
    timeout_ms=8.0,
)


def _warm_array(values: np.ndarray) -> dict:
    """A warm-start table as the wire carries it (base64 float32)."""
    data = np.ascontiguousarray(values, dtype="<f4")
    return {"dtype": "<f4", "shape": list(data.shape), "data": base64.b64encode(data).decode()}


def good_request_obj() -> dict:
    return json.loads(encode_request(REQUEST))


def malformed_payloads() -> list[tuple[str, bytes]]:
    """Over 100 payloads the service must answer with an error reply (generated, seeded)."""
    good = encode_request(REQUEST)
    cases: list[tuple[str, bytes]] = []
    # every truncation of a valid request
    for cut in range(0, len(good) - 1, max(1, len(good) // 40)):
        cases.append((f"truncated at {cut}", good[:cut]))
    # wrong types in every field
    bad: object
    for name, bad in [
        ("azimuth_deg", "12"),
        ("azimuth_deg", None),
        ("azimuth_deg", True),
        ("azimuth_deg", [1.0]),
        ("elevation_deg", {"x": 1}),
        ("speed_mps", "fast"),
        ("speed_mps", False),
        ("start_q_rad", "0,0,0,0"),
        ("start_q_rad", [0.0, "a", 0.0, 0.0]),
        ("start_q_rad", 3.0),
        ("start_dq_rad_s", [True, 0.0, 0.0, 0.0]),
        ("agility", "high"),
        ("timeout_ms", "10"),
        ("version", "1"),
        ("version", 1.0),
        ("version", None),
        ("schema", 7),
    ]:
        obj = good_request_obj()
        obj[name] = bad
        cases.append((f"{name}={bad!r}", json.dumps(obj).encode()))
    # out of range values
    for name, bad in [
        ("azimuth_deg", 1e6),
        ("azimuth_deg", -361.0),
        ("elevation_deg", 91.0),
        ("elevation_deg", -1e9),
        ("speed_mps", -0.1),
        ("speed_mps", 1e3),
        ("agility", 1.5),
        ("agility", -0.1),
        ("timeout_ms", 0.0),
        ("timeout_ms", -5.0),
        ("timeout_ms", 1e9),
        ("release_frames", 0),
        ("release_frames", 61),
        ("release_frames", 12.0),
        ("release_frames", True),
        ("release_frames", "12"),
        ("warm_start_ddq_rad_s2", [[0.0] * 4]),
        ("warm_start_ddq_rad_s2", _warm_array(np.zeros((3, 3)))),
        ("warm_start_ddq_rad_s2", _warm_array(np.zeros((121, 4)))),
        ("warm_start_ddq_rad_s2", _warm_array(np.full((2, 4), np.nan))),
        ("warm_start_ddq_rad_s2", _warm_array(np.full((2, 4), 2e4))),
        ("warm_start_ddq_rad_s2", {**_warm_array(np.zeros((2, 4))), "shape": [3, 4]}),
        ("start_q_rad", [0.0, 0.0, 0.0]),
        ("start_q_rad", [0.0] * 5),
        ("start_q_rad", []),
        ("start_q_rad", [0.0, 0.0, 0.0, 100.0]),
        ("start_dq_rad_s", [0.0, 1e4, 0.0, 0.0]),
        ("start_dq_rad_s", [0.0] * 7),
        ("version", 2),
        ("version", 0),
        ("version", -1),
        ("schema", "throwopt.plan"),
        ("schema", "throwopt.plan_request.v2"),
    ]:
        obj = good_request_obj()
        obj[name] = bad
        cases.append((f"{name}={bad!r}", json.dumps(obj).encode()))
    # integers JSON allows and a float cannot hold (float(10**400) raises OverflowError)
    huge = "1" + "0" * 400
    for name in ("azimuth_deg", "speed_mps", "agility", "timeout_ms"):
        text = json.dumps(good_request_obj()).replace(
            f'"{name}": {json.dumps(good_request_obj()[name])}', f'"{name}": {huge}'
        )
        cases.append((f"{name}=1e400 as an integer", text.encode()))
    text = json.dumps(good_request_obj()).replace('"start_q_rad": [0.1', f'"start_q_rad": [{huge}')
    cases.append(("start_q_rad[0]=1e400 as an integer", text.encode()))
    # a repeated key (json.loads would silently keep the last one)
    text = json.dumps(good_request_obj())[:-1] + ', "speed_mps": 1.0}'
    cases.append(("speed_mps twice", text.encode()))
    # non-finite numbers (JSON extensions Python accepts)
    for name in ("azimuth_deg", "elevation_deg", "speed_mps", "agility", "timeout_ms"):
        for literal in ("NaN", "Infinity", "-Infinity"):
            text = json.dumps(good_request_obj()).replace(
                f'"{name}": {json.dumps(good_request_obj()[name])}', f'"{name}": {literal}'
            )
            cases.append((f"{name}={literal}", text.encode()))
    text = json.dumps(good_request_obj()).replace('"start_q_rad": [0.1', '"start_q_rad": [NaN')
    cases.append(("start_q_rad[0]=NaN", text.encode()))
    # missing and unknown fields
    for name in ("schema", "version", "azimuth_deg", "elevation_deg", "speed_mps"):
        obj = good_request_obj()
        del obj[name]
        cases.append((f"missing {name}", json.dumps(obj).encode()))
    for extra in ("speed", "azimuth", "q0", "__proto__"):
        obj = good_request_obj()
        obj[extra] = 1.0
        cases.append((f"unknown {extra}", json.dumps(obj).encode()))
    # not an object, not JSON, not UTF-8, empty, huge, deep
    for raw in (b"", b"null", b"[]", b"42", b'"plan"', b"true", b"{", b"}", b"{'a': 1}", b"\x00"):
        cases.append((f"raw {raw!r}", raw))
    cases.append(("latin-1", '{"schema": "\xe9"}'.encode("latin-1")))
    cases.append(("oversized", b'{"pad": "' + b"x" * (MAX_REQUEST_BYTES + 1) + b'"}'))
    cases.append(("deep nesting", b"[" * 3000 + b"]" * 3000))
    # seeded byte fuzz of a valid request
    rng = np.random.default_rng(20240611)
    for index in range(30):
        data = bytearray(good)
        for _ in range(int(rng.integers(1, 6))):
            data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        if bytes(data) != good:
            try:
                decode_request(bytes(data))
            except WireError:
                cases.append((f"fuzz {index}", bytes(data)))
    # random bytes
    for index in range(10):
        cases.append(
            (
                f"random {index}",
                rng.integers(0, 256, int(rng.integers(1, 300))).astype(np.uint8).tobytes(),
            )
        )
    return cases


MALFORMED = malformed_payloads()


def test_there_are_over_100_distinct_malformed_payloads() -> None:
    assert len({payload for _, payload in MALFORMED}) > 100


@pytest.mark.parametrize(("label", "payload"), MALFORMED, ids=[label for label, _ in MALFORMED])
def test_malformed_request_raises_a_typed_error(label: str, payload: bytes) -> None:
    with pytest.raises(WireError) as info:
        decode_request(payload)
    assert isinstance(info.value.code, ErrorCode)
    assert str(info.value), f"{label}: empty message"


def test_error_codes_name_the_problem() -> None:
    obj = good_request_obj()
    obj["version"] = 2
    with pytest.raises(WireError) as info:
        decode_request(json.dumps(obj).encode())
    assert info.value.code is ErrorCode.UNSUPPORTED_VERSION
    assert "version 2" in str(info.value)
    obj = good_request_obj()
    obj["speed_mps"] = -1.0
    with pytest.raises(WireError) as info:
        decode_request(json.dumps(obj).encode())
    assert info.value.code is ErrorCode.OUT_OF_RANGE
    assert "speed_mps=-1" in str(info.value)
    obj = good_request_obj()
    obj["start_q_rad"] = [0.0, 0.0, 0.0]
    with pytest.raises(WireError) as info:
        decode_request(json.dumps(obj).encode())
    assert "3 values; expected 4" in str(info.value)
    with pytest.raises(WireError) as info:
        decode_request(b"x" * (MAX_REQUEST_BYTES + 1))
    assert info.value.code is ErrorCode.TOO_LARGE
    with pytest.raises(WireError) as info:
        decode_request(b'{"schema": "other", "version": 1}')
    assert info.value.code is ErrorCode.WRONG_SCHEMA


def test_a_number_too_large_or_a_repeated_key_is_named_in_the_error() -> None:
    text = json.dumps(good_request_obj()).replace('"speed_mps": 4.25', '"speed_mps": 1' + "0" * 400)
    with pytest.raises(WireError) as info:
        decode_request(text.encode())
    assert info.value.code is ErrorCode.OUT_OF_RANGE
    assert "speed_mps is an integer too large" in str(info.value)
    text = json.dumps(good_request_obj())[:-1] + ', "azimuth_deg": 0.0}'
    with pytest.raises(WireError) as info:
        decode_request(text.encode())
    assert info.value.code is ErrorCode.MALFORMED
    assert "'azimuth_deg' appears more than once" in str(info.value)
    # the other decoders take the same numbers: an arm frame, and a plan reply's arrays
    frame = json.loads(encode_arm_frame(ArmFrame(0.5, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)))
    frame["hand_m"] = [0.0, 0.0, 10**400]
    with pytest.raises(WireError) as info:
        decode_arm_frame(json.dumps(frame).encode())
    assert "hand_m[2] is an integer too large" in str(info.value)
    reply = json.loads(encode_plan(fake_plan(REQUEST)))
    reply["frames"]["q_rad"]["shape"] = [2**62, 2**62]  # wraps to 0 in int64 arithmetic
    reply["frames"]["q_rad"]["data"] = ""
    with pytest.raises(WireError, match="needs"):
        decode_plan(json.dumps(reply).encode())


def test_encode_request_rejects_bad_values_before_sending() -> None:
    with pytest.raises(WireError):
        encode_request(PlanRequest(azimuth_deg=math.nan, elevation_deg=0.0, speed_mps=1.0))
    with pytest.raises(WireError):
        encode_request(PlanRequest(0.0, 0.0, -2.0))
    with pytest.raises(WireError):
        encode_request(PlanRequest(0.0, 0.0, 2.0, start_q_rad=(0.0, 0.0)))
    with pytest.raises(WireError):
        encode_request(PlanRequest(0.0, 0.0, 2.0, warm_start_ddq_rad_s2=((0.0,) * 4, (0.0,))))
    with pytest.raises(WireError):
        encode_request(PlanRequest(0.0, 0.0, 2.0, release_frames=0))


def test_a_replan_request_round_trips_with_its_warm_start_as_float32() -> None:
    rng = np.random.default_rng(7)
    warm = rng.uniform(-300.0, 300.0, (85, 4))  # the longest a re-plan sends: 60 + 25 frames
    request = dataclasses.replace(
        REQUEST,
        release_frames=13,
        warm_start_ddq_rad_s2=tuple(tuple(float(x) for x in row) for row in warm),
    )
    payload = encode_request(request)
    assert len(payload) < MAX_REQUEST_BYTES
    back = decode_request(payload)
    assert back.release_frames == 13
    assert dataclasses.replace(back, warm_start_ddq_rad_s2=None) == dataclasses.replace(
        request, warm_start_ddq_rad_s2=None
    )
    table = np.array(back.warm_start_ddq_rad_s2)
    np.testing.assert_array_equal(table, warm.astype("<f4").astype(float))
    # a request without them is the request of before: no new keys sent but nulls
    plain = json.loads(encode_request(REQUEST))
    assert plain["release_frames"] is None and plain["warm_start_ddq_rad_s2"] is None
    del plain["release_frames"], plain["warm_start_ddq_rad_s2"]
    assert decode_request(json.dumps(plain).encode()) == REQUEST


def test_request_round_trip_is_exact() -> None:
    assert decode_request(encode_request(REQUEST)) == REQUEST
    bare = PlanRequest(azimuth_deg=-30.0, elevation_deg=10.0, speed_mps=0.0)
    assert decode_request(encode_request(bare)) == bare
    assert len(encode_request(REQUEST)) < 400


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    azimuth=st.floats(-180, 180),
    elevation=st.floats(-90, 90),
    speed=st.floats(0, 100),
    q=st.none() | st.tuples(*[st.floats(-6.28, 6.28)] * 4),
    dq=st.none() | st.tuples(*[st.floats(-100, 100)] * 4),
    agility=st.floats(0, 1),
    timeout_ms=st.none() | st.floats(0.001, 60_000),
)
def test_request_round_trip_hypothesis(
    azimuth, elevation, speed, q, dq, agility, timeout_ms
) -> None:
    request = PlanRequest(azimuth, elevation, speed, q, dq, agility, timeout_ms)
    assert decode_request(encode_request(request)) == request


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_arbitrary_bytes_never_crash_the_decoder(data: bytes) -> None:
    try:
        decode_request(data)
    except WireError as exc:
        assert isinstance(exc.code, ErrorCode)


@settings(max_examples=200, deadline=None)
@given(
    st.dictionaries(
        st.text(max_size=12), st.none() | st.booleans() | finite | st.text(max_size=8), max_size=8
    )
)
def test_arbitrary_objects_never_crash_the_decoder(obj: dict) -> None:
    obj.setdefault("schema", "throwopt.plan_request")
    obj.setdefault("version", 1)
    try:
        decode_request(json.dumps(obj).encode())
    except WireError as exc:
        assert isinstance(exc.code, ErrorCode)


def _assert_plans_equal(a: Plan, b: Plan, samples_rtol: float) -> None:
    assert (a.status, a.message, a.request, a.joint_names, a.urdf, a.ball_frame) == (
        b.status,
        b.message,
        b.request,
        b.joint_names,
        b.urdf,
        b.ball_frame,
    )
    assert (a.solver, a.iterations, a.max_speed_mps, a.solve_time_ms) == (
        b.solver,
        b.iterations,
        b.max_speed_mps,
        b.solve_time_ms,
    )
    assert a.frames is not None and b.frames is not None
    for name in ("t_s", "q_rad", "dq_rad_s", "tau_ff_nm", "kp_nm_rad", "kd_nm_s_rad"):
        np.testing.assert_array_equal(
            getattr(a.frames, name), getattr(b.frames, name), err_msg=name
        )
    assert a.frames.release_index == b.frames.release_index
    assert a.frames.period_s == b.frames.period_s
    assert a.release is not None and b.release is not None
    assert a.release.t_s == b.release.t_s
    for name in ("q_rad", "dq_rad_s", "ball_position_m", "ball_velocity_mps"):
        np.testing.assert_array_equal(getattr(a.release, name), getattr(b.release, name))
    for name in ("t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        # float32: |x - y| <= 2^-24 |x| (round to nearest), plus denormal slack
        np.testing.assert_allclose(y, x, rtol=samples_rtol, atol=1e-38, err_msg=name)


def test_plan_round_trip_frames_exact_samples_float32() -> None:
    plan = fake_plan(REQUEST, samples=1000, frames=100)
    decoded = decode_plan(encode_plan(plan, server="test"))
    _assert_plans_equal(plan, decoded, samples_rtol=2.0**-24)


def test_plan_round_trip_float64_is_exact() -> None:
    plan = fake_plan(REQUEST, samples=1000, frames=100)
    decoded = decode_plan(encode_plan(plan, samples_dtype="<f8"))
    _assert_plans_equal(plan, decoded, samples_rtol=0.0)


def test_plan_payload_sizes() -> None:
    """A 1 s plan (1000 samples, 100 frames): base64 float32 is < 40 % of decimal JSON."""
    plan = fake_plan(REQUEST, samples=1000, frames=100)
    f4 = len(encode_plan(plan))
    f8 = len(encode_plan(plan, samples_dtype="<f8"))
    text = len(
        json.dumps(
            {
                n: getattr(plan, n).tolist()
                for n in ("t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm")
            }
        )
    )
    print(f"1 s plan payload: f4 {f4} B, f8 {f8} B, samples alone as JSON text {text} B")
    assert f4 < 0.4 * text
    assert f4 < 0.6 * f8
    assert f4 < 120_000


def test_empty_plan_round_trip() -> None:
    plan = Plan(
        status=PlanStatus.INFEASIBLE,
        message="too fast",
        solve_time_ms=2.0,
        request=REQUEST,
        joint_names=("a", "b", "c", "d"),
        urdf="u",
        ball_frame="ball",
        max_speed_mps=6.5,
    )
    decoded = decode_plan(encode_plan(plan))
    assert decoded.status is PlanStatus.INFEASIBLE
    assert decoded.max_speed_mps == 6.5
    assert decoded.frames is None and decoded.release is None
    assert decoded.t_s.size == 0 and decoded.q_rad.size == 0


def test_corrupted_plan_reply_raises() -> None:
    good = json.loads(encode_plan(fake_plan(REQUEST)))
    bad = json.loads(json.dumps(good))
    bad["frames"]["q_rad"]["data"] = base64.b64encode(b"\x00" * 8).decode()
    with pytest.raises(WireError):
        decode_plan(json.dumps(bad).encode())
    bad = json.loads(json.dumps(good))
    bad["samples"]["q_rad"]["dtype"] = "<i4"
    with pytest.raises(WireError):
        decode_plan(json.dumps(bad).encode())
    bad = json.loads(json.dumps(good))
    bad["status"] = "great"
    with pytest.raises(WireError):
        decode_plan(json.dumps(bad).encode())
    for cut in range(0, 2000, 97):
        with pytest.raises(WireError):
            decode_plan(encode_plan(fake_plan(REQUEST))[:cut])


def test_status_mapping_is_one_to_one() -> None:
    replies = {s for s in PlanStatus if is_reply_status(s)}
    assert replies == {PlanStatus.OK, PlanStatus.OK_FALLBACK, PlanStatus.INFEASIBLE}
    codes = set()
    for status in set(PlanStatus) - replies:
        plan = Plan(status, "why", 1.0, REQUEST, (), "", "")
        error = error_for_status(plan)
        assert error.status is status and error.message == "why"
        codes.add(error.code)
        back = decode_error(encode_error(error))
        assert back == error
    assert len(codes) == len(set(PlanStatus) - replies)
    with pytest.raises(ValueError):
        error_for_status(Plan(PlanStatus.OK, "", 1.0, REQUEST, (), "", ""))


def test_error_reply_round_trip_and_unreadable() -> None:
    error = ErrorReply(
        ErrorCode.OUT_OF_RANGE, "speed_mps=-1 m/s is outside [0, 100] m/s", server="s1"
    )
    back = decode_error(encode_error(error))
    assert back == error and back.status is PlanStatus.INVALID
    garbage = decode_error(b"zenoh: query timed out")
    assert garbage.status is PlanStatus.FAILED and "zenoh: query timed out" in garbage.message


def test_arm_frame_round_trip_keeps_occlusions() -> None:
    frame = ArmFrame(
        t_s=1.25,
        shoulder_m=(0.0, 0.0, 0.0),
        elbow_m=(0.1, math.nan, -0.3),
        hand_m=(0.4, 0.1, -0.2),
        ua_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        fa_quat_wxyz=(math.nan,) * 4,
    )
    operator, back = decode_arm_frame(encode_arm_frame(frame, operator="alice"))
    assert operator == "alice"
    assert back.t_s == frame.t_s
    np.testing.assert_array_equal(np.asarray(back.elbow_m), np.asarray(frame.elbow_m))
    np.testing.assert_array_equal(np.asarray(back.fa_quat_wxyz), np.asarray(frame.fa_quat_wxyz))
    np.testing.assert_array_equal(np.asarray(back.hand_m), np.asarray(frame.hand_m))
    with pytest.raises(WireError):
        decode_arm_frame(b'{"schema": "throwopt.arm_frame", "version": 1, "t_s": 0}')


def test_telemetry_round_trip() -> None:
    sample = Telemetry("c1", 3.5, 0.25, (0.1, 0.2, 0.3, 0.4), "assist", ("plan_ok",))
    assert decode_telemetry(encode_telemetry(sample)) == sample
