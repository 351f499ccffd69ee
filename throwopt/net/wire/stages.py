"""When the planner service did each step of one query: the ``throwopt.stages`` attachment.

A plan reply carries, beside its payload, a Zenoh attachment with the service's stamps of that
query, so that a querier can tell where its round trip went::

    {"schema": "throwopt.stages", "version": 1,
     "received_s": float, "queued_s": float, "solve_start_s": float, "solve_end_s": float,
     "encoded_s": float, "intake_cpu_ms": float, "solve_cpu_ms": float, "encode_cpu_ms": float}

The ``*_s`` stamps are ``CLOCK_MONOTONIC`` (:func:`time.monotonic`) [s], one clock for every
process on a host, so a querier on the same host can subtract its own stamps from them. On
another host only their differences mean anything. The ``*_cpu_ms`` figures are the thread CPU
time (:func:`time.thread_time`) of each step [ms], which a stalled machine does not inflate.
The attachment is optional: a reply without one is read as a reply, without its stages.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from throwopt.net.wire.payload import (
    SCHEMA_VERSION,
    ErrorCode,
    WireError,
    check_envelope,
    dumps,
    load_object,
    number,
)

__all__ = ["MAX_STAGES_BYTES", "STAGES_SCHEMA", "ServiceStages", "decode_stages", "encode_stages"]

STAGES_SCHEMA = "throwopt.stages"
#: Largest stages attachment accepted [bytes] (one is ~300 bytes).
MAX_STAGES_BYTES = 1024


@dataclass(frozen=True, slots=True)
class ServiceStages:
    """One query's steps in the planner service.

    Attributes:
        received_s: The query reached the service's callback (``CLOCK_MONOTONIC``) [s].
        queued_s: Its request was decoded and waiting for a worker [s].
        solve_start_s: A worker started solving it [s].
        solve_end_s: The solve ended [s].
        encoded_s: The plan's payload was encoded, just before ``query.reply`` [s].
        intake_cpu_ms: Thread CPU time of decoding and queueing the request [ms].
        solve_cpu_ms: Thread CPU time of the solve [ms].
        encode_cpu_ms: Thread CPU time of encoding the plan [ms].
    """

    received_s: float
    queued_s: float
    solve_start_s: float
    solve_end_s: float
    encoded_s: float
    intake_cpu_ms: float
    solve_cpu_ms: float
    encode_cpu_ms: float

    def __post_init__(self) -> None:
        for name in _NAMES:
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}={getattr(self, name)} is not finite")


_NAMES = tuple(f.name for f in fields(ServiceStages))
_STAMPS = ("received_s", "queued_s", "solve_start_s", "solve_end_s", "encoded_s")


def encode_stages(stages: ServiceStages) -> bytes:
    """The stages as a ``throwopt.stages`` v1 attachment."""
    return dumps({"schema": STAGES_SCHEMA, "version": SCHEMA_VERSION, **asdict(stages)})


def decode_stages(payload: bytes | bytearray | memoryview) -> ServiceStages:
    """A ``throwopt.stages`` attachment; raises :class:`~throwopt.net.wire.WireError` for one
    that is not JSON, names another schema or version, misses a field, has an unknown one, a
    number that is not finite or a stamp before the one it follows."""
    what = "stages attachment"
    obj = load_object(payload, MAX_STAGES_BYTES, what)
    check_envelope(obj, STAGES_SCHEMA, what)
    unknown = sorted(set(obj) - {"schema", "version", *_NAMES})
    if unknown:
        raise WireError(ErrorCode.MALFORMED, f"{what}: unknown field {unknown[0]!r:.40}")
    values = {name: number(obj, name, what) for name in _NAMES}
    for before, after in zip(_STAMPS, _STAMPS[1:], strict=False):
        if values[after] < values[before]:
            raise WireError(
                ErrorCode.OUT_OF_RANGE,
                f"{what}: {after}={values[after]} is before {before}={values[before]}",
            )
    return ServiceStages(**values)
