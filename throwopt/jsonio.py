"""JSON output shared by the commands and programs: numpy values to JSON, and a result file
checked before the work and written after it."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.errors import ThrowoptError

__all__ = ["check_output_path", "to_jsonable", "write_json"]


def to_jsonable(value: Any) -> Any:
    """Numpy arrays and scalars to lists and floats; non-finite floats to ``None``."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, Path):
        return str(value)
    return value


def check_output_path(path: str | Path | None, *, what: str = "--json") -> None:
    """Raise :class:`ThrowoptError` unless a file can be written at ``path`` (``-`` or None:
    nothing is written): checked before a command does its work, so that its results are not
    lost to a mistyped path at the end. A missing parent folder is made."""
    if path is None or str(path) == "-":
        return
    target = Path(path)
    if str(path) == "" or target.is_dir():
        raise ThrowoptError(f"{what} {str(path)!r} is a folder, not a file")
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ThrowoptError(f"{what} {path}: cannot make its folder ({exc.strerror})") from exc
    if not parent.is_dir():
        raise ThrowoptError(f"{what} {path}: {parent} is not a folder")
    if target.exists():  # /dev/null, or a file in a folder one may not add to
        if not os.access(target, os.W_OK):
            raise ThrowoptError(f"{what} {path}: not writable")
    elif not os.access(parent, os.W_OK):
        raise ThrowoptError(f"{what} {path}: cannot make a file in {parent}")


def write_json(path: str | Path | None, payload: Any, *, what: str = "--json") -> None:
    """Write ``payload`` as JSON to ``path`` (``-`` or None: nothing is written); a path
    that cannot be written is a :class:`ThrowoptError` naming it."""
    if path is None or str(path) == "-":
        return
    check_output_path(path, what=what)
    try:
        Path(path).write_text(json.dumps(to_jsonable(payload), indent=1) + "\n")
    except OSError as exc:
        raise ThrowoptError(f"{what} {path}: cannot write it ({exc.strerror})") from exc
