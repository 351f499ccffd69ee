"""The detector's sample rings: preallocated ring buffers of rows of floats, written once per
frame by the rules and read by the forecasts (and, in place, by the compiled kernel)."""

from __future__ import annotations

from collections.abc import MutableSequence
from typing import cast

import numpy as np

__all__ = ["SampleRing"]


class SampleRing:
    """Preallocated ring buffer of rows of floats: plain lists (fast for scalars), or with
    ``backed`` the rows of one ``(width, capacity)`` numpy array (``data``) seen through
    memoryviews (about 10 ns more per scalar access) that the compiled forecast reads in place.

    Column 0 is the sample's time [s]; the entries are written in increasing time."""

    __slots__ = ("capacity", "columns", "count", "data", "head")

    def __init__(self, capacity: int, width: int, *, backed: bool = False) -> None:
        self.capacity = capacity
        self.data = np.zeros((width, capacity)) if backed else None
        self.columns: list[MutableSequence[float]]
        if self.data is not None:
            self.columns = [cast(MutableSequence[float], row.data) for row in self.data]
        else:
            self.columns = [[0.0] * capacity for _ in range(width)]
        self.head = 0  # index of the next write
        self.count = 0

    def push(self, *values: float) -> None:
        head = self.head
        for column, value in zip(self.columns, values, strict=True):
            column[head] = value
        self.head = (head + 1) % self.capacity
        if self.count < self.capacity:
            self.count += 1

    def clear(self) -> None:
        self.head = 0
        self.count = 0

    def index(self, age: int) -> int:
        """Slot of the entry written ``age`` entries before the newest (0: the newest)."""
        return (self.head - 1 - age) % self.capacity

    def arrays(self, since_s: float) -> list[np.ndarray]:
        """Entries with column 0 >= since_s, oldest first, as numpy arrays per column."""
        idx = [self.index(k) for k in range(self.count)]
        times = self.columns[0]
        idx = [i for i in idx if times[i] >= since_s][::-1]
        return [np.array([column[i] for i in idx]) for column in self.columns]

    def slots_since(self, since_s: float) -> list[int]:
        """Slots of the newest entries with column 0 >= since_s, oldest first."""
        times = self.columns[0]
        out: list[int] = []
        for age in range(self.count):
            i = self.index(age)
            if times[i] < since_s:
                break
            out.append(i)
        out.reverse()
        return out

    def rows_since(self, since_s: float) -> np.ndarray:
        """The rows (entries, width) of a ``backed`` ring since ``since_s``, oldest first."""
        if self.count == 0 or self.data is None:
            return np.zeros((0, len(self.columns)))
        order = (np.arange(self.head - self.count, self.head)) % self.capacity
        rows = np.ascontiguousarray(self.data[:, order].T)
        return rows[int(np.searchsorted(rows[:, 0], since_s)) :]
