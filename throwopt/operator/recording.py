"""Mocap recordings: the CSV recording format and the per-frame value :class:`ArmFrame`.

The format (the README's Contracts, "Recording format"): one row per frame, header::

    t,shoulder_x,shoulder_y,shoulder_z,elbow_x,elbow_y,elbow_z,hand_x,hand_y,hand_z,
    ua_qw,ua_qx,ua_qy,ua_qz,fa_qw,fa_qx,fa_qy,fa_qz

Seconds and metres, right-handed, x the operator's frontal direction, z up, origin at the throwing
shoulder. ``ua_*``/``fa_*`` are the upper-arm and forearm orientations (unit quaternions w,x,y,z,
active rotation taking the recording frame's axes onto the segment's; segment x runs proximal to
distal, y is the elbow hinge axis).

What is normal input: an occluded marker as an empty or ``nan`` field (a 3-vector or quaternion
with any missing component is stored as all-NaN: it is either seen or not), and uneven timestamps.
What is corrupt and raises :class:`~throwopt.errors.RecordingError` naming the line: a wrong
header, text (or an infinity) in a number field, a wrong number of fields, a missing or non-finite
time, and time going backwards or repeating.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throwopt.errors import RecordingError
from throwopt.robot.config import REPO_ROOT

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = [
    "DEFAULT_MOCAP_DIR",
    "HEADER",
    "ArmFrame",
    "Recording",
    "read_recording",
    "write_recording",
]

#: Where the real recorded pitches are read in place when present (they are not copied into the
#: repository): the project's shared data folder beside the checkout, holding
#: ``csv_throwaligned/`` and ``csv/``. Commands that read them take ``--mocap-dir``.
DEFAULT_MOCAP_DIR = REPO_ROOT.parent / "shared" / "data" / "mocap"

#: The column names of the recording format, in order.
HEADER: tuple[str, ...] = (
    "t",
    "shoulder_x",
    "shoulder_y",
    "shoulder_z",
    "elbow_x",
    "elbow_y",
    "elbow_z",
    "hand_x",
    "hand_y",
    "hand_z",
    "ua_qw",
    "ua_qx",
    "ua_qy",
    "ua_qz",
    "fa_qw",
    "fa_qx",
    "fa_qy",
    "fa_qz",
)
_NAN3 = (math.nan, math.nan, math.nan)
_NAN4 = (math.nan, math.nan, math.nan, math.nan)


def _tuple(values: Iterable[float], size: int, what: str) -> tuple[float, ...]:
    items = tuple(float(v) for v in values)
    if len(items) != size:
        raise ValueError(f"{what} needs {size} numbers, got {len(items)}")
    if any(math.isnan(v) for v in items):
        return _NAN3 if size == 3 else _NAN4
    return items


@dataclass(frozen=True, slots=True)
class ArmFrame:
    """One mocap sample of the operator's throwing arm.

    Attributes:
        t_s: Time of the sample [s] (the recording's clock; monotonic).
        shoulder_m, elbow_m, hand_m: Joint centres in the recording frame [m] (x frontal, z up,
            origin at the throwing shoulder); all-NaN where occluded.
        ua_quat_wxyz, fa_quat_wxyz: Upper-arm and forearm orientations (unit quaternion
            w, x, y, z; segment x proximal to distal, y the elbow hinge axis); all-NaN where
            occluded.
    """

    t_s: float
    shoulder_m: tuple[float, float, float] = _NAN3
    elbow_m: tuple[float, float, float] = _NAN3
    hand_m: tuple[float, float, float] = _NAN3
    ua_quat_wxyz: tuple[float, float, float, float] = _NAN4
    fa_quat_wxyz: tuple[float, float, float, float] = _NAN4

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_s", float(self.t_s))
        for name, size in (
            ("shoulder_m", 3),
            ("elbow_m", 3),
            ("hand_m", 3),
            ("ua_quat_wxyz", 4),
            ("fa_quat_wxyz", 4),
        ):
            object.__setattr__(self, name, _tuple(getattr(self, name), size, name))

    @property
    def has_hand(self) -> bool:
        """True when the hand marker was seen."""
        return not math.isnan(self.hand_m[0])

    @property
    def has_elbow(self) -> bool:
        """True when the elbow marker was seen."""
        return not math.isnan(self.elbow_m[0])

    @property
    def has_orientations(self) -> bool:
        """True when both segment orientations were seen."""
        return not (math.isnan(self.ua_quat_wxyz[0]) or math.isnan(self.fa_quat_wxyz[0]))


def _readonly(values: np.ndarray, shape_tail: tuple[int, ...], what: str) -> np.ndarray:
    array = np.array(values, dtype=float)
    if array.ndim != 1 + len(shape_tail) or array.shape[1:] != shape_tail:
        raise RecordingError(f"{what} has shape {array.shape}, expected (n, {shape_tail})")
    if shape_tail:
        missing = np.isnan(array).any(axis=1)
        array[missing] = np.nan
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class Recording:
    """A whole recording as read-only arrays (one row per frame).

    Attributes:
        t_s: (n,) sample times [s], strictly increasing.
        shoulder_m, elbow_m, hand_m: (n, 3) joint centres [m]; NaN rows where occluded.
        ua_quat_wxyz, fa_quat_wxyz: (n, 4) segment orientations; NaN rows where occluded.
        source: Where it came from (a path or a generator's description), for messages.
    """

    t_s: np.ndarray
    shoulder_m: np.ndarray
    elbow_m: np.ndarray
    hand_m: np.ndarray
    ua_quat_wxyz: np.ndarray
    fa_quat_wxyz: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        t = _readonly(self.t_s, (), "t_s")
        n = t.shape[0]
        if not np.all(np.isfinite(t)):
            bad = int(np.flatnonzero(~np.isfinite(t))[0])
            raise RecordingError(f"t_s[{bad}]={t[bad]} is not a finite time [s]")
        if n > 1 and not np.all(np.diff(t) > 0.0):
            bad = int(np.flatnonzero(np.diff(t) <= 0.0)[0]) + 1
            raise RecordingError(
                f"t_s[{bad}]={t[bad]:.6f} s does not come after t_s[{bad - 1}]={t[bad - 1]:.6f} s"
            )
        object.__setattr__(self, "t_s", t)
        for name, size in (
            ("shoulder_m", 3),
            ("elbow_m", 3),
            ("hand_m", 3),
            ("ua_quat_wxyz", 4),
            ("fa_quat_wxyz", 4),
        ):
            array = _readonly(getattr(self, name), (size,), name)
            if array.shape[0] != n:
                raise RecordingError(f"{name} has {array.shape[0]} rows but t_s has {n}")
            object.__setattr__(self, name, array)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample [s] (0 for fewer than two samples)."""
        return float(self.t_s[-1] - self.t_s[0]) if len(self) > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        """The median frame rate [Hz] (NaN for fewer than two samples)."""
        if len(self) < 2:
            return math.nan
        return float(1.0 / np.median(np.diff(self.t_s)))

    def frame(self, index: int) -> ArmFrame:
        """Frame ``index`` (negative counts from the end) as an :class:`ArmFrame`."""
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"frame index {index} outside a recording of {n} frames")
        return ArmFrame(
            t_s=float(self.t_s[index]),
            shoulder_m=tuple(self.shoulder_m[index].tolist()),  # type: ignore[arg-type]
            elbow_m=tuple(self.elbow_m[index].tolist()),  # type: ignore[arg-type]
            hand_m=tuple(self.hand_m[index].tolist()),  # type: ignore[arg-type]
            ua_quat_wxyz=tuple(self.ua_quat_wxyz[index].tolist()),  # type: ignore[arg-type]
            fa_quat_wxyz=tuple(self.fa_quat_wxyz[index].tolist()),  # type: ignore[arg-type]
        )

    def frames(self) -> Iterator[ArmFrame]:
        """Every frame in time order, as :class:`ArmFrame` values."""
        t = self.t_s.tolist()
        sh, el, ha = self.shoulder_m.tolist(), self.elbow_m.tolist(), self.hand_m.tolist()
        ua, fa = self.ua_quat_wxyz.tolist(), self.fa_quat_wxyz.tolist()
        for i in range(len(t)):
            yield ArmFrame(t[i], sh[i], el[i], ha[i], ua[i], fa[i])

    def between(self, start_s: float, stop_s: float) -> Recording:
        """The frames with ``start_s <= t_s < stop_s`` [s] as a new recording."""
        keep = (self.t_s >= start_s) & (self.t_s < stop_s)
        return Recording(
            self.t_s[keep],
            self.shoulder_m[keep],
            self.elbow_m[keep],
            self.hand_m[keep],
            self.ua_quat_wxyz[keep],
            self.fa_quat_wxyz[keep],
            source=self.source,
        )

    @classmethod
    def from_frames(cls, frames: Iterable[ArmFrame], *, source: str = "") -> Recording:
        """Stack :class:`ArmFrame` values (in time order) into a recording."""
        items = list(frames)
        if not items:
            empty3 = np.zeros((0, 3))
            empty4 = np.zeros((0, 4))
            return cls(np.zeros(0), empty3, empty3, empty3, empty4, empty4, source=source)
        return cls(
            np.array([f.t_s for f in items]),
            np.array([f.shoulder_m for f in items]),
            np.array([f.elbow_m for f in items]),
            np.array([f.hand_m for f in items]),
            np.array([f.ua_quat_wxyz for f in items]),
            np.array([f.fa_quat_wxyz for f in items]),
            source=source,
        )


#: The farthest a joint centre may be from the recording's origin, the throwing shoulder [m]
#: (a larger value is a unit mistake: millimetres, or a tracker's own origin).
MAX_ABS_POSITION_M = 100.0


def _parse_field(text: str, column: str, line: int, path: str) -> float:
    stripped = text.strip()
    if stripped == "":
        return math.nan
    try:
        if "_" in stripped:  # Python's float() reads "1_0" as 10: not a CSV number
            raise ValueError(stripped)
        value = float(stripped)
    except ValueError:
        raise RecordingError(
            f"column {column!r} holds {stripped!r}, which is not a number", line=line, path=path
        ) from None
    if math.isinf(value):
        raise RecordingError(
            f"column {column!r} holds {stripped!r}: infinite, not a measurement",
            line=line,
            path=path,
        )
    if column.endswith(("_x", "_y", "_z")) and abs(value) > MAX_ABS_POSITION_M:
        raise RecordingError(
            f"column {column!r} holds {stripped!r} m, more than {MAX_ABS_POSITION_M:g} m from "
            "the shoulder: positions are in metres (millimetres?)",
            line=line,
            path=path,
        )
    return value


def read_recording(path: str | Path) -> Recording:
    """Read a CSV recording (see the module docstring for the format).

    Raises:
        RecordingError: the file is missing or corrupt; the message names the line (1 = header).
    """
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"cannot read the recording: {exc}", path=where) from exc
    lines = text.splitlines()
    if not lines:
        raise RecordingError("the file is empty (no header)", line=1, path=where)
    header = tuple(field.strip() for field in lines[0].split(","))
    if header != HEADER:
        raise RecordingError(
            f"wrong header {lines[0]!r}; expected {','.join(HEADER)!r}", line=1, path=where
        )
    rows: list[list[float]] = []
    last_t = -math.inf
    for number, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue  # blank lines (e.g. a trailing one) carry no frame
        fields = raw.split(",")
        if len(fields) != len(HEADER):
            raise RecordingError(
                f"{len(fields)} fields, expected {len(HEADER)}", line=number, path=where
            )
        values = [_parse_field(f, c, number, where) for f, c in zip(fields, HEADER, strict=True)]
        t = values[0]
        if math.isnan(t):
            raise RecordingError("the time field t is empty or NaN", line=number, path=where)
        if t <= last_t:
            word = "repeats" if t == last_t else "goes backwards from"
            raise RecordingError(
                f"time t={t!r} s {word} the previous frame's t={last_t!r} s",
                line=number,
                path=where,
            )
        last_t = t
        rows.append(values)
    data = np.array(rows, dtype=float).reshape(-1, len(HEADER))
    logger.debug("read %d frames from %s", data.shape[0], where)
    return Recording(
        data[:, 0],
        data[:, 1:4],
        data[:, 4:7],
        data[:, 7:10],
        data[:, 10:14],
        data[:, 14:18],
        source=where,
    )


def _format(value: float, digits: int) -> str:
    return "" if math.isnan(value) else f"{value:.{digits}f}"


def write_recording(path: str | Path, recording: Recording) -> None:
    """Write ``recording`` in the CSV format (occluded fields are left empty).

    Times get 6 decimals (µs), positions 6 (µm) and quaternions 7, so a written-and-read
    recording equals the original to those resolutions.
    """
    out = [",".join(HEADER)]
    for i in range(len(recording)):
        parts = [_format(float(recording.t_s[i]), 6)]
        for block in (recording.shoulder_m, recording.elbow_m, recording.hand_m):
            parts.extend(_format(v, 6) for v in block[i].tolist())
        for block in (recording.ua_quat_wxyz, recording.fa_quat_wxyz):
            parts.extend(_format(v, 7) for v in block[i].tolist())
        out.append(",".join(parts))
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text("\n".join(out) + "\n", encoding="utf-8")
