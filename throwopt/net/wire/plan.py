"""The planner's messages: the plan request (a query), the plan (its reply) and the error reply.

The request's fields and bounds are the planner's request schema
(:mod:`throwopt.planner.request`); this module adds their encoding (the warm start as a float32
array) and the error codes: a missing or unknown field or a wrong type is ``malformed``, a value
out of its bound ``out_of_range``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from throwopt.net.wire.binary import ArrayReader, ArrayWriter, is_binary
from throwopt.net.wire.payload import (
    DTYPES,
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    ErrorCode,
    WireError,
    check_envelope,
    decode_array,
    dumps,
    encode_array,
    finite_or_none,
    float_list,
    load_object,
    number,
    string,
)
from throwopt.planner.request import (
    MalformedRequestError,
    PlanRequest,
    RequestRangeError,
    request_from_fields,
)
from throwopt.planner.result import Frames, Plan, PlanStatus, Release

__all__ = [
    "BINARY_PLAN_VERSION",
    "ERROR_SCHEMA",
    "MAX_PLAN_BYTES",
    "MAX_REQUEST_BYTES",
    "PLAN_SCHEMA",
    "PLAN_VERSIONS",
    "PLAN_VERSION_PARAMETER",
    "REQUEST_SCHEMA",
    "ErrorReply",
    "decode_error",
    "decode_plan",
    "decode_plan_reply",
    "decode_request",
    "encode_error",
    "encode_plan",
    "encode_request",
    "error_for_status",
    "is_reply_status",
    "plan_server",
    "plan_version",
]

REQUEST_SCHEMA = "throwopt.plan_request"
PLAN_SCHEMA = "throwopt.plan"
ERROR_SCHEMA = "throwopt.error"
#: The plan reply's binary form (:mod:`throwopt.net.wire.binary`); version 1 is JSON.
BINARY_PLAN_VERSION = 2
#: The plan reply's versions this side reads and writes.
PLAN_VERSIONS = (SCHEMA_VERSION, BINARY_PLAN_VERSION)
#: The query parameter (``throwopt/v1/plan?plan_version=2``) asking for that reply version;
#: a query without it gets version 1.
PLAN_VERSION_PARAMETER = "plan_version"

#: Largest plan request accepted [bytes] (a full request is ~250 bytes).
MAX_REQUEST_BYTES = 4096
#: Largest plan reply accepted [bytes] (a 1 s plan is ~100 kB).
MAX_PLAN_BYTES = 8 * 1024 * 1024

_STATUS_CODE = {
    PlanStatus.INVALID: ErrorCode.PLANNER_INVALID,
    PlanStatus.FAILED: ErrorCode.PLANNER_FAILED,
    PlanStatus.TIMEOUT: ErrorCode.PLANNER_TIMEOUT,
}


@dataclass(frozen=True, slots=True)
class ErrorReply:
    """The content of an error reply.

    Attributes:
        code: What the error is about.
        message: What is wrong, in words (quantity, value, bound, unit).
        status: The plan status a client reports (``code.status`` unless given).
        server: Who answered (``pid@host/worker``), empty if unknown.
    """

    code: ErrorCode
    message: str
    status: PlanStatus | None = None
    server: str = ""

    def __post_init__(self) -> None:
        if self.status is None:
            object.__setattr__(self, "status", self.code.status)

    @classmethod
    def from_wire_error(cls, error: WireError, *, server: str = "") -> ErrorReply:
        return cls(code=error.code, message=str(error), server=server)


# --------------------------------------------------------------------------------------------
# plan request


def _request_fields(request: PlanRequest) -> dict[str, Any]:
    return {
        "azimuth_deg": float(request.azimuth_deg),
        "elevation_deg": float(request.elevation_deg),
        "speed_mps": float(request.speed_mps),
        "start_q_rad": None
        if request.start_q_rad is None
        else [float(v) for v in request.start_q_rad],
        "start_dq_rad_s": None
        if request.start_dq_rad_s is None
        else [float(v) for v in request.start_dq_rad_s],
        "agility": float(request.agility),
        "timeout_ms": None if request.timeout_ms is None else float(request.timeout_ms),
        "release_frames": request.release_frames,
        "warm_start_ddq_rad_s2": None
        if request.warm_start_ddq_rad_s2 is None
        else encode_array(np.asarray(request.warm_start_ddq_rad_s2, dtype=float), "<f4"),
    }


def _request_from_object(obj: Mapping[str, Any], what: str) -> PlanRequest:
    """The request of a JSON object (its ``schema`` and ``version`` aside), by the request
    schema; its errors as :class:`WireError`."""
    fields = {name: value for name, value in obj.items() if name not in ("schema", "version")}

    def decode_table(value: Any) -> np.ndarray:
        return decode_array(value, "warm_start_ddq_rad_s2", what, 2)

    try:
        return request_from_fields(fields, what, decode_table=decode_table)
    except RequestRangeError as exc:
        raise WireError(ErrorCode.OUT_OF_RANGE, str(exc)) from None
    except MalformedRequestError as exc:
        raise WireError(ErrorCode.MALFORMED, str(exc)) from None


def encode_request(request: PlanRequest) -> bytes:
    """A plan request as a ``throwopt.plan_request`` v1 payload.

    The request is checked by the same schema as on the service side, so a bad request fails
    here (:class:`WireError`) without a round trip.
    """
    try:
        fields = _request_fields(request)
    except (TypeError, ValueError) as exc:  # e.g. a ragged warm-start table
        raise WireError(ErrorCode.MALFORMED, f"plan request: {exc}") from None
    # a value JSON cannot carry is named before anything else
    for name in ("azimuth_deg", "elevation_deg", "speed_mps", "agility", "timeout_ms"):
        value = fields[name]
        if value is not None and not math.isfinite(value):
            raise WireError(ErrorCode.OUT_OF_RANGE, f"plan request: {name}={value} is not finite")
    for name in ("start_q_rad", "start_dq_rad_s"):
        vector = fields[name]
        if vector is not None and not all(math.isfinite(v) for v in vector):
            raise WireError(ErrorCode.OUT_OF_RANGE, f"plan request: {name} is not finite")
    payload = {"schema": REQUEST_SCHEMA, "version": SCHEMA_VERSION, **fields}
    _request_from_object(payload, "plan request")  # the service's checks, on this side
    return dumps(payload)


def decode_request(payload: bytes | bytearray | memoryview) -> PlanRequest:
    """A ``throwopt.plan_request`` payload as a :class:`PlanRequest`; raises :class:`WireError`."""
    obj = load_object(payload, MAX_REQUEST_BYTES, "plan request")
    check_envelope(obj, REQUEST_SCHEMA, "plan request")
    return _request_from_object(obj, "plan request")


# --------------------------------------------------------------------------------------------
# plan


def plan_version(value: str | None) -> int:
    """The plan reply version a query's :data:`PLAN_VERSION_PARAMETER` asks for (1 without
    one); raises :class:`WireError` (``unsupported_version``) for any other value."""
    if value is None:
        return SCHEMA_VERSION
    for version in PLAN_VERSIONS:
        if value.strip() == str(version):
            return version
    raise WireError(
        ErrorCode.UNSUPPORTED_VERSION,
        f"query parameter {PLAN_VERSION_PARAMETER}={value!r:.20} is not supported (this side "
        f"writes {' or '.join(str(v) for v in PLAN_VERSIONS)})",
    )


def is_reply_status(status: PlanStatus) -> bool:
    """Whether the service answers this status with a plan reply (else an error reply)."""
    return status.is_usable or status is PlanStatus.INFEASIBLE


def error_for_status(plan: Plan, *, server: str = "") -> ErrorReply:
    """The error reply for a plan whose status is answered by ``reply_err``."""
    code = _STATUS_CODE.get(plan.status)
    if code is None:
        raise ValueError(f"status {plan.status.value} is answered by a plan reply, not an error")
    message = plan.message or f"planner status {plan.status.value}"
    return ErrorReply(code=code, message=message, status=plan.status, server=server)


def encode_plan(
    plan: Plan, *, server: str = "", samples_dtype: str = "<f4", version: int = SCHEMA_VERSION
) -> bytes:
    """A plan as a ``throwopt.plan`` payload: version 1 is one JSON object (arrays in base64),
    version 2 the same object as the header of a binary payload whose arrays follow it raw
    (:mod:`throwopt.net.wire.binary`).

    Args:
        plan: The planner's result (any status; the service only sends the reply statuses).
        server: Who answered, for logs and scale-out tests.
        samples_dtype: ``"<f4"`` (default) or ``"<f8"`` for the 1 ms samples; frames are always
            ``"<f8"``.
        version: :data:`PLAN_VERSIONS`: 1 (JSON) or 2 (binary).
    """
    if samples_dtype not in DTYPES:
        raise ValueError(f"samples_dtype={samples_dtype!r}; expected one of {list(DTYPES)}")
    if version not in PLAN_VERSIONS:
        raise ValueError(f"version={version!r}; expected one of {list(PLAN_VERSIONS)}")
    if version == BINARY_PLAN_VERSION:
        writer = ArrayWriter()
        return writer.pack(_plan_body(plan, server, samples_dtype, version, writer.add))
    return dumps(_plan_body(plan, server, samples_dtype, version, encode_array))


def _plan_body(
    plan: Plan,
    server: str,
    samples_dtype: str,
    version: int,
    array: Callable[[np.ndarray, str], dict[str, Any]],
) -> dict[str, Any]:
    """The plan's JSON object, each array as ``array(values, dtype)`` makes it."""
    release = plan.release
    frames = plan.frames
    return {
        "schema": PLAN_SCHEMA,
        "version": version,
        "server": server,
        "status": plan.status.value,
        "message": plan.message,
        "solve_time_ms": finite_or_none(plan.solve_time_ms),
        "solver": plan.solver,
        "iterations": int(plan.iterations),
        "request": None if plan.request is None else _request_fields(plan.request),
        "joint_names": list(plan.joint_names),
        "urdf": plan.urdf,
        "ball_frame": plan.ball_frame,
        "max_speed_mps": finite_or_none(plan.max_speed_mps),
        "release": None
        if release is None
        else {
            "t_s": float(release.t_s),
            "q_rad": release.q_rad.tolist(),
            "dq_rad_s": release.dq_rad_s.tolist(),
            "ball_position_m": release.ball_position_m.tolist(),
            "ball_velocity_mps": release.ball_velocity_mps.tolist(),
        },
        "frames": None
        if frames is None
        else {
            "period_s": float(frames.period_s),
            "release_index": int(frames.release_index),
            "kp_nm_rad": frames.kp_nm_rad.tolist(),
            "kd_nm_s_rad": frames.kd_nm_s_rad.tolist(),
            "t_s": array(frames.t_s, "<f8"),
            "q_rad": array(frames.q_rad, "<f8"),
            "dq_rad_s": array(frames.dq_rad_s, "<f8"),
            "tau_ff_nm": array(frames.tau_ff_nm, "<f8"),
        },
        "samples": {
            name: array(getattr(plan, name), samples_dtype)
            for name in ("t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm")
        },
    }


