"""The mocap message: one ArmFrame as published on ``throwopt/v1/mocap/<operator>``."""

from __future__ import annotations

from typing import Any

from throwopt.net.wire.payload import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    check_envelope,
    dumps,
    load_object,
    nullable_vector,
    number,
    string,
    vector_or_nan,
)

__all__ = ["ARM_FRAME_SCHEMA", "decode_arm_frame", "encode_arm_frame"]

ARM_FRAME_SCHEMA = "throwopt.arm_frame"


def encode_arm_frame(frame: Any, *, operator: str = "") -> bytes:
    """An :class:`~throwopt.operator.recording.ArmFrame` as a ``throwopt.arm_frame`` v1 payload::

    {"schema": "throwopt.arm_frame", "version": 1, "operator": str, "t_s": float,
     "shoulder_m": [3], "elbow_m": [3], "hand_m": [3],
     "ua_quat_wxyz": [4], "fa_quat_wxyz": [4]}       (an occluded value is null)
    """
    return dumps(
        {
            "schema": ARM_FRAME_SCHEMA,
            "version": SCHEMA_VERSION,
            "operator": operator,
            "t_s": float(frame.t_s),
            "shoulder_m": vector_or_nan(frame.shoulder_m),
            "elbow_m": vector_or_nan(frame.elbow_m),
            "hand_m": vector_or_nan(frame.hand_m),
            "ua_quat_wxyz": vector_or_nan(frame.ua_quat_wxyz),
            "fa_quat_wxyz": vector_or_nan(frame.fa_quat_wxyz),
        }
    )


def decode_arm_frame(payload: bytes | bytearray | memoryview) -> tuple[str, Any]:
    """A ``throwopt.arm_frame`` payload as ``(operator, ArmFrame)``; raises :class:`WireError`."""
    from throwopt.operator.recording import ArmFrame

    what = "arm frame"
    obj = load_object(payload, MAX_MESSAGE_BYTES, what)
    check_envelope(obj, ARM_FRAME_SCHEMA, what)
    frame = ArmFrame(
        t_s=number(obj, "t_s", what),
        shoulder_m=nullable_vector(obj, "shoulder_m", 3, what),  # type: ignore[arg-type]
        elbow_m=nullable_vector(obj, "elbow_m", 3, what),  # type: ignore[arg-type]
        hand_m=nullable_vector(obj, "hand_m", 3, what),  # type: ignore[arg-type]
        ua_quat_wxyz=nullable_vector(obj, "ua_quat_wxyz", 4, what),  # type: ignore[arg-type]
        fa_quat_wxyz=nullable_vector(obj, "fa_quat_wxyz", 4, what),  # type: ignore[arg-type]
    )
    return string(obj, "operator", what, ""), frame
