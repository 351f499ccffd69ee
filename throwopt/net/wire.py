"""The versioned wire schema of the Zenoh keys ``throwopt/v1/...``.

Choice of encoding
------------------
Every payload is one UTF-8 JSON object with a ``schema`` name and an integer ``version``. JSON
because the payloads are small and rare (a plan request is ~200 bytes and goes out once per throw),
because any tool (``z_get``, a browser, a notebook) can read and write it without our code, and
because a typed error that says *which field* is wrong is easy to produce and to read. The one
place where JSON text would be wasteful is the plan's trajectory (1 ms samples of a ~1 s plan:
~1000 x 4 x 4 floats plus time), so numeric arrays travel inside the JSON as base64 of raw
little-endian IEEE floats with their dtype and shape::

    {"dtype": "<f8", "shape": [101, 4], "data": "AAAA..."}

The executable part of a plan (the per-frame MIT setpoints, :class:`~throwopt.planner.Frames`)
is sent as float64, so the client checks and executes exactly what the planner checked. The 1 ms
samples default to float32 (relative error 6e-8, i.e. < 1 microradian on a joint angle), which
halves the reply. A 1 s plan is then ~100 kB instead of ~300 kB as decimal JSON text
(see :func:`encode_plan` and ``tests/test_wire.py`` for the measured sizes).

Schemas (version 1)
-------------------
``throwopt.plan_request`` (query payload on ``throwopt/v1/plan``, at most
:data:`MAX_REQUEST_BYTES`)::

    {"schema": "throwopt.plan_request", "version": 1,
     "azimuth_deg": float, "elevation_deg": float, "speed_mps": float,
     "start_q_rad": [4 floats] | null, "start_dq_rad_s": [4 floats] | null,
     "agility": float (0..1, default 0.5), "timeout_ms": float | null,
     "release_frames": int | null, "warm_start_ddq_rad_s2": ARRAY (frames, 4) | null}

The last two are optional (absent = null) and make a *re-plan*: a plan that continues a running
one from its state at a later frame (:meth:`~throwopt.planner.result.Plan.continuation`), with
the release at the same instant (``release_frames``, 1..60) and the running plan's own
accelerations as the solver's start (sent as float32: a starting guess, not a setpoint). A
request without them is the same request as before they existed.

``throwopt.plan`` (a reply; statuses ``ok``, ``ok_fallback``, ``infeasible``)::

    {"schema": "throwopt.plan", "version": 1, "server": str,
     "status": str, "message": str, "solve_time_ms": float, "solver": str, "iterations": int,
     "request": {the request fields} | null, "joint_names": [str], "urdf": str,
     "ball_frame": str, "max_speed_mps": float | null,
     "release": {"t_s", "q_rad", "dq_rad_s", "ball_position_m", "ball_velocity_mps"} | null,
     "frames": {"period_s", "release_index", "kp_nm_rad", "kd_nm_s_rad",
                "t_s": ARRAY, "q_rad": ARRAY, "dq_rad_s": ARRAY, "tau_ff_nm": ARRAY} | null,
     "samples": {"t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm": ARRAY each}}

``throwopt.error`` (an error reply, ``Query.reply_err``)::

    {"schema": "throwopt.error", "version": 1, "server": str,
     "code": ErrorCode value, "status": PlanStatus value, "message": str}

``throwopt.arm_frame`` (``throwopt/v1/mocap/<operator>``; an occluded marker is ``null``),
``throwopt.telemetry`` (``throwopt/v1/telemetry/<client>``) and ``throwopt.status``
(``throwopt/v1/status/<client>``) are documented at their encoders.

Status mapping (one-to-one, used by the planner service)
--------------------------------------------------------
=================  ==========  ======================================
PlanStatus          Zenoh       payload
=================  ==========  ======================================
ok, ok_fallback     reply       ``throwopt.plan`` with the trajectory
infeasible          reply       ``throwopt.plan``, ``max_speed_mps``
invalid             reply_err   code ``planner_invalid``
failed              reply_err   code ``planner_failed``
timeout             reply_err   code ``planner_timeout``
=================  ==========  ======================================

A payload the service cannot accept gets a ``reply_err`` with status ``invalid`` and the code
``malformed``, ``wrong_schema``, ``unsupported_version``, ``out_of_range`` or ``too_large``; an
overloaded, stopping or broken service answers ``busy``, ``shutting_down`` or ``internal`` with
status ``failed``.
"""