def decode_plan(payload: bytes | bytearray | memoryview) -> Plan:
    """A ``throwopt.plan`` payload as a :class:`Plan`; raises :class:`WireError`."""
    return decode_plan_reply(payload)[0]


def decode_plan_reply(payload: bytes | bytearray | memoryview) -> tuple[Plan, str]:
    """A ``throwopt.plan`` payload, version 1 (JSON) or 2 (binary), as a :class:`Plan` and who
    sent it (its ``server``, '' if absent or not a string), parsed once; raises
    :class:`WireError`."""
    what = "plan reply"
    if is_binary(payload):
        reader = ArrayReader(payload, MAX_PLAN_BYTES, what)
        obj = reader.header
        note = " in the binary form; 1 is JSON"
        check_envelope(obj, PLAN_SCHEMA, what, (BINARY_PLAN_VERSION,), note)
        plan = _plan_from_object(obj, what, reader.array)
        reader.finish()
    else:
        obj = load_object(payload, MAX_PLAN_BYTES, what)
        note = " as JSON; 2 is the binary form"
        check_envelope(obj, PLAN_SCHEMA, what, (SCHEMA_VERSION,), note)
        plan = _plan_from_object(obj, what, decode_array)
    server = obj.get("server", "")
    return plan, server if isinstance(server, str) else ""


