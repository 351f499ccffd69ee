"""The request schema: one set of fields and bounds, the same verdict on every path in.

A request comes in as a wire payload (:func:`throwopt.net.wire.decode_request`), as an entry of a
``throwopt plan --batch`` file (:func:`throwopt.planner.io.request_from_json`) or built in Python
and handed to the planner (:func:`throwopt.planner.request.check_request`). Each case below is
put through all three: they accept the same requests and refuse the others with the same
message.
"""

from __future__ import annotations

import argparse
import base64
import json
import math

import numpy as np
import pytest

from throwopt.errors import RequestError
from throwopt.net.wire import ErrorCode, WireError, decode_request
from throwopt.planner.io import request_from_json
from throwopt.planner.request import (
    JOINT_COUNT,
    MAX_ABS_AZIMUTH_DEG,
    MAX_ABS_DDQ_RAD_S2,
    MAX_ABS_DQ_RAD_S,
    MAX_ABS_ELEVATION_DEG,
    MAX_ABS_Q_RAD,
    MAX_RELEASE_FRAMES,
    MAX_SPEED_MPS,
    MAX_TIMEOUT_MS,
    MAX_WARM_START_FRAMES,
    MalformedRequestError,
    PlanRequest,
    RequestRangeError,
    check_request,
    request_from_fields,
    timeout_ms_option,
)

BASE = {"azimuth_deg": 10.0, "elevation_deg": 20.0, "speed_mps": 5.0}


def _warm(rows: int, value: float = 0.0) -> list[list[float]]:
    return [[value] * JOINT_COUNT for _ in range(rows)]