from __future__ import annotations

import base64
import binascii
import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from throwopt.errors import RequestError
from throwopt.planner.result import Frames, Plan, PlanRequest, PlanStatus, Release
from throwopt.robot.config import DEFAULT_ARM

__all__ = [
    "ARM_FRAME_SCHEMA",
    "ERROR_SCHEMA",
    "MAX_REQUEST_BYTES",
    "PLAN_SCHEMA",
    "REQUEST_SCHEMA",
    "SCHEMA_VERSION",
    "ErrorCode",
    "ErrorReply",
    "Telemetry",
    "WireError",
    "decode_arm_frame",
    "decode_error",
    "decode_plan",
    "decode_plan_reply",
    "decode_request",
    "decode_telemetry",
    "encode_arm_frame",
    "encode_error",
    "encode_plan",
    "encode_request",
    "encode_telemetry",
    "error_for_status",
    "is_reply_status",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: The one schema version this module speaks.
SCHEMA_VERSION = 1
REQUEST_SCHEMA = "throwopt.plan_request"
PLAN_SCHEMA = "throwopt.plan"
ERROR_SCHEMA = "throwopt.error"
ARM_FRAME_SCHEMA = "throwopt.arm_frame"
TELEMETRY_SCHEMA = "throwopt.telemetry"
STATUS_SCHEMA = "throwopt.status"

#: Largest plan request accepted [bytes] (a full request is ~250 bytes).
MAX_REQUEST_BYTES = 4096
#: Largest plan reply accepted [bytes] (a 1 s plan is ~100 kB).
MAX_PLAN_BYTES = 8 * 1024 * 1024
#: Largest mocap or telemetry message accepted [bytes].
MAX_MESSAGE_BYTES = 16384

#: Number of joints on the wire (URDF order).
JOINT_COUNT = len(DEFAULT_ARM.can_ids)
#: Sanity bounds of a request. The planner judges feasibility; these only reject the absurd.
MAX_ABS_AZIMUTH_DEG = 360.0
MAX_ABS_ELEVATION_DEG = 90.0
MAX_SPEED_MPS = 100.0
MAX_ABS_Q_RAD = 2.0 * math.pi
MAX_ABS_DQ_RAD_S = 100.0
MAX_TIMEOUT_MS = 60_000.0
MAX_RELEASE_FRAMES = 60
MAX_WARM_START_FRAMES = 120
MAX_ABS_DDQ_RAD_S2 = 10_000.0

REQUEST_FIELDS = (
    "azimuth_deg",
    "elevation_deg",
    "speed_mps",
    "start_q_rad",
    "start_dq_rad_s",
    "agility",
    "timeout_ms",
    "release_frames",
    "warm_start_ddq_rad_s2",
)
REQUIRED_REQUEST_FIELDS = ("azimuth_deg", "elevation_deg", "speed_mps")
_DTYPES: dict[str, np.dtype[Any]] = {"<f4": np.dtype("<f4"), "<f8": np.dtype("<f8")}


class ErrorCode(StrEnum):
    """What an error reply is about."""

    #: Not UTF-8 JSON, not an object, a missing or unknown field, a wrong type.
    MALFORMED = "malformed"
    #: A JSON object with another (or no) ``schema`` name.
    WRONG_SCHEMA = "wrong_schema"
    #: A ``version`` this side does not speak.
    UNSUPPORTED_VERSION = "unsupported_version"
    #: A number that is not finite or outside its sanity bound, a wrong-length state.
    OUT_OF_RANGE = "out_of_range"
    #: A payload larger than the limit.
    TOO_LARGE = "too_large"
    #: The planner returned ``PlanStatus.INVALID``.
    PLANNER_INVALID = "planner_invalid"
    #: The planner returned ``PlanStatus.FAILED``.
    PLANNER_FAILED = "planner_failed"
    #: The planner returned ``PlanStatus.TIMEOUT``.
    PLANNER_TIMEOUT = "planner_timeout"
    #: The service's queue is full.
    BUSY = "busy"
    #: The service is stopping.
    SHUTTING_DOWN = "shutting_down"
    #: The service hit an unexpected exception (logged there).
    INTERNAL = "internal"

    @property
    def status(self) -> PlanStatus:
        """The plan status a client reports for this error."""
        return _CODE_STATUS.get(self, PlanStatus.INVALID)


_CODE_STATUS = {
    ErrorCode.PLANNER_INVALID: PlanStatus.INVALID,
    ErrorCode.PLANNER_FAILED: PlanStatus.FAILED,
    ErrorCode.PLANNER_TIMEOUT: PlanStatus.TIMEOUT,
    ErrorCode.BUSY: PlanStatus.FAILED,
    ErrorCode.SHUTTING_DOWN: PlanStatus.FAILED,
    ErrorCode.INTERNAL: PlanStatus.FAILED,
}
_STATUS_CODE = {
    PlanStatus.INVALID: ErrorCode.PLANNER_INVALID,
    PlanStatus.FAILED: ErrorCode.PLANNER_FAILED,
    PlanStatus.TIMEOUT: ErrorCode.PLANNER_TIMEOUT,
}


class WireError(RequestError):
    """A payload cannot be decoded or is out of range; ``code`` says which kind."""

    def __init__(self, code: ErrorCode, message: str):
        super().__init__(message)
        self.code = code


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
# helpers


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object whose keys are all different (a repeated key is ambiguous: JSON leaves it
    undefined which one counts, and ``json.loads`` silently takes the last)."""
    obj: dict[str, Any] = {}
    for key, value in pairs:
        if key in obj:
            raise ValueError(f"the key {key!r:.40} appears more than once in one object")
        obj[key] = value
    return obj


def _to_float(value: int | float, name: str, what: str) -> float:
    """A JSON number as a float; an integer too large for one is out of range, not a crash."""
    try:
        return float(value)
    except OverflowError:
        raise WireError(
            ErrorCode.OUT_OF_RANGE, f"{what}: {name} is an integer too large for a float"
        ) from None


def _as_float(value: Any, name: str, what: str) -> float:
    """``value`` as a finite float: a JSON number that is not a bool (``True`` is an ``int`` in
    Python)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WireError(
            ErrorCode.MALFORMED,
            f"{what}: {name} is {type(value).__name__} {value!r:.40}; expected a number",
        )
    number = _to_float(value, name, what)
    if not math.isfinite(number):
        raise WireError(ErrorCode.OUT_OF_RANGE, f"{what}: {name}={number} is not finite")
    return number


def _load_object(payload: bytes | bytearray | memoryview, limit: int, what: str) -> dict[str, Any]:
    data = bytes(payload)
    if len(data) > limit:
        raise WireError(
            ErrorCode.TOO_LARGE, f"{what} is {len(data)} bytes, more than the limit of {limit}"
        )
    if not data:
        raise WireError(ErrorCode.MALFORMED, f"{what} is empty; expected a JSON object")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WireError(
            ErrorCode.MALFORMED, f"{what} is not UTF-8 (byte {exc.start}): expected JSON"
        ) from exc
    try:
        value = json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise WireError(
            ErrorCode.MALFORMED, f"{what} is not valid JSON: {exc.msg} at char {exc.pos}"
        ) from exc
    except (ValueError, RecursionError) as exc:
        raise WireError(ErrorCode.MALFORMED, f"{what} is not valid JSON: {exc}") from exc
    if not isinstance(value, dict):
        raise WireError(
            ErrorCode.MALFORMED, f"{what} is a JSON {type(value).__name__}; expected an object"
        )
    return value


def _check_envelope(obj: Mapping[str, Any], schema: str, what: str) -> None:
    name = obj.get("schema")
    if name != schema:
        raise WireError(ErrorCode.WRONG_SCHEMA, f"{what}: schema is {name!r}; expected {schema!r}")
    version = obj.get("version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise WireError(
            ErrorCode.MALFORMED,
            f"{what}: version is {version!r}; expected the integer {SCHEMA_VERSION}",
        )
    if version != SCHEMA_VERSION:
        raise WireError(
            ErrorCode.UNSUPPORTED_VERSION,
            f"{what}: version {version} is not supported (this side speaks {SCHEMA_VERSION})",
        )


def _number(obj: Mapping[str, Any], name: str, what: str) -> float:
    return _as_float(obj.get(name), name, what)


def _bounded(value: float, name: str, low: float, high: float, unit: str, what: str) -> float:
    if not low <= value <= high:
        raise WireError(
            ErrorCode.OUT_OF_RANGE,
            f"{what}: {name}={value:g} {unit} is outside [{low:g}, {high:g}] {unit}",
        )
    return value


def _joint_vector(value: Any, name: str, bound: float, unit: str, what: str) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise WireError(
            ErrorCode.MALFORMED,
            f"{what}: {name} is {type(value).__name__}; expected a list of {JOINT_COUNT} numbers",
        )
    if len(value) != JOINT_COUNT:
        raise WireError(
            ErrorCode.OUT_OF_RANGE,
            f"{what}: {name} has {len(value)} values; expected {JOINT_COUNT} (one per joint)",
        )
    result = []
    for index, item in enumerate(value):
        number = _as_float(item, f"{name}[{index}]", what)
        if abs(number) > bound:
            raise WireError(
                ErrorCode.OUT_OF_RANGE,
                f"{what}: {name}[{index}]={number:g} {unit} exceeds the sanity bound "
                f"+-{bound:g} {unit}",
            )
        result.append(number)
    return tuple(result)


def _finite_or_none(value: float | None) -> float | None:
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def _dumps(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _encode_array(values: np.ndarray, dtype: str) -> dict[str, Any]:
    array = np.ascontiguousarray(values, dtype=_DTYPES[dtype])
    return {
        "dtype": dtype,
        "shape": list(array.shape),
        "data": base64.b64encode(array.tobytes()).decode("ascii"),
    }


def _decode_array(obj: Any, name: str, what: str, ndim: int) -> np.ndarray:
    if not isinstance(obj, dict):
        raise WireError(ErrorCode.MALFORMED, f"{what}: {name} is not an array object")
    dtype: np.dtype[Any] | None = _DTYPES.get(str(obj.get("dtype")))
    if dtype is None:
        raise WireError(
            ErrorCode.MALFORMED,
            f"{what}: {name}.dtype is {obj.get('dtype')!r}; expected one of {sorted(_DTYPES)}",
        )
    shape = obj.get("shape")
    if (
        not isinstance(shape, list)
        or len(shape) != ndim
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
    ):
        raise WireError(
            ErrorCode.MALFORMED, f"{what}: {name}.shape is {shape!r}; expected {ndim} sizes"
        )
    data = obj.get("data")
    if not isinstance(data, str):
        raise WireError(ErrorCode.MALFORMED, f"{what}: {name}.data is not a base64 string")
    try:
        raw = base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise WireError(ErrorCode.MALFORMED, f"{what}: {name}.data is not base64: {exc}") from exc
    expected = math.prod(shape) * dtype.itemsize  # Python ints: a huge shape cannot wrap
    if len(raw) != expected:
        raise WireError(
            ErrorCode.MALFORMED,
            f"{what}: {name} has {len(raw)} bytes; shape {shape} of {dtype.str} needs {expected}",
        )
    return np.frombuffer(raw, dtype=dtype).astype(float).reshape(shape)


def _float_list(obj: Mapping[str, Any], name: str, what: str) -> np.ndarray:
    value = obj.get(name)
    if not isinstance(value, list) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise WireError(ErrorCode.MALFORMED, f"{what}: {name} is not a list of numbers")
    try:
        return np.asarray(value, dtype=float)
    except OverflowError:
        raise WireError(
            ErrorCode.OUT_OF_RANGE, f"{what}: {name} holds an integer too large for a float"
        ) from None


def _string(obj: Mapping[str, Any], name: str, what: str, default: str | None = None) -> str:
    value = obj.get(name, default)
    if not isinstance(value, str):
        raise WireError(ErrorCode.MALFORMED, f"{what}: {name} is {value!r:.40}; expected a string")
    return value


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
        else _encode_array(np.asarray(request.warm_start_ddq_rad_s2, dtype=float), "<f4"),
    }


def _parse_request_fields(obj: Mapping[str, Any], what: str) -> PlanRequest:
    unknown = sorted(set(obj) - set(REQUEST_FIELDS) - {"schema", "version"})
    if unknown:
        raise WireError(
            ErrorCode.MALFORMED,
            f"{what}: unknown field(s) {', '.join(map(repr, unknown))}; "
            f"known: {', '.join(REQUEST_FIELDS)}",
        )
    missing = [name for name in REQUIRED_REQUEST_FIELDS if name not in obj]
    if missing:
        raise WireError(ErrorCode.MALFORMED, f"{what}: missing field(s) {', '.join(missing)}")
    azimuth = _bounded(
        _number(obj, "azimuth_deg", what),
        "azimuth_deg",
        -MAX_ABS_AZIMUTH_DEG,
        MAX_ABS_AZIMUTH_DEG,
        "deg",
        what,
    )
    elevation = _bounded(
        _number(obj, "elevation_deg", what),
        "elevation_deg",
        -MAX_ABS_ELEVATION_DEG,
        MAX_ABS_ELEVATION_DEG,
        "deg",
        what,
    )
    speed = _bounded(_number(obj, "speed_mps", what), "speed_mps", 0.0, MAX_SPEED_MPS, "m/s", what)
    start_q = obj.get("start_q_rad")
    start_dq = obj.get("start_dq_rad_s")
    agility = 0.5 if obj.get("agility") is None else _number(obj, "agility", what)
    _bounded(agility, "agility", 0.0, 1.0, "", what)
    timeout_ms = None if obj.get("timeout_ms") is None else _number(obj, "timeout_ms", what)
    if timeout_ms is not None and not 0.0 < timeout_ms <= MAX_TIMEOUT_MS:
        raise WireError(
            ErrorCode.OUT_OF_RANGE,
            f"{what}: timeout_ms={timeout_ms:g} ms is outside (0, {MAX_TIMEOUT_MS:g}] ms",
        )
    release_frames = obj.get("release_frames")
    if release_frames is not None:
        if not isinstance(release_frames, int) or isinstance(release_frames, bool):
            raise WireError(
                ErrorCode.MALFORMED,
                f"{what}: release_frames is {release_frames!r:.40}; expected an integer",
            )
        _bounded(release_frames, "release_frames", 1, MAX_RELEASE_FRAMES, "frames", what)
    warm = obj.get("warm_start_ddq_rad_s2")
    warm_rows = None
    if warm is not None:
        table = _decode_array(warm, "warm_start_ddq_rad_s2", what, 2)
        if not 1 <= table.shape[0] <= MAX_WARM_START_FRAMES or table.shape[1] != JOINT_COUNT:
            raise WireError(
                ErrorCode.OUT_OF_RANGE,
                f"{what}: warm_start_ddq_rad_s2 has shape {list(table.shape)}; expected "
                f"[1..{MAX_WARM_START_FRAMES}, {JOINT_COUNT}]",
            )
        if not np.all(np.isfinite(table)) or np.max(np.abs(table)) > MAX_ABS_DDQ_RAD_S2:
            raise WireError(
                ErrorCode.OUT_OF_RANGE,
                f"{what}: warm_start_ddq_rad_s2 must be finite and within "
                f"+-{MAX_ABS_DDQ_RAD_S2:g} rad/s^2",
            )
        warm_rows = tuple(tuple(float(x) for x in row) for row in table)
    return PlanRequest(
        azimuth_deg=azimuth,
        elevation_deg=elevation,
        speed_mps=speed,
        start_q_rad=None
        if start_q is None
        else _joint_vector(start_q, "start_q_rad", MAX_ABS_Q_RAD, "rad", what),
        start_dq_rad_s=None
        if start_dq is None
        else _joint_vector(start_dq, "start_dq_rad_s", MAX_ABS_DQ_RAD_S, "rad/s", what),
        agility=agility,
        timeout_ms=timeout_ms,
        release_frames=release_frames,
        warm_start_ddq_rad_s2=warm_rows,
    )


def encode_request(request: PlanRequest) -> bytes:
    """A plan request as a ``throwopt.plan_request`` v1 payload.

    The request is checked against the same sanity bounds as on the service side, so a bad
    request fails here (:class:`WireError`) without a round trip.
    """
    try:
        fields = _request_fields(request)
    except (TypeError, ValueError) as exc:  # e.g. a ragged warm-start table
        raise WireError(ErrorCode.MALFORMED, f"plan request: {exc}") from None
    for name in ("azimuth_deg", "elevation_deg", "speed_mps", "agility", "timeout_ms"):
        value = fields[name]
        if value is not None and not math.isfinite(value):
            raise WireError(ErrorCode.OUT_OF_RANGE, f"plan request: {name}={value} is not finite")
    for name in ("start_q_rad", "start_dq_rad_s"):
        vector = fields[name]
        if vector is not None and not all(math.isfinite(v) for v in vector):
            raise WireError(ErrorCode.OUT_OF_RANGE, f"plan request: {name} is not finite")
    payload = {"schema": REQUEST_SCHEMA, "version": SCHEMA_VERSION, **fields}
    _parse_request_fields(payload, "plan request")  # the service's checks, on this side
    return _dumps(payload)


def decode_request(payload: bytes | bytearray | memoryview) -> PlanRequest:
    """A ``throwopt.plan_request`` payload as a :class:`PlanRequest`; raises :class:`WireError`."""
    obj = _load_object(payload, MAX_REQUEST_BYTES, "plan request")
    _check_envelope(obj, REQUEST_SCHEMA, "plan request")
    return _parse_request_fields(obj, "plan request")


# --------------------------------------------------------------------------------------------
# plan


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


def encode_plan(plan: Plan, *, server: str = "", samples_dtype: str = "<f4") -> bytes:
    """A plan as a ``throwopt.plan`` v1 payload.

    Args:
        plan: The planner's result (any status; the service only sends the reply statuses).
        server: Who answered, for logs and scale-out tests.
        samples_dtype: ``"<f4"`` (default) or ``"<f8"`` for the 1 ms samples; frames are always
            ``"<f8"``.
    """
    if samples_dtype not in _DTYPES:
        raise ValueError(f"samples_dtype={samples_dtype!r}; expected one of {sorted(_DTYPES)}")
    release = plan.release
    frames = plan.frames
    body: dict[str, Any] = {
        "schema": PLAN_SCHEMA,
        "version": SCHEMA_VERSION,
        "server": server,
        "status": plan.status.value,
        "message": plan.message,
        "solve_time_ms": _finite_or_none(plan.solve_time_ms),
        "solver": plan.solver,
        "iterations": int(plan.iterations),
        "request": None if plan.request is None else _request_fields(plan.request),
        "joint_names": list(plan.joint_names),
        "urdf": plan.urdf,
        "ball_frame": plan.ball_frame,
        "max_speed_mps": _finite_or_none(plan.max_speed_mps),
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
            "t_s": _encode_array(frames.t_s, "<f8"),
            "q_rad": _encode_array(frames.q_rad, "<f8"),
            "dq_rad_s": _encode_array(frames.dq_rad_s, "<f8"),
            "tau_ff_nm": _encode_array(frames.tau_ff_nm, "<f8"),
        },
        "samples": {
            name: _encode_array(getattr(plan, name), samples_dtype)
            for name in ("t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm")
        },
    }
    return _dumps(body)


