"""A JSON header followed by raw arrays: the binary form of a payload (the plan reply v2).

Layout, all little-endian::

    magic  b"\\x00TPB"             4 bytes (a NUL: never the start of a JSON text)
    n      uint32                 the header's length in bytes, a multiple of 8
    header n bytes of UTF-8 JSON  one object, padded with spaces
    data   the arrays' bytes      each at an offset that is a multiple of 8, zero-padded

In the header, an array is ``{"dtype": "<f4" | "<f8", "shape": [...], "offset": int}``, its
``offset`` counted from the start of ``data``. Every byte of ``data`` belongs to one array or to
the padding (under 8 bytes) after one: a reader refuses overlapping arrays, an array past the
end, and bytes that no array or its padding claims. The arrays are read in place
(``numpy.frombuffer``), with neither base64 nor a copy of text.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np

from throwopt.net.wire.payload import ErrorCode, WireError, dumps, load_object

__all__ = ["BINARY_MAGIC", "MAX_HEADER_BYTES", "ArrayReader", "ArrayWriter", "is_binary"]

#: The first 4 bytes of a binary payload.
BINARY_MAGIC = b"\x00TPB"
#: Largest header accepted [bytes].
MAX_HEADER_BYTES = 65536
_PREFIX = struct.Struct("<4sI")
_ALIGN = 8
_DTYPES: dict[str, np.dtype[Any]] = {"<f4": np.dtype("<f4"), "<f8": np.dtype("<f8")}


def _aligned(size: int) -> int:
    return -(-size // _ALIGN) * _ALIGN


def is_binary(payload: bytes | bytearray | memoryview) -> bool:
    """Whether ``payload`` starts as a binary payload does."""
    return bytes(payload[: len(BINARY_MAGIC)]) == BINARY_MAGIC


class ArrayWriter:
    """Collects a payload's arrays while its header is built, then packs both."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = []
        self._size = 0

    def add(self, values: np.ndarray, dtype: str) -> dict[str, Any]:
        """``values`` as ``dtype`` (``"<f4"`` or ``"<f8"``) in the data; its header object."""
        array = np.ascontiguousarray(values, dtype=_DTYPES[dtype])
        raw = array.tobytes()
        ref = {"dtype": dtype, "shape": list(array.shape), "offset": self._size}
        padding = _aligned(len(raw)) - len(raw)
        self._chunks.append(raw + b"\x00" * padding if padding else raw)
        self._size += len(raw) + padding
        return ref

    def pack(self, header: dict[str, Any]) -> bytes:
        """The payload: prefix, ``header`` as JSON (padded), then the arrays added."""
        text = dumps(header)
        text += b" " * (_aligned(_PREFIX.size + len(text)) - _PREFIX.size - len(text))
        return b"".join((_PREFIX.pack(BINARY_MAGIC, len(text)), text, *self._chunks))


class ArrayReader:
    """A binary payload's header, and its arrays read by their header objects.

    Args:
        payload: The whole payload.
        limit: The most bytes it may have.
        what: The payload's name in error messages.

    Raises:
        WireError: ``too_large`` past ``limit``, ``malformed`` for a wrong prefix or header.
    """

    def __init__(self, payload: bytes | bytearray | memoryview, limit: int, what: str) -> None:
        self.what = what
        data = memoryview(payload).cast("B")
        if data.nbytes > limit:
            raise WireError(
                ErrorCode.TOO_LARGE,
                f"{what} is {data.nbytes} bytes, more than the limit of {limit}",
            )
        if data.nbytes < _PREFIX.size or bytes(data[:4]) != BINARY_MAGIC:
            raise WireError(
                ErrorCode.MALFORMED,
                f"{what}: does not start with the binary prefix {BINARY_MAGIC!r}",
            )
        _, size = _PREFIX.unpack_from(data)
        end = _PREFIX.size + size
        if size > MAX_HEADER_BYTES or end > data.nbytes or end % _ALIGN:
            raise WireError(
                ErrorCode.MALFORMED,
                f"{what}: header length {size} does not fit its {data.nbytes} bytes "
                f"(at most {MAX_HEADER_BYTES}, ending at a multiple of {_ALIGN})",
            )
        self.header = load_object(data[_PREFIX.size : end], MAX_HEADER_BYTES, f"{what} header")
        self._data = data[end:]
        self._spans: list[tuple[int, int, str]] = []

    def array(self, obj: Any, name: str, what: str, ndim: int) -> np.ndarray:
        """The array of header object ``obj`` (``ndim`` dimensions), read-only, as stored."""
        if not isinstance(obj, dict) or set(obj) != {"dtype", "shape", "offset"}:
            raise WireError(
                ErrorCode.MALFORMED,
                f"{what}: {name} is not an array object with dtype, shape and offset",
            )
        dtype = _DTYPES.get(str(obj["dtype"]))
        if dtype is None:
            raise WireError(
                ErrorCode.MALFORMED,
                f"{what}: {name}.dtype is {obj['dtype']!r:.20}; expected one of {sorted(_DTYPES)}",
            )
        shape, offset = obj["shape"], obj["offset"]
        if (
            not isinstance(shape, list)
            or len(shape) != ndim
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
        ):
            raise WireError(
                ErrorCode.MALFORMED, f"{what}: {name}.shape is {shape!r:.40}; expected {ndim} sizes"
            )
        if isinstance(offset, bool) or not isinstance(offset, int) or offset % _ALIGN or offset < 0:
            raise WireError(
                ErrorCode.MALFORMED,
                f"{what}: {name}.offset is {offset!r:.20}; expected a multiple of {_ALIGN} >= 0",
            )
        nbytes = math.prod(shape) * dtype.itemsize  # Python ints: a huge shape cannot wrap
        if offset + nbytes > self._data.nbytes:
            raise WireError(
                ErrorCode.MALFORMED,
                f"{what}: {name} needs bytes {offset}..{offset + nbytes}; the data has "
                f"{self._data.nbytes}",
            )
        end = _aligned(offset + nbytes)
        for start, other_end, other in self._spans:
            if offset < other_end and start < end:
                raise WireError(ErrorCode.MALFORMED, f"{what}: {name} overlaps {other}")
        self._spans.append((offset, end, name))
        count = math.prod(shape)
        return np.frombuffer(self._data, dtype=dtype, count=count, offset=offset).reshape(shape)

    def finish(self) -> None:
        """Raise unless the arrays read, each with its padding, tile the data exactly."""
        at = 0
        for start, end, _ in sorted(self._spans):
            if start != at:
                break
            at = end
        if at != self._data.nbytes:
            raise WireError(
                ErrorCode.MALFORMED,
                f"{self.what}: its {self._data.nbytes} bytes of data are not its arrays' "
                f"(bytes from {at} belong to no array)",
            )