#: (label, the fields beside BASE, None if accepted else (error class, message fragment)).
CASES: list[tuple[str, dict, tuple[type[RequestError], str] | None]] = [
    ("plain", {}, None),
    (
        "every field",
        {
            "start_q_rad": [2.0, 0.0, 0.0, 2.4],
            "start_dq_rad_s": [0.5, 0.0, -0.5, 0.0],
            "agility": 0.75,
            "timeout_ms": 8.0,
            "release_frames": 12,
            "warm_start_ddq_rad_s2": _warm(37),
        },
        None,
    ),
    (
        "nulls are the defaults",
        {
            "start_q_rad": None,
            "start_dq_rad_s": None,
            "agility": None,
            "timeout_ms": None,
            "release_frames": None,
            "warm_start_ddq_rad_s2": None,
        },
        None,
    ),
    ("azimuth at its bound", {"azimuth_deg": -MAX_ABS_AZIMUTH_DEG}, None),
    (
        "azimuth beyond",
        {"azimuth_deg": 180.5},
        (RequestRangeError, "azimuth_deg=180.5 deg is outside [-180, 180] deg"),
    ),
    ("elevation at its bound", {"elevation_deg": MAX_ABS_ELEVATION_DEG}, None),
    (
        "elevation beyond",
        {"elevation_deg": -90.5},
        (RequestRangeError, "elevation_deg=-90.5 deg is outside [-90, 90] deg"),
    ),
    ("speed 0", {"speed_mps": 0.0}, None),
    ("speed at its bound", {"speed_mps": MAX_SPEED_MPS}, None),
    (
        "speed beyond",
        {"speed_mps": 100.5},
        (RequestRangeError, "speed_mps=100.5 m/s is outside [0, 100] m/s"),
    ),
    (
        "speed negative",
        {"speed_mps": -1.0},
        (RequestRangeError, "speed_mps=-1 m/s is outside [0, 100] m/s"),
    ),
    ("speed NaN", {"speed_mps": math.nan}, (RequestRangeError, "speed_mps=nan is not finite")),
    (
        "speed a string",
        {"speed_mps": "5"},
        (MalformedRequestError, "speed_mps is str '5'; expected a number"),
    ),
    (
        "speed a bool",
        {"speed_mps": True},
        (MalformedRequestError, "speed_mps is bool True; expected a number"),
    ),
    (
        "speed too large for a float",
        {"speed_mps": 10**400},
        (RequestRangeError, "speed_mps is an integer too large for a float"),
    ),
    ("agility beyond", {"agility": 1.5}, (RequestRangeError, "agility=1.5 is outside [0, 1]")),
    ("timeout at its bound", {"timeout_ms": MAX_TIMEOUT_MS}, None),
    (
        "timeout 0",
        {"timeout_ms": 0.0},
        (RequestRangeError, "timeout_ms=0 ms is outside (0, 60000] ms"),
    ),
    (
        "timeout beyond",
        {"timeout_ms": 60_001.0},
        (RequestRangeError, "timeout_ms=60001 ms is outside (0, 60000] ms"),
    ),
    ("release frames at the bounds", {"release_frames": MAX_RELEASE_FRAMES}, None),
    (
        "release frames 0",
        {"release_frames": 0},
        (RequestRangeError, "release_frames=0 frames is outside [1, 60] frames"),
    ),
    (
        "release frames a float",
        {"release_frames": 12.0},
        (MalformedRequestError, "release_frames is 12.0; expected an integer"),
    ),
    (
        "start of 3 joints",
        {"start_q_rad": [0.0, 0.0, 0.0]},
        (RequestRangeError, "start_q_rad has 3 values; expected 4 (one per joint)"),
    ),
    (
        "start a string",
        {"start_q_rad": "0,0,0,0"},
        (MalformedRequestError, "start_q_rad is str; expected a list of 4 numbers"),
    ),
    (
        "start beyond 2 pi",
        {"start_q_rad": [0.0, 0.0, 0.0, 6.3]},
        (RequestRangeError, "start_q_rad[3]=6.3 rad exceeds the sanity bound +-6.28319 rad"),
    ),
    ("start at 2 pi", {"start_q_rad": [0.0, 0.0, 0.0, MAX_ABS_Q_RAD]}, None),
    (
        "start velocity beyond",
        {"start_dq_rad_s": [0.0, -100.5, 0.0, 0.0]},
        (RequestRangeError, "start_dq_rad_s[1]=-100.5 rad/s exceeds the sanity bound +-100 rad/s"),
    ),
    ("start velocity at its bound", {"start_dq_rad_s": [0.0, -MAX_ABS_DQ_RAD_S, 0.0, 0.0]}, None),
    (
        "start velocity not finite",
        {"start_dq_rad_s": [0.0, 0.0, math.inf, 0.0]},
        (RequestRangeError, "start_dq_rad_s[2]=inf is not finite"),
    ),
    (
        "warm start of the most frames",
        {"warm_start_ddq_rad_s2": _warm(MAX_WARM_START_FRAMES)},
        None,
    ),
    (
        "warm start too long",
        {"warm_start_ddq_rad_s2": _warm(MAX_WARM_START_FRAMES + 1)},
        (RequestRangeError, "warm_start_ddq_rad_s2 has shape [121, 4]; expected [1..120, 4]"),
    ),
    (
        "warm start of 3 joints",
        {"warm_start_ddq_rad_s2": [[0.0] * 3] * 2},
        (RequestRangeError, "warm_start_ddq_rad_s2 has shape [2, 3]; expected [1..120, 4]"),
    ),
    (
        "warm start beyond",
        {"warm_start_ddq_rad_s2": _warm(2, 2 * MAX_ABS_DDQ_RAD_S2)},
        (RequestRangeError, "warm_start_ddq_rad_s2 must be finite and within +-10000 rad/s^2"),
    ),
    ("warm start at its bound", {"warm_start_ddq_rad_s2": _warm(2, -MAX_ABS_DDQ_RAD_S2)}, None),
    (
        "an unknown field",
        {"speed": 5.0},
        (MalformedRequestError, "unknown field(s) 'speed'; known: azimuth_deg"),
    ),
]

IDS = [label for label, _, _ in CASES]


def _wire_payload(fields: dict) -> bytes:
    obj = {"schema": "throwopt.plan_request", "version": 1, **fields}
    warm = obj.get("warm_start_ddq_rad_s2")
    if warm is not None:  # the wire carries a table as a float32 array
        data = np.ascontiguousarray(warm, dtype="<f4")
        obj["warm_start_ddq_rad_s2"] = {
            "dtype": "<f4",
            "shape": list(data.shape),
            "data": base64.b64encode(data.tobytes()).decode("ascii"),
        }
    return json.dumps(obj).encode()