def _plan_from_object(
    obj: Mapping[str, Any], what: str, read_array: Callable[[Any, str, str, int], np.ndarray]
) -> Plan:
    """The plan of a JSON object (its envelope checked), each array read by ``read_array``."""
    try:
        status = PlanStatus(obj.get("status"))
    except ValueError as exc:
        raise WireError(
            ErrorCode.MALFORMED, f"{what}: unknown status {obj.get('status')!r}"
        ) from exc
    request_obj = obj.get("request")
    request = None
    if request_obj is not None:
        if not isinstance(request_obj, dict):
            raise WireError(ErrorCode.MALFORMED, f"{what}: request is not an object")
        request = _request_from_object(request_obj, f"{what} request")
    names = obj.get("joint_names")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise WireError(ErrorCode.MALFORMED, f"{what}: joint_names is not a list of strings")
    solve_time = obj.get("solve_time_ms")
    max_speed = obj.get("max_speed_mps")
    iterations = obj.get("iterations", 0)
    if isinstance(iterations, bool) or not isinstance(iterations, int):
        raise WireError(ErrorCode.MALFORMED, f"{what}: iterations is not an integer")
    release_obj = obj.get("release")
    release = None
    if release_obj is not None:
        if not isinstance(release_obj, dict):
            raise WireError(ErrorCode.MALFORMED, f"{what}: release is not an object")
        release = Release(
            t_s=number(release_obj, "t_s", f"{what} release"),
            q_rad=float_list(release_obj, "q_rad", f"{what} release"),
            dq_rad_s=float_list(release_obj, "dq_rad_s", f"{what} release"),
            ball_position_m=float_list(release_obj, "ball_position_m", f"{what} release"),
            ball_velocity_mps=float_list(release_obj, "ball_velocity_mps", f"{what} release"),
        )
    frames_obj = obj.get("frames")
    frames = None
    if frames_obj is not None:
        if not isinstance(frames_obj, dict):
            raise WireError(ErrorCode.MALFORMED, f"{what}: frames is not an object")
        fw = f"{what} frames"
        release_index = frames_obj.get("release_index")
        if isinstance(release_index, bool) or not isinstance(release_index, int):
            raise WireError(ErrorCode.MALFORMED, f"{fw}: release_index is not an integer")
        t_frames = read_array(frames_obj.get("t_s"), "t_s", fw, 1)
        arrays = {
            name: read_array(frames_obj.get(name), name, fw, 2)
            for name in ("q_rad", "dq_rad_s", "tau_ff_nm")
        }
        for name, array in arrays.items():
            if array.shape[0] != t_frames.size:
                raise WireError(
                    ErrorCode.MALFORMED,
                    f"{fw}: {name} has {array.shape[0]} rows; t_s has {t_frames.size}",
                )
        frames = Frames(
            period_s=number(frames_obj, "period_s", fw),
            t_s=t_frames,
            release_index=release_index,
            kp_nm_rad=float_list(frames_obj, "kp_nm_rad", fw),
            kd_nm_s_rad=float_list(frames_obj, "kd_nm_s_rad", fw),
            **arrays,
        )
    samples_obj = obj.get("samples")
    if not isinstance(samples_obj, dict):
        raise WireError(ErrorCode.MALFORMED, f"{what}: samples is not an object")
    sw = f"{what} samples"
    t_samples = read_array(samples_obj.get("t_s"), "t_s", sw, 1)
    samples = {
        name: read_array(samples_obj.get(name), name, sw, 2)
        for name in ("q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm")
    }
    for name, array in samples.items():
        if array.size and array.shape[0] != t_samples.size:
            raise WireError(
                ErrorCode.MALFORMED,
                f"{sw}: {name} has {array.shape[0]} rows; t_s has {t_samples.size}",
            )
    return Plan(
        status=status,
        message=string(obj, "message", what, ""),
        solve_time_ms=float(solve_time)
        if isinstance(solve_time, (int, float)) and not isinstance(solve_time, bool)
        else float("nan"),
        request=request,
        joint_names=tuple(names),
        urdf=string(obj, "urdf", what, ""),
        ball_frame=string(obj, "ball_frame", what, ""),
        t_s=t_samples,
        release=release,
        frames=frames,
        max_speed_mps=float(max_speed)
        if isinstance(max_speed, (int, float)) and not isinstance(max_speed, bool)
        else None,
        solver=string(obj, "solver", what, ""),
        iterations=iterations,
        **samples,
    )


