"""What every payload shares: one UTF-8 JSON object with a ``schema`` name and a ``version``,
its numbers and arrays, and the typed error of a payload that cannot be read.

An array travels as ``{"dtype": "<f4" | "<f8", "shape": [...], "data": base64}`` of raw
little-endian IEEE floats.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from collections.abc import Mapping, Sequence
from enum import StrEnum
from typing import Any

import numpy as np

from throwopt.errors import RequestError
from throwopt.planner.result import PlanStatus

__all__ = [
    "DTYPES",
    "MAX_MESSAGE_BYTES",
    "SCHEMA_VERSION",
    "ErrorCode",
    "WireError",
    "check_envelope",
    "decode_array",
    "dumps",
    "encode_array",
    "finite_or_none",
    "float_list",
    "load_object",
    "nullable_vector",
    "number",
    "string",
    "vector_or_nan",
]

#: The schema version of every payload (the plan reply also has a binary version 2:
#: :mod:`throwopt.net.wire.plan`).
SCHEMA_VERSION = 1
#: Largest mocap, telemetry, status or error message accepted [bytes].
MAX_MESSAGE_BYTES = 16384

_DTYPES: dict[str, np.dtype[Any]] = {"<f4": np.dtype("<f4"), "<f8": np.dtype("<f8")}
#: The dtypes an array may travel as.
DTYPES = tuple(sorted(_DTYPES))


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


class WireError(RequestError):
    """A payload cannot be decoded or is out of range; ``code`` says which kind."""

    def __init__(self, code: ErrorCode, message: str):
        super().__init__(message)
        self.code = code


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


def number(obj: Mapping[str, Any], name: str, what: str) -> float:
    """The field ``name`` of ``obj`` as a finite float: a JSON number that is not a bool
    (``True`` is an ``int`` in Python)."""
    value = obj.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WireError(
            ErrorCode.MALFORMED,
            f"{what}: {name} is {type(value).__name__} {value!r:.40}; expected a number",
        )
    result = _to_float(value, name, what)
    if not math.isfinite(result):
        raise WireError(ErrorCode.OUT_OF_RANGE, f"{what}: {name}={result} is not finite")
    return result


def load_object(payload: bytes | bytearray | memoryview, limit: int, what: str) -> dict[str, Any]:
    """A payload of at most ``limit`` bytes as its JSON object (keys all different)."""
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


def check_envelope(
    obj: Mapping[str, Any],
    schema: str,
    what: str,
    versions: tuple[int, ...] = (SCHEMA_VERSION,),
    note: str = "",
) -> int:
    """``obj``'s version; raises unless ``obj`` names ``schema`` and one of ``versions`` (the
    ones this side reads in this form; ``note`` says where the others are)."""
    name = obj.get("schema")
    if name != schema:
        raise WireError(ErrorCode.WRONG_SCHEMA, f"{what}: schema is {name!r}; expected {schema!r}")
    version = obj.get("version")
    spoken = " or ".join(str(v) for v in versions)
    if isinstance(version, bool) or not isinstance(version, int):
        raise WireError(
            ErrorCode.MALFORMED,
            f"{what}: version is {version!r:.20}; expected the integer {spoken}",
        )
    if version not in versions:
        raise WireError(
            ErrorCode.UNSUPPORTED_VERSION,
            f"{what}: version {version} is not supported (this side reads {spoken}{note})",
        )
    return version


def finite_or_none(value: float | None) -> float | None:
    """A float for JSON: ``None`` for ``None`` and for a non-finite number."""
    if value is None:
        return None
    result = float(value)
    return result if math.isfinite(result) else None


def vector_or_nan(values: Sequence[float]) -> list[float | None]:
    """A vector for JSON, a non-finite entry (an occluded marker) as ``None``."""
    return [float(v) if math.isfinite(float(v)) else None for v in values]


def nullable_vector(obj: Mapping[str, Any], name: str, size: int, what: str) -> tuple[float, ...]:
    """The field ``name``: a list of ``size`` numbers, ``None`` entries read as NaN."""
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


def dumps(obj: Mapping[str, Any]) -> bytes:
    """A payload as compact UTF-8 JSON (a NaN is an error: send ``None``)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


def encode_array(values: np.ndarray, dtype: str) -> dict[str, Any]:
    """An array as its JSON object, its data as ``dtype`` (one of :data:`DTYPES`)."""
    array = np.ascontiguousarray(values, dtype=_DTYPES[dtype])
    return {
        "dtype": dtype,
        "shape": list(array.shape),
        "data": base64.b64encode(array.tobytes()).decode("ascii"),
    }


def decode_array(obj: Any, name: str, what: str, ndim: int) -> np.ndarray:
    """An array's JSON object (of ``ndim`` dimensions) as a float64 array."""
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


def float_list(obj: Mapping[str, Any], name: str, what: str) -> np.ndarray:
    """The field ``name``: a list of numbers, as a float array."""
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


def string(obj: Mapping[str, Any], name: str, what: str, default: str | None = None) -> str:
    """The field ``name`` as a string (``default`` when absent)."""
    value = obj.get(name, default)
    if not isinstance(value, str):
        raise WireError(ErrorCode.MALFORMED, f"{what}: {name} is {value!r:.40}; expected a string")
    return value
