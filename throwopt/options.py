"""Command-line option types shared by the commands and programs: number lists, and argparse
types that refuse NaN, negative or zero values with a message saying what was expected."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TypeVar

from throwopt.errors import ThrowoptError

T = TypeVar("T", int, float)


def parse_floats(text: str, *, what: str) -> list[float]:
    """``"1,2,3"`` -> ``[1.0, 2.0, 3.0]``, with an error naming the bad field."""
    values = []
    for i, field in enumerate(text.split(",")):
        try:
            values.append(float(field))
        except ValueError as exc:
            raise ThrowoptError(f"{what}: field {i} ({field!r}) is not a number") from exc
    return values


def option_type(
    convert: Callable[[str], T], accept: Callable[[T], bool], bound: str, kind: str
) -> Callable[[str], T]:
    """An argparse ``type``: ``convert`` the text, and refuse it unless ``accept`` (the message
    says what was expected: ``bound``)."""

    def parse(text: str) -> T:
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        if not accept(value):  # NaN fails every comparison
            raise argparse.ArgumentTypeError(f"{value} must be {bound}")
        return value

    return parse


#: An integer >= 0 (a seed, a count that may be 0).
non_negative_int = option_type(int, lambda v: v >= 0, ">= 0", "an integer")
#: An integer >= 1.
positive_int = option_type(int, lambda v: v >= 1, ">= 1", "an integer")
#: A finite number > 0.
positive_float = option_type(
    float, lambda v: math.isfinite(v) and v > 0.0, "a finite number > 0", "a number"
)
#: A finite number >= 0.
non_negative_float = option_type(
    float, lambda v: math.isfinite(v) and v >= 0.0, "a finite number >= 0", "a number"
)
#: A finite number.
finite_float = option_type(float, math.isfinite, "a finite number", "a number")
