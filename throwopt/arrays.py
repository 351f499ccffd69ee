"""Read-only float arrays: how the value objects hold their numbers.

A frozen dataclass is only immutable if its arrays are: :func:`readonly` copies the values once
into a new float array and marks it non-writable, so a caller's later change of its own array, or
a consumer writing into a shared one, cannot alter the value.
"""

from __future__ import annotations

import numpy as np

__all__ = ["readonly"]


def readonly(values: object, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``values`` as a new float array that cannot be written to, reshaped to ``shape`` (one
    entry may be -1) when given."""
    array = np.array(values, dtype=float)
    if shape is not None:
        array = array.reshape(shape)
    array.setflags(write=False)
    return array
