"""The teleop client's messages: a tick's telemetry (``throwopt/v1/telemetry/<client>``) and a
program's status (``throwopt/v1/status/<client>``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from throwopt.net.wire.payload import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    ErrorCode,
    WireError,
    check_envelope,
    dumps,
    finite_or_none,
    load_object,
    nullable_vector,
    number,
    string,
    vector_or_nan,
)

__all__ = [
    "STATUS_SCHEMA",
    "TELEMETRY_SCHEMA",
    "Telemetry",
    "decode_status",
    "decode_telemetry",
    "encode_status",
    "encode_telemetry",
]

TELEMETRY_SCHEMA = "throwopt.telemetry"
STATUS_SCHEMA = "throwopt.status"


@dataclass(frozen=True, slots=True)
class Telemetry:
    """One teleop tick as published on ``throwopt/v1/telemetry/<client>``.

    Attributes:
        client: The publishing client's name.
        t_s: Client time of the tick [s] (its monotonic clock).
        alpha: Blend weight of the automatic command, 0 = manual.
        q_cmd_rad: The joint command sent to the motors [rad], URDF order.
        mode: The client's mode (e.g. ``manual``, ``assist``, ``safe``).
        events: What happened this tick (``throw_started``, ``plan_accepted``...).
        values: Each event's numbers, in the order of ``events`` (an empty dict for an event
            without any): names to a number, a string or null (``docs/services.md`` lists them).
    """

    client: str
    t_s: float
    alpha: float
    q_cmd_rad: tuple[float, ...]
    mode: str
    events: tuple[str, ...] = field(default_factory=tuple)
    values: tuple[dict[str, Any], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not self.values:
            object.__setattr__(self, "values", tuple({} for _ in self.events))
        elif len(self.values) != len(self.events):
            raise ValueError(f"{len(self.values)} values for {len(self.events)} events")


def _value(value: Any) -> Any:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int | float):
        return finite_or_none(float(value))
    return str(value)


def encode_telemetry(sample: Telemetry) -> bytes:
    """A tick as ``{"schema": "throwopt.telemetry", "version": 1, "client", "t_s", "alpha",
    "q_cmd_rad": [4], "mode", "events": [str], "values": [{str: number | str | null}]}``
    (non-finite numbers as null; ``values`` one object per event)."""
    return dumps(
        {
            "schema": TELEMETRY_SCHEMA,
            "version": SCHEMA_VERSION,
            "client": sample.client,
            "t_s": finite_or_none(sample.t_s),
            "alpha": finite_or_none(sample.alpha),
            "q_cmd_rad": vector_or_nan(sample.q_cmd_rad),
            "mode": sample.mode,
            "events": list(sample.events),
            "values": [{str(k): _value(v) for k, v in vals.items()} for vals in sample.values],
        }
    )


def decode_telemetry(payload: bytes | bytearray | memoryview) -> Telemetry:
    """A ``throwopt.telemetry`` payload as :class:`Telemetry`; raises :class:`WireError`."""
    what = "telemetry"
    obj = load_object(payload, MAX_MESSAGE_BYTES, what)
    check_envelope(obj, TELEMETRY_SCHEMA, what)
    q = obj.get("q_cmd_rad")
    events = obj.get("events")
    if not isinstance(q, list) or not isinstance(events, list):
        raise WireError(ErrorCode.MALFORMED, f"{what}: q_cmd_rad and events must be lists")
    values = obj.get("values", [{} for _ in events])  # a sender without values: none
    if (
        not isinstance(values, list)
        or len(values) != len(events)
        or not all(isinstance(v, dict) for v in values)
    ):
        raise WireError(ErrorCode.MALFORMED, f"{what}: values must be one object per event")
    for vals in values:
        for key, value in vals.items():
            if not (value is None or isinstance(value, str | int | float)) or (
                isinstance(value, float) and not math.isfinite(value)
            ):
                raise WireError(ErrorCode.MALFORMED, f"{what}: value {key!r} is {value!r}")
    return Telemetry(
        client=string(obj, "client", what, ""),
        t_s=math.nan if obj.get("t_s") is None else number(obj, "t_s", what),
        alpha=math.nan if obj.get("alpha") is None else number(obj, "alpha", what),
        q_cmd_rad=nullable_vector(obj, "q_cmd_rad", len(q), what),
        mode=string(obj, "mode", what, ""),
        events=tuple(str(e) for e in events),
        values=tuple(dict(v) for v in values),
    )


def encode_status(client: str, state: str, **details: Any) -> bytes:
    """A program's status as ``{"schema": "throwopt.status", "version": 1, "client", "state",
    ...details}`` (published on ``throwopt/v1/status/<client>``)."""
    return dumps(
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
    obj = load_object(payload, MAX_MESSAGE_BYTES, "status")
    check_envelope(obj, STATUS_SCHEMA, "status")
    return obj