def plan_server(payload: bytes | bytearray | memoryview) -> str:
    """The ``server`` field of a plan (JSON or binary) or error payload ('' if absent or
    unreadable)."""
    try:
        if is_binary(payload):
            obj: Any = ArrayReader(payload, MAX_PLAN_BYTES, "plan reply").header
        else:
            obj = json.loads(bytes(payload))
    except (WireError, ValueError, RecursionError):
        return ""
    value = obj.get("server", "") if isinstance(obj, dict) else ""
    return value if isinstance(value, str) else ""


# --------------------------------------------------------------------------------------------
# error reply


def encode_error(error: ErrorReply) -> bytes:
    """An error reply as a ``throwopt.error`` v1 payload."""
    status = error.status if error.status is not None else error.code.status
    return dumps(
        {
            "schema": ERROR_SCHEMA,
            "version": SCHEMA_VERSION,
            "server": error.server,
            "code": error.code.value,
            "status": status.value,
            "message": error.message,
        }
    )


def decode_error(payload: bytes | bytearray | memoryview) -> ErrorReply:
    """An error payload as an :class:`ErrorReply`. Never raises: an unreadable error payload
    (e.g. from a foreign queryable or Zenoh itself) becomes ``MALFORMED``/``FAILED`` quoting it."""
    try:
        obj = load_object(payload, MAX_MESSAGE_BYTES, "error reply")
        check_envelope(obj, ERROR_SCHEMA, "error reply")
        code = ErrorCode(str(obj.get("code")))
        status = PlanStatus(obj.get("status", code.status.value))
        message = string(obj, "message", "error reply", "")
        server = string(obj, "server", "error reply", "")
    except (WireError, ValueError) as exc:
        text = bytes(payload)[:200].decode("utf-8", errors="replace")
        return ErrorReply(
            code=ErrorCode.MALFORMED,
            message=f"unreadable error reply ({exc}): {text!r}",
            status=PlanStatus.FAILED,
        )
    return ErrorReply(code=code, message=message, status=status, server=server)
