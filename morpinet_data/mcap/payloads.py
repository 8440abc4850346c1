"""Encoded message payloads held column-wise: one Arrow ``large_binary`` array per channel.

JSON payloads are built column-wise with polars (:func:`json_payloads`): floats are
printed shortest-round-trip, so reading a message back gives the exact float64.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from typing import SupportsIndex, overload

import numpy as np
import polars as pl
import pyarrow as pa

from morpinet_data.core.arrow import binary_array

__all__ = ["PayloadArray", "json_payloads"]


class PayloadArray(Sequence[bytes]):
    """Encoded messages held in one Arrow ``large_binary`` array.

    A :class:`Sequence` of ``bytes`` for every caller, without one Python object
    per message: the writer gathers and frames the messages in bulk from the
    Arrow buffers (see :mod:`morpinet_data.mcap.writer`).
    """

    __slots__ = ("array",)

    def __init__(self, array: pa.Array) -> None:
        if array.type != pa.large_binary():
            array = array.cast(pa.large_binary())
        self.array: pa.LargeBinaryArray = array

    def __len__(self) -> int:
        return len(self.array)

    @overload
    def __getitem__(self, i: SupportsIndex) -> bytes: ...
    @overload
    def __getitem__(self, i: slice) -> list[bytes]: ...
    def __getitem__(self, i: SupportsIndex | slice) -> bytes | list[bytes]:
        if isinstance(i, slice):
            out: list[bytes] = self.array[i].to_pylist()
            return out
        value: bytes = self.array[i].as_py()
        return value

    def __iter__(self) -> Iterator[bytes]:
        items: list[bytes] = self.array.to_pylist()
        return iter(items)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Sequence) and not isinstance(other, (str, bytes)):
            return len(self) == len(other) and list(self) == list(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]


def json_payloads(frame: pl.DataFrame, raw: Sequence[str] = ()) -> PayloadArray:
    """Encode each row of ``frame`` as one JSON object, column-wise.

    Columns of integer, float, boolean or string type become fields of the same
    name; columns named in ``raw`` are string columns holding ready JSON (an
    object or array) inserted verbatim. Floats must be finite (JSON has no NaN;
    a null is written as ``null``); they are written shortest-round-trip, so
    parsing the text gives back the exact float64.

    Returns:
        the N payloads as a :class:`PayloadArray` (a sequence of ``bytes``).

    Raises:
        ValueError: a float column holds NaN or infinity.
    """
    floats = [n for n, d in frame.schema.items() if d.is_float() and n not in raw]
    if floats:
        bad = frame.select([(~pl.col(n).is_finite()).any() for n in floats]).row(0)
        if any(bad):
            raise ValueError(f"column {floats[bad.index(True)]!r} holds NaN or infinity")
    parts: list[pl.Expr] = []
    for i, (name, dtype) in enumerate(frame.schema.items()):
        key = ("{" if i == 0 else ",") + json.dumps(name) + ":"
        parts.append(pl.lit(key))
        col = pl.col(name)
        if name in raw:
            parts.append(col)
        elif dtype.is_float() or dtype.is_integer() or dtype == pl.Boolean:
            # polars writes numbers shortest-round-trip and booleans as true / false
            parts.append(col.cast(pl.Utf8).fill_null("null"))
        elif dtype == pl.Utf8:
            parts.append(_json_strings(frame[name], name))
        else:
            raise TypeError(f"column {name!r}: unsupported type {dtype}")
    if not parts:
        return PayloadArray(binary_array([b"{}"] * frame.height))
    parts.append(pl.lit("}"))
    text = frame.select(pl.concat_str(parts).alias("j")).to_series()
    return PayloadArray(text.to_arrow())


# Printable ASCII but the quote and the backslash: the characters json.dumps copies as they are.
_JSON_PLAIN = r"^[\x20\x21\x23-\x5b\x5d-\x7e]*$"
_JSON_PLAIN_BYTE = np.zeros(256, dtype=bool)  # the same set, byte by byte (UTF-8: ASCII only)
_JSON_PLAIN_BYTE[0x20:0x7F] = True
_JSON_PLAIN_BYTE[[ord('"'), ord("\\")]] = False


def _plain_strings(s: pl.Series) -> bool:
    """Whether no string of ``s`` holds a character that :data:`_JSON_PLAIN` excludes
    (one table lookup per byte of its Arrow data)."""
    arr = s.to_arrow()
    if isinstance(arr, pa.ChunkedArray):
        arr = arr.combine_chunks()
    data = arr.cast(pa.large_string()).buffers()[2]
    return data is None or bool(_JSON_PLAIN_BYTE[np.frombuffer(data, np.uint8)].all())


def _json_strings(s: pl.Series, name: str) -> pl.Expr:
    """The expression of column ``name`` (= ``s``) as the JSON literals ``json.dumps``
    writes (ASCII, escapes); a null is ``null``.

    A column of plain characters only (the usual case: one pass over its bytes) is
    quoted in the frame's own query; otherwise each string that is not plain (quotes,
    backslashes, control or non-ASCII characters) goes through ``json.dumps``.
    """
    if _plain_strings(s):
        return pl.concat_str([pl.lit('"'), pl.col(name), pl.lit('"')]).fill_null("null")
    plain = s.str.contains(_JSON_PLAIN).fill_null(True).to_numpy()
    out = pl.select(pl.concat_str([pl.lit('"'), pl.lit(s), pl.lit('"')])).to_series()
    escape = np.flatnonzero(~plain)
    out = out.scatter(escape, [json.dumps(v) for v in s.gather(escape).to_list()])
    return pl.lit(out.fill_null("null"))
