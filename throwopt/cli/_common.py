"""Helpers shared by the sub-commands: JSON output and number lists."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from throwopt.errors import ThrowoptError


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


def write_json(path: str | Path | None, payload: Any) -> None:
    """Write ``payload`` as JSON to ``path`` (``-`` or None: nothing is written)."""
    if path is None or str(path) == "-":
        return
    target = Path(path)
    if target.parent and not target.parent.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(to_jsonable(payload), indent=1) + "\n")


def parse_floats(text: str, *, what: str) -> list[float]:
    """``"1,2,3"`` -> ``[1.0, 2.0, 3.0]``, with an error naming the bad field."""
    values = []
    for i, field in enumerate(text.split(",")):
        try:
            values.append(float(field))
        except ValueError as exc:
            raise ThrowoptError(f"{what}: field {i} ({field!r}) is not a number") from exc
    return values
