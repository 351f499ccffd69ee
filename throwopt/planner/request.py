"""The plan request's schema: its fields, their types and bounds, and the one validating
constructor.

Every request the planner gets passes here: a wire payload (:mod:`throwopt.net.wire`), an entry
of a ``throwopt plan --batch`` file (:mod:`throwopt.planner.io`), both read by
:func:`request_from_fields`, and a :class:`~throwopt.planner.request.PlanRequest` built in Python
and handed to the planner, checked by :func:`check_request`. The bounds are sanity bounds: they
reject the absurd. What the arm can do is the planner's to judge, with a status: a start outside
the model's joint limits or a speed below
:data:`~throwopt.planner.solver.MIN_SPEED_MPS` is ``invalid``, a speed beyond the envelope's
reach ``infeasible``.

=======================  ======================  ==============================================
field                    type                    bound
=======================  ======================  ==============================================
azimuth_deg              number, required        [-180, 180] deg
elevation_deg            number, required        [-90, 90] deg
speed_mps                number, required        [0, 100] m/s
start_q_rad              one number per joint    each within +-2 pi rad (``None``: ready pose)
start_dq_rad_s           one number per joint    each within +-100 rad/s (``None``: rest)
agility                  number                  [0, 1] (``None``: 0.5)
timeout_ms               number                  (0, 60000] ms (``None``: the planner's)
release_frames           integer                 [1, 60] frames (``None``: the planner's)
warm_start_ddq_rad_s2    table, a row per frame  1..120 rows of one number per joint, each
                                                 within +-10000 rad/s^2 (``None``: the tables)
=======================  ======================  ==============================================

Every number is finite, and a bool is not a number. The joint count is the arm's
(:data:`JOINT_COUNT`; a planner for another arm passes its own). An error is one line naming the
field, the value and the bound: :class:`MalformedRequestError` for a missing or unknown field or
a wrong type, :class:`RequestRangeError` for a value outside its bound or a vector or table of
the wrong size (the wire answers them ``malformed`` and ``out_of_range``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from throwopt.errors import RequestError
from throwopt.options import option_type
from throwopt.robot.config import DEFAULT_ARM

__all__ = [
    "JOINT_COUNT",
    "MAX_ABS_AZIMUTH_DEG",
    "MAX_ABS_DDQ_RAD_S2",
    "MAX_ABS_DQ_RAD_S",
    "MAX_ABS_ELEVATION_DEG",
    "MAX_ABS_Q_RAD",
    "MAX_RELEASE_FRAMES",
    "MAX_SPEED_MPS",
    "MAX_TIMEOUT_MS",
    "MAX_WARM_START_FRAMES",
    "REQUEST_FIELDS",
    "REQUIRED_REQUEST_FIELDS",
    "MalformedRequestError",
    "PlanRequest",
    "RequestRangeError",
    "check_request",
    "request_from_fields",
    "timeout_ms_option",
]

#: Joints of the arm (URDF order), the length of a start state and of a warm-start row.
JOINT_COUNT = len(DEFAULT_ARM.can_ids)
MAX_ABS_AZIMUTH_DEG = 180.0
MAX_ABS_ELEVATION_DEG = 90.0
MAX_SPEED_MPS = 100.0
MAX_ABS_Q_RAD = 2.0 * math.pi
MAX_ABS_DQ_RAD_S = 100.0
MAX_TIMEOUT_MS = 60_000.0
#: The longest ``release_frames`` (0.6 s at 100 Hz).
MAX_RELEASE_FRAMES = 60
#: The most rows of a warm start (the longest release and the planner's braking frames fit).
MAX_WARM_START_FRAMES = 120
#: The largest warm-start acceleration [rad/s^2] (the arm's fastest throws peak near
#: 400 rad/s^2; this only rejects the absurd).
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
_KNOWN = frozenset(REQUEST_FIELDS)
_ROW_TYPES = frozenset((list, tuple))
_JSON_NUMBER_TYPES = frozenset((float, int))

#: ``--timeout-ms`` of the commands that plan: a deadline the schema accepts.
timeout_ms_option = option_type(
    float, lambda v: 0.0 < v <= MAX_TIMEOUT_MS, f"in (0, {MAX_TIMEOUT_MS:g}] ms", "a number"
)


class MalformedRequestError(RequestError):
    """A request with a missing or unknown field, or a field of the wrong type."""


class RequestRangeError(RequestError):
    """A request field that is not finite, outside its bound, or a vector or table of the wrong
    size."""


@dataclass(frozen=True, slots=True)
class PlanRequest:
    """What to throw, and from which state.

    Attributes:
        azimuth_deg: Release direction in the xy-plane, from +x towards +y [deg].
        elevation_deg: Release direction above the xy-plane [deg].
        speed_mps: Ball speed at release [m/s], at robot scale.
        start_q_rad: Joint positions when the plan starts [rad], URDF order; ``None`` is the
            documented ready-to-throw pose.
        start_dq_rad_s: Joint velocities when the plan starts [rad/s]; ``None`` is rest.
        agility: 0 = faithful (smooth, least effort), 1 = fast and aggressive (short throw).
        timeout_ms: Solve deadline [ms]; ``None`` uses the planner's default.
        release_frames: Control periods from the plan's start to the release; ``None`` lets the
            planner choose (by the agility, shorter from a mid-throw start). A *re-plan* sets
            it: it continues a running plan from that plan's state at a later frame, with the
            release where the running plan has it.
        warm_start_ddq_rad_s2: Where the solver may start from: one row per frame of the plan
            (``release_frames`` plus the planner's braking frames), the joint accelerations
            [rad/s^2] held over that frame, from ``start_q_rad`` / ``start_dq_rad_s``. A
            re-plan sends the running plan's own tail (:meth:`Plan.continuation`). ``None``:
            the planner's tables. Rows that do not fit the planner's discretisation are not
            used (logged).
    """

    azimuth_deg: float
    elevation_deg: float
    speed_mps: float
    start_q_rad: tuple[float, ...] | None = None
    start_dq_rad_s: tuple[float, ...] | None = None
    agility: float = 0.5
    timeout_ms: float | None = None
    release_frames: int | None = None
    warm_start_ddq_rad_s2: tuple[tuple[float, ...], ...] | None = None

    def target_velocity_mps(self) -> np.ndarray:
        """The target ball velocity vector in the base frame [m/s]."""
        az = np.deg2rad(self.azimuth_deg)
        el = np.deg2rad(self.elevation_deg)
        direction = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        return self.speed_mps * direction


def request_from_fields(
    fields: Mapping[str, Any],
    what: str = "",
    *,
    joint_count: int = JOINT_COUNT,
    decode_table: Callable[[Any], Any] | None = None,
) -> PlanRequest:
    """The one validating constructor: a :class:`PlanRequest` from its fields as JSON values
    (numbers, lists, ``None`` for a default; a table may also be an array).

    Args:
        fields: Field name to value (:data:`REQUEST_FIELDS`; absent or ``None``: the default).
        what: Where the request comes from, the prefix of an error (``"plan request"``).
        joint_count: Joints of the arm the request is for.
        decode_table: How the warm start is encoded in ``fields``, if not as a list of rows or
            an array: its decoder (called in the warm start's turn among the checks; its own
            errors pass through).

    Raises:
        MalformedRequestError: a missing or unknown field, a wrong type.
        RequestRangeError: a value out of its bound, a vector or table of the wrong size.
    """
    values = _checked(fields, what, joint_count, decode_table)
    warm = values["warm_start_ddq_rad_s2"]
    if warm is not None:
        values["warm_start_ddq_rad_s2"] = tuple(map(tuple, warm.tolist()))
    if values["agility"] is None:
        del values["agility"]
    return PlanRequest(**values)


def check_request(request: PlanRequest, what: str = "", *, joint_count: int = JOINT_COUNT) -> None:
    """Check a request built in Python against the schema (the checks of
    :func:`request_from_fields`, on its values); raises as that does."""
    _checked({name: getattr(request, name) for name in REQUEST_FIELDS}, what, joint_count, None)


def _checked(
    fields: Mapping[str, Any],
    what: str,
    joint_count: int,
    decode_table: Callable[[Any], Any] | None,
) -> dict[str, Any]:
    """Every field checked, in the order of :data:`REQUEST_FIELDS` but the start state last:
    name to value (floats, tuples of floats, an int, the warm start as an array, ``None``)."""
    where = f"{what}: " if what else ""
    unknown = sorted(set(fields) - _KNOWN)
    if unknown:
        raise MalformedRequestError(
            f"{where}unknown field(s) {', '.join(map(repr, unknown))}; "
            f"known: {', '.join(REQUEST_FIELDS)}"
        )
    missing = [name for name in REQUIRED_REQUEST_FIELDS if name not in fields]
    if missing:
        raise MalformedRequestError(f"{where}missing field(s) {', '.join(missing)}")
    values: dict[str, Any] = {
        name: _bounded(_number(fields[name], name, where), name, -bound, bound, unit, where)
        for name, bound, unit in (
            ("azimuth_deg", MAX_ABS_AZIMUTH_DEG, "deg"),
            ("elevation_deg", MAX_ABS_ELEVATION_DEG, "deg"),
        )
    }
    speed = _number(fields["speed_mps"], "speed_mps", where)
    values["speed_mps"] = _bounded(speed, "speed_mps", 0.0, MAX_SPEED_MPS, "m/s", where)
    agility = fields.get("agility")
    if agility is not None:
        agility = _bounded(_number(agility, "agility", where), "agility", 0.0, 1.0, "", where)
    values["agility"] = agility
    timeout_ms = fields.get("timeout_ms")
    if timeout_ms is not None:
        timeout_ms = _number(timeout_ms, "timeout_ms", where)
        if not 0.0 < timeout_ms <= MAX_TIMEOUT_MS:
            raise RequestRangeError(
                f"{where}timeout_ms={timeout_ms:g} ms is outside (0, {MAX_TIMEOUT_MS:g}] ms"
            )
    values["timeout_ms"] = timeout_ms
    release_frames = fields.get("release_frames")
    if release_frames is not None:
        if not isinstance(release_frames, int) or isinstance(release_frames, bool):
            raise MalformedRequestError(
                f"{where}release_frames is {release_frames!r:.40}; expected an integer"
            )
        _bounded(release_frames, "release_frames", 1, MAX_RELEASE_FRAMES, "frames", where)
    values["release_frames"] = release_frames
    warm = fields.get("warm_start_ddq_rad_s2")
    if warm is not None and decode_table is not None:
        warm = decode_table(warm)
    values["warm_start_ddq_rad_s2"] = (
        None if warm is None else _warm_start(warm, joint_count, where)
    )
    for name, bound, unit in (
        ("start_q_rad", MAX_ABS_Q_RAD, "rad"),
        ("start_dq_rad_s", MAX_ABS_DQ_RAD_S, "rad/s"),
    ):
        vector = fields.get(name)
        values[name] = (
            None if vector is None else _joint_vector(vector, name, bound, unit, joint_count, where)
        )
    return values


def _is_number(value: Any) -> bool:
    kind = type(value)
    if kind is float or kind is int:  # what JSON gives, checked first: a table has hundreds
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _number(value: Any, name: str, where: str) -> float:
    """``value`` as a finite float: a number that is not a bool (``True`` is an ``int`` in
    Python); an integer too large for a float is out of range, not a crash."""
    if not _is_number(value):
        raise MalformedRequestError(
            f"{where}{name} is {type(value).__name__} {value!r:.40}; expected a number"
        )
    try:
        number = float(value)
    except OverflowError:
        raise RequestRangeError(f"{where}{name} is an integer too large for a float") from None
    if not math.isfinite(number):
        raise RequestRangeError(f"{where}{name}={number} is not finite")
    return number


def _bounded(value: float, name: str, low: float, high: float, unit: str, where: str) -> float:
    if not low <= value <= high:
        raise RequestRangeError(
            f"{where}{name}={value:g}{_unit(unit)} is outside [{low:g}, {high:g}]{_unit(unit)}"
        )
    return value


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def _joint_vector(
    value: Any, name: str, bound: float, unit: str, joint_count: int, where: str
) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) and not (
        isinstance(value, np.ndarray) and value.ndim == 1
    ):
        raise MalformedRequestError(
            f"{where}{name} is {type(value).__name__}; expected a list of {joint_count} numbers"
        )
    if len(value) != joint_count:
        raise RequestRangeError(
            f"{where}{name} has {len(value)} values; expected {joint_count} (one per joint)"
        )
    result = []
    for index, item in enumerate(value):
        number = _number(item, f"{name}[{index}]", where)
        if abs(number) > bound:
            raise RequestRangeError(
                f"{where}{name}[{index}]={number:g} {unit} exceeds the sanity bound "
                f"+-{bound:g} {unit}"
            )
        result.append(number)
    return tuple(result)


def _is_table(value: Any) -> bool:
    """Whether ``value`` is a list of rows of numbers. Rows of floats, as JSON and the planner's
    own re-plans give them, are recognised first: a table has hundreds of entries, and a re-plan
    has 10 ms."""
    if not isinstance(value, (list, tuple)) or not all(
        isinstance(row, (list, tuple)) for row in value
    ):
        return False
    rows, entries = set(map(type, value)), set(map(type, chain.from_iterable(value)))
    if rows <= _ROW_TYPES and entries <= _JSON_NUMBER_TYPES:
        return True
    return all(_is_number(x) for row in value for x in row)


def _warm_start(value: Any, joint_count: int, where: str) -> np.ndarray:
    """The warm start as a ``(frames, joint_count)`` float array, within its bounds."""
    name = "warm_start_ddq_rad_s2"
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "fiu":
            raise MalformedRequestError(
                f"{where}{name} is an array of {value.dtype}; expected a table of numbers"
            )
        table = np.asarray(value, dtype=float)
    else:
        if not _is_table(value):
            raise MalformedRequestError(
                f"{where}{name} is {type(value).__name__} {value!r:.40}; expected a table of "
                "numbers (a list of rows, one per frame)"
            )
        if len({len(row) for row in value}) > 1:
            raise RequestRangeError(f"{where}{name} has rows of different lengths")
        try:
            table = np.array(value, dtype=float)
        except OverflowError:
            raise RequestRangeError(
                f"{where}{name} holds an integer too large for a float"
            ) from None
    if (
        table.ndim != 2
        or not 1 <= table.shape[0] <= MAX_WARM_START_FRAMES
        or table.shape[1] != joint_count
    ):
        raise RequestRangeError(
            f"{where}{name} has shape {list(table.shape)}; expected "
            f"[1..{MAX_WARM_START_FRAMES}, {joint_count}]"
        )
    if not np.all(np.isfinite(table)) or np.max(np.abs(table)) > MAX_ABS_DDQ_RAD_S2:
        raise RequestRangeError(
            f"{where}{name} must be finite and within +-{MAX_ABS_DDQ_RAD_S2:g} rad/s^2"
        )
    return table
