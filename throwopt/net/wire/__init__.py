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
(see :func:`~throwopt.net.wire.plan.encode_plan` and ``tests/test_wire.py`` for the measured
sizes).

Schemas (version 1)
-------------------
``throwopt.plan_request`` (query payload on ``throwopt/v1/plan``, at most
:data:`~throwopt.net.wire.plan.MAX_REQUEST_BYTES`; the fields, their types and bounds are the
planner's request schema, :mod:`throwopt.planner.request`)::

    {"schema": "throwopt.plan_request", "version": 1,
     "azimuth_deg": float, "elevation_deg": float, "speed_mps": float,
     "start_q_rad": [4 floats] | null, "start_dq_rad_s": [4 floats] | null,
     "agility": float (0..1, default 0.5), "timeout_ms": float | null,
     "release_frames": int | null, "warm_start_ddq_rad_s2": ARRAY (frames, 4) | null}

The last two are optional (absent = null) and make a *re-plan*: a plan that continues a running
one from its state at a later frame (:meth:`~throwopt.planner.result.Plan.continuation`), with
the release at the same instant (``release_frames``, 1..60) and the running plan's own
accelerations as the solver's start (sent as float32: a starting guess, not a setpoint). A
request without them is planned from its start with the planner's own horizon and tables.

``throwopt.plan`` (a reply; statuses ``ok``, ``ok_fallback``, ``infeasible``)::

    {"schema": "throwopt.plan", "version": 1, "server": str,
     "status": str, "message": str, "solve_time_ms": float, "solver": str, "iterations": int,
     "request": {the request fields} | null, "joint_names": [str], "urdf": str,
     "ball_frame": str, "max_speed_mps": float | null,
     "release": {"t_s", "q_rad", "dq_rad_s", "ball_position_m", "ball_velocity_mps"} | null,
     "frames": {"period_s", "release_index", "kp_nm_rad", "kd_nm_s_rad",
                "t_s": ARRAY, "q_rad": ARRAY, "dq_rad_s": ARRAY, "tau_ff_nm": ARRAY} | null,
     "samples": {"t_s", "q_rad", "dq_rad_s", "ddq_rad_s2", "tau_nm": ARRAY each}}

A querier that asks with the selector parameter ``throwopt/v1/plan?plan_version=2`` (as
:class:`~throwopt.net.planclient.ZenohPlanner` does) gets ``throwopt.plan`` **version 2**: the
same object, its arrays not in base64 but raw after it (:mod:`~throwopt.net.wire.binary`;
Zenoh encoding ``application/octet-stream``), 3x faster to encode, 2x to decode, a quarter
smaller. A query without the parameter gets version 1. Every plan reply carries a
``throwopt.stages`` attachment, the service's stamps of the query
(:mod:`~throwopt.net.wire.stages`).

``throwopt.error`` (an error reply, ``Query.reply_err``)::

    {"schema": "throwopt.error", "version": 1, "server": str,
     "code": ErrorCode value, "status": PlanStatus value, "message": str}

``throwopt.arm_frame`` (``throwopt/v1/mocap/<operator>``; an occluded marker is ``null``),
``throwopt.telemetry`` (``throwopt/v1/telemetry/<client>``) and ``throwopt.status``
(``throwopt/v1/status/<client>``) are documented at their encoders.

Modules: :mod:`~throwopt.net.wire.payload` (what every payload shares: the JSON object, its
schema and version, numbers, arrays, :class:`ErrorCode` and :class:`WireError`),
:mod:`~throwopt.net.wire.plan` (plan request, plan, error reply), :mod:`~throwopt.net.wire.mocap`
(arm frames) and :mod:`~throwopt.net.wire.telemetry` (telemetry, status).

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

from throwopt.net.wire.mocap import (
    decode_arm_frame,
    encode_arm_frame,
)
from throwopt.net.wire.payload import (
    SCHEMA_VERSION,
    ErrorCode,
    WireError,
)
from throwopt.net.wire.plan import (
    MAX_REQUEST_BYTES,
    ErrorReply,
    decode_error,
    decode_plan,
    decode_plan_reply,
    decode_request,
    encode_error,
    encode_plan,
    encode_request,
    error_for_status,
    is_reply_status,
    plan_server,
)
from throwopt.net.wire.telemetry import (
    Telemetry,
    decode_status,
    decode_telemetry,
    encode_status,
    encode_telemetry,
)

__all__ = [
    "MAX_REQUEST_BYTES",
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
    "decode_status",
    "decode_telemetry",
    "encode_arm_frame",
    "encode_error",
    "encode_plan",
    "encode_request",
    "encode_status",
    "encode_telemetry",
    "error_for_status",
    "is_reply_status",
    "plan_server",
]
