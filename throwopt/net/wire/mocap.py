"""The mocap message: one ArmFrame as published on ``throwopt/v1/mocap/<operator>``.

Version 2 stamps every frame with where it comes from (:class:`MocapOrigin`): the publisher's
``source`` id (stable across its restarts: ``throwopt bridge`` uses ``<host>/<operator>``), the
``session`` id of this run of it (new at every start) and the frame's sequence number ``seq``
in that session (0, 1, 2, ... in publishing order). The teleop client locks
onto one source and session (:mod:`throwopt.teleop.sourcelock`).

Version 1 frames carry none of these: :func:`decode_arm_message` reads them with
``origin=None``, and the Zenoh mocap source of the teleop client refuses them (a publisher it
cannot tell from another is not one it can lock onto).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from throwopt.net.wire.payload import (
    MAX_MESSAGE_BYTES,
    ErrorCode,
    WireError,
    check_envelope,
    dumps,
    load_object,
    nullable_vector,
    number,
    string,
    vector_or_nan,
)

__all__ = [
    "ARM_FRAME_SCHEMA",
    "ARM_FRAME_VERSION",
    "ArmMessage",
    "MocapOrigin",
    "decode_arm_frame",
    "decode_arm_message",
    "encode_arm_frame",
]

ARM_FRAME_SCHEMA = "throwopt.arm_frame"
#: The version :func:`encode_arm_frame` writes with an origin (without one: 1).
ARM_FRAME_VERSION = 2
#: The longest source or session id [characters].
MAX_ID_LENGTH = 128
#: The largest sequence number (2^53: exact in every JSON reader).
MAX_SEQ = 2**53


@dataclass(frozen=True, slots=True)
class MocapOrigin:
    """Where a mocap frame comes from.

    Attributes:
        source: The publisher's id, stable across its restarts.
        session: This run of the publisher (a new id at every start).
        seq: The frame's number in the session, from 0 in publishing order.
    """

    source: str
    session: str
    seq: int


@dataclass(frozen=True, slots=True)
class ArmMessage:
    """A decoded mocap message: the operator it names, the frame, and its origin (``None`` in a
    version 1 message)."""

    operator: str
    frame: Any
    origin: MocapOrigin | None


def encode_arm_frame(frame: Any, *, operator: str = "", origin: MocapOrigin | None = None) -> bytes:
    """An :class:`~throwopt.operator.recording.ArmFrame` as a ``throwopt.arm_frame`` payload,
    version 2 with ``origin`` (version 1 without)::

    {"schema": "throwopt.arm_frame", "version": 2, "operator": str, "t_s": float,
     "source": str, "session": str, "seq": int,      (version 2 only)
     "shoulder_m": [3], "elbow_m": [3], "hand_m": [3],
     "ua_quat_wxyz": [4], "fa_quat_wxyz": [4]}       (an occluded value is null)
    """
    obj: dict[str, Any] = {
        "schema": ARM_FRAME_SCHEMA,
        "version": 1 if origin is None else ARM_FRAME_VERSION,
        "operator": operator,
        "t_s": float(frame.t_s),
    }
    if origin is not None:
        obj.update(source=origin.source, session=origin.session, seq=int(origin.seq))
    obj.update(
        shoulder_m=vector_or_nan(frame.shoulder_m),
        elbow_m=vector_or_nan(frame.elbow_m),
        hand_m=vector_or_nan(frame.hand_m),
        ua_quat_wxyz=vector_or_nan(frame.ua_quat_wxyz),
        fa_quat_wxyz=vector_or_nan(frame.fa_quat_wxyz),
    )
    return dumps(obj)


def _origin(obj: dict[str, Any], what: str) -> MocapOrigin:
    ids = {}
    for name in ("source", "session"):
        value = string(obj, name, what)
        if not 0 < len(value) <= MAX_ID_LENGTH:
            raise WireError(
                ErrorCode.OUT_OF_RANGE,
                f"{what}: {name} has {len(value)} characters; expected 1-{MAX_ID_LENGTH}",
            )
        ids[name] = value
    seq = obj.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= MAX_SEQ:
        raise WireError(
            ErrorCode.MALFORMED, f"{what}: seq is {seq!r:.40}; expected an integer 0-2^53"
        )
    return MocapOrigin(ids["source"], ids["session"], seq)


def decode_arm_message(payload: bytes | bytearray | memoryview) -> ArmMessage:
    """A ``throwopt.arm_frame`` payload (version 1 or 2) as an :class:`ArmMessage`; raises
    :class:`WireError`."""
    from throwopt.operator.recording import ArmFrame

    what = "arm frame"
    obj = load_object(payload, MAX_MESSAGE_BYTES, what)
    version = check_envelope(obj, ARM_FRAME_SCHEMA, what, versions=(1, ARM_FRAME_VERSION))
    frame = ArmFrame(
        t_s=number(obj, "t_s", what),
        shoulder_m=nullable_vector(obj, "shoulder_m", 3, what),  # type: ignore[arg-type]
        elbow_m=nullable_vector(obj, "elbow_m", 3, what),  # type: ignore[arg-type]
        hand_m=nullable_vector(obj, "hand_m", 3, what),  # type: ignore[arg-type]
        ua_quat_wxyz=nullable_vector(obj, "ua_quat_wxyz", 4, what),  # type: ignore[arg-type]
        fa_quat_wxyz=nullable_vector(obj, "fa_quat_wxyz", 4, what),  # type: ignore[arg-type]
    )
    origin = _origin(obj, what) if version >= 2 else None
    return ArmMessage(string(obj, "operator", what, ""), frame, origin)


def decode_arm_frame(payload: bytes | bytearray | memoryview) -> tuple[str, Any]:
    """A ``throwopt.arm_frame`` payload as ``(operator, ArmFrame)`` (its origin left out:
    :func:`decode_arm_message`); raises :class:`WireError`."""
    message = decode_arm_message(payload)
    return message.operator, message.frame