def _python_request(fields: dict) -> PlanRequest:
    """The request as Python code builds it: tuples, and a default left out."""
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items() if v is not None}
    if "warm_start_ddq_rad_s2" in values:
        values["warm_start_ddq_rad_s2"] = tuple(tuple(r) for r in fields["warm_start_ddq_rad_s2"])
    return PlanRequest(**values)


@pytest.mark.parametrize(("label", "extra", "verdict"), CASES, ids=IDS)
def test_every_path_gives_the_same_verdict(label: str, extra: dict, verdict) -> None:
    fields = {**BASE, **extra}
    if verdict is None:
        from_batch = request_from_json(fields, 3)
        assert decode_request(_wire_payload(fields)) == from_batch, label
        assert request_from_fields(fields) == from_batch == _python_request(fields), label
        check_request(_python_request(fields))
        return
    kind, fragment = verdict
    code = ErrorCode.OUT_OF_RANGE if kind is RequestRangeError else ErrorCode.MALFORMED
    with pytest.raises(WireError) as wire:
        decode_request(_wire_payload(fields))
    message = str(wire.value)
    assert wire.value.code is code, (label, message)
    assert message.startswith("plan request: ") and fragment in message, (label, message)
    assert "\n" not in message
    with pytest.raises(kind) as batch:
        request_from_json(fields, 3)
    assert str(batch.value) == message.replace("plan request: ", "request 3: ", 1), label
    if "speed" in fields:
        return  # a PlanRequest has no unknown field
    with pytest.raises(kind) as python:
        check_request(_python_request(fields))
    assert str(python.value) == message.removeprefix("plan request: "), label


def test_a_batch_file_reads_the_replan_fields() -> None:
    """``release_frames`` and ``warm_start_ddq_rad_s2`` are read from a batch entry like every
    other field (the entry is a re-plan, as on the wire)."""
    warm = _warm(30, 12.5)
    request = request_from_json({**BASE, "release_frames": 5, "warm_start_ddq_rad_s2": warm}, 0)
    assert request.release_frames == 5
    assert request.warm_start_ddq_rad_s2 == tuple(tuple(row) for row in warm)


def test_a_batch_entry_that_is_no_object_names_its_index() -> None:
    with pytest.raises(MalformedRequestError, match=r"^request 2: expected an object, got list$"):
        request_from_json([1, 2], 2)
    with pytest.raises(MalformedRequestError, match=r"^missing field\(s\) speed_mps$"):
        request_from_json({"azimuth_deg": 0.0, "elevation_deg": 0.0})


def test_another_arm_checks_its_own_joint_count() -> None:
    request = PlanRequest(0.0, 20.0, 2.0, start_q_rad=(0.0,) * 6, start_dq_rad_s=(0.0,) * 6)
    check_request(request, joint_count=6)
    with pytest.raises(RequestRangeError, match="start_q_rad has 6 values; expected 4"):
        check_request(request)


def test_the_timeout_option_takes_what_the_schema_takes() -> None:
    assert timeout_ms_option("60000") == MAX_TIMEOUT_MS
    for text in ("0", "-1", "nan", "60000.5", "1e308"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"in \(0, 60000\] ms"):
            timeout_ms_option(text)


@pytest.mark.parametrize(
    "table",
    [[[True, 0.0, 0.0, 0.0]], [["1.5", 0.0, 0.0, 0.0]], [[0.0] * 4, "row"], [[0.0] * 4, [0.0]]],
    ids=["a bool", "a number as text", "a row that is text", "ragged rows"],
)
def test_a_warm_start_is_a_table_of_numbers(table: list) -> None:
    kind = RequestRangeError if table[-1] == [0.0] else MalformedRequestError
    with pytest.raises(kind, match=r"^request 0: warm_start_ddq_rad_s2 "):
        request_from_json({**BASE, "warm_start_ddq_rad_s2": table}, 0)
    rows = tuple(tuple(row) if isinstance(row, list) else row for row in table)
    with pytest.raises(kind, match=r"^warm_start_ddq_rad_s2 "):
        check_request(PlanRequest(0.0, 20.0, 5.0, warm_start_ddq_rad_s2=rows))