def decode_plan(payload: bytes | bytearray | memoryview) -> Plan:
    """A ``throwopt.plan`` payload as a :class:`Plan`; raises :class:`WireError`."""
    return decode_plan_reply(payload)[0]


def decode_plan_reply(payload: bytes | bytearray | memoryview) -> tuple[Plan, str]:
    """A ``throwopt.plan`` payload as a :class:`Plan` and who sent it (its ``server``, ''
    if absent or not a string), parsed once; raises :class:`WireError`."""
    what = "plan reply"
    obj = _load_object(payload, MAX_PLAN_BYTES, what)
    server = obj.get("server", "")
    return _plan_from_object(obj, what), server if isinstance(server, str) else ""


def _plan_from_object(obj: Mapping[str, Any], what: str) -> Plan:
    _check_envelope(obj, PLAN_SCHEMA, what)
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
        request = _parse_request_fields(request_obj, f"{what} request")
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
            t_s=_number(release_obj, "t_s", f"{what} release"),
            q_rad=_float_list(release_obj, "q_rad", f"{what} release"),
            dq_rad_s=_float_list(release_obj, "dq_rad_s", f"{what} release"),
            ball_position_m=_float_list(release_obj, "ball_position_m", f"{what} release"),
            ball_velocity_mps=_float_list(release_obj, "ball_velocity_mps", f"{what} release"),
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
        t_frames = _decode_array(frames_obj.get("t_s"), "t_s", fw, 1)
        arrays = {
            name: _decode_array(frames_obj.get(name), name, fw, 2)
            for name in ("q_rad", "dq_rad_s", "tau_ff_nm")
        }
        for name, array in arrays.items():
            if array.shape[0] != t_frames.size:
                raise WireError(
                    ErrorCode.MALFORMED,
                    f"{fw}: {name} has {array.shape[0]} rows; t_s has {t_frames.size}",
                )
        frames = Frames(
            period_s=_number(frames_obj, "period_s", fw),
            t_s=t_frames,
            release_index=release_index,
            kp_nm_rad=_float_list(frames_obj, "kp_nm_rad", fw),
            kd_nm_s_rad=_float_list(frames_obj, "kd_nm_s_rad", fw),
            **arrays,
        )
    samples_obj = obj.get("samples")
    if not isinstance(samples_obj, dict):
        raise WireError(ErrorCode.MALFORMED, f"{what}: samples is not an object")
    sw = f"{what} samples"
    t_samples = _decode_array(samples_obj.get("t_s"), "t_s", sw, 1)
    samples = {
        name: _decode_array(samples_obj.get(name), name, sw, 2)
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
        message=_string(obj, "message", what, ""),
        solve_time_ms=float(solve_time)
        if isinstance(solve_time, (int, float)) and not isinstance(solve_time, bool)
        else float("nan"),
        request=request,
        joint_names=tuple(names),
        urdf=_string(obj, "urdf", what, ""),
        ball_frame=_string(obj, "ball_frame", what, ""),
        t_s=t_samples,
        release=release,
        frames=frames,
        max_speed_mps=float(max_speed)
        if isinstance(max_speed, (int, float)) and not isinstance(max_speed, bool)
        else None,
        solver=_string(obj, "solver", what, ""),
        iterations=iterations,
        **samples,
    )


def plan_server(payload: bytes | bytearray | memoryview) -> str:
    """The ``server`` field of a plan or error payload ('' if absent or unreadable)."""
    try:
        obj = json.loads(bytes(payload))
    except (ValueError, RecursionError):
        return ""
    value = obj.get("server", "") if isinstance(obj, dict) else ""
    return value if isinstance(value, str) else ""


# --------------------------------------------------------------------------------------------
# error reply


def encode_error(error: ErrorReply) -> bytes:
    """An error reply as a ``throwopt.error`` v1 payload."""
    status = error.status if error.status is not None else error.code.status
    return _dumps(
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
        obj = _load_object(payload, MAX_MESSAGE_BYTES, "error reply")
        _check_envelope(obj, ERROR_SCHEMA, "error reply")
        code = ErrorCode(str(obj.get("code")))
        status = PlanStatus(obj.get("status", code.status.value))
        message = _string(obj, "message", "error reply", "")
        server = _string(obj, "server", "error reply", "")
    except (WireError, ValueError) as exc:
        text = bytes(payload)[:200].decode("utf-8", errors="replace")
        return ErrorReply(
            code=ErrorCode.MALFORMED,
            message=f"unreadable error reply ({exc}): {text!r}",
            status=PlanStatus.FAILED,
        )
    return ErrorReply(code=code, message=message, status=status, server=server)


# --------------------------------------------------------------------------------------------
# mocap frames


def _vector_or_nan(values: Sequence[float]) -> list[float | None]:
    return [float(v) if math.isfinite(float(v)) else None for v in values]


def encode_arm_frame(frame: Any, *, operator: str = "") -> bytes:
    """An :class:`~throwopt.operator.recording.ArmFrame` as a ``throwopt.arm_frame`` v1 payload::

    {"schema": "throwopt.arm_frame", "version": 1, "operator": str, "t_s": float,
     "shoulder_m": [3], "elbow_m": [3], "hand_m": [3],
     "ua_quat_wxyz": [4], "fa_quat_wxyz": [4]}       (an occluded value is null)
    """
    return _dumps(
        {
            "schema": ARM_FRAME_SCHEMA,
            "version": SCHEMA_VERSION,
            "operator": operator,
            "t_s": float(frame.t_s),
            "shoulder_m": _vector_or_nan(frame.shoulder_m),
            "elbow_m": _vector_or_nan(frame.elbow_m),
            "hand_m": _vector_or_nan(frame.hand_m),
            "ua_quat_wxyz": _vector_or_nan(frame.ua_quat_wxyz),
            "fa_quat_wxyz": _vector_or_nan(frame.fa_quat_wxyz),
        }
    )


def _nullable_vector(obj: Mapping[str, Any], name: str, size: int, what: str) -> tuple[float, ...]:
    value = obj.get(name)
    if not isinstance(value, list) or len(value) != size:
        raise WireError(ErrorCode.MALFORMED, f"{what}: {name} is not a list of {size} numbers")
    result = []
    for index, item in enumerate(value):
        if item is None:
            result.append(math.nan)
        elif isinstance(item, (int, float)) and not isinstance(item, bool):
            result.append(_to_float(item, f"{name}[{index}]", what))
        else:
            raise WireError(ErrorCode.MALFORMED, f"{what}: {name}[{index}] is not a number")
    return tuple(result)


def decode_arm_frame(payload: bytes | bytearray | memoryview) -> tuple[str, Any]:
    """A ``throwopt.arm_frame`` payload as ``(operator, ArmFrame)``; raises :class:`WireError`."""
    from throwopt.operator.recording import ArmFrame

    what = "arm frame"
    obj = _load_object(payload, MAX_MESSAGE_BYTES, what)
    _check_envelope(obj, ARM_FRAME_SCHEMA, what)
    frame = ArmFrame(
        t_s=_number(obj, "t_s", what),
        shoulder_m=_nullable_vector(obj, "shoulder_m", 3, what),  # type: ignore[arg-type]
        elbow_m=_nullable_vector(obj, "elbow_m", 3, what),  # type: ignore[arg-type]
        hand_m=_nullable_vector(obj, "hand_m", 3, what),  # type: ignore[arg-type]
        ua_quat_wxyz=_nullable_vector(obj, "ua_quat_wxyz", 4, what),  # type: ignore[arg-type]
        fa_quat_wxyz=_nullable_vector(obj, "fa_quat_wxyz", 4, what),  # type: ignore[arg-type]
    )
    return _string(obj, "operator", what, ""), frame


# --------------------------------------------------------------------------------------------
# telemetry


@dataclass(frozen=True, slots=True)
class Telemetry:
    """One teleop tick as published on ``throwopt/v1/telemetry/<client>``.

    Attributes:
        client: The publishing client's name.
        t_s: Client time of the tick [s] (its monotonic clock).
        alpha: Blend weight of the automatic command, 0 = manual.
        q_cmd_rad: The joint command sent to the motors [rad], URDF order.
        mode: The client's mode (e.g. ``manual``, ``assist``, ``safe``).
        events: What happened this tick (``throw_start``, ``plan_ok``, ``plan_timeout``...).
    """

    client: str
    t_s: float
    alpha: float
    q_cmd_rad: tuple[float, ...]
    mode: str
    events: tuple[str, ...] = field(default_factory=tuple)


def encode_telemetry(sample: Telemetry) -> bytes:
    """A tick as ``{"schema": "throwopt.telemetry", "version": 1, "client", "t_s", "alpha",
    "q_cmd_rad": [4], "mode", "events": [str]}`` (non-finite numbers as null)."""
    return _dumps(
        {
            "schema": TELEMETRY_SCHEMA,
            "version": SCHEMA_VERSION,
            "client": sample.client,
            "t_s": _finite_or_none(sample.t_s),
            "alpha": _finite_or_none(sample.alpha),
            "q_cmd_rad": _vector_or_nan(sample.q_cmd_rad),
            "mode": sample.mode,
            "events": list(sample.events),
        }
    )


def decode_telemetry(payload: bytes | bytearray | memoryview) -> Telemetry:
    """A ``throwopt.telemetry`` payload as :class:`Telemetry`; raises :class:`WireError`."""
    what = "telemetry"
    obj = _load_object(payload, MAX_MESSAGE_BYTES, what)
    _check_envelope(obj, TELEMETRY_SCHEMA, what)
    q = obj.get("q_cmd_rad")
    events = obj.get("events")
    if not isinstance(q, list) or not isinstance(events, list):
        raise WireError(ErrorCode.MALFORMED, f"{what}: q_cmd_rad and events must be lists")
    return Telemetry(
        client=_string(obj, "client", what, ""),
        t_s=math.nan if obj.get("t_s") is None else _number(obj, "t_s", what),
        alpha=math.nan if obj.get("alpha") is None else _number(obj, "alpha", what),
        q_cmd_rad=_nullable_vector(obj, "q_cmd_rad", len(q), what),
        mode=_string(obj, "mode", what, ""),
        events=tuple(str(e) for e in events),
    )


def encode_status(client: str, state: str, **details: Any) -> bytes:
    """A program's status as ``{"schema": "throwopt.status", "version": 1, "client", "state",
    ...details}`` (published on ``throwopt/v1/status/<client>``)."""
    return _dumps(
        {
            "schema": STATUS_SCHEMA,
            "version": SCHEMA_VERSION,
            "client": client,
            "state": state,
            **details,
        }
    )


def decode_status(payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """A ``throwopt.status`` payload as a dict; raises :class:`WireError`."""
    obj = _load_object(payload, MAX_MESSAGE_BYTES, "status")
    _check_envelope(obj, STATUS_SCHEMA, "status")
    return obj
