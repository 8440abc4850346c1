"""Arrow arrays from numpy arrays and bytes, built from their buffers.

``pa.array`` and ``pa.table`` first ask whether their input is a pandas object,
and that question imports pandas (about 0.2 s of the GIL, in whichever worker
thread asks first) wherever pandas is installed. These helpers build the same
arrays from the buffers themselves, so the stages never import pandas.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

__all__ = [
    "binary_array",
    "binary_from_offsets",
    "binary_offsets",
    "binary_values",
    "from_numpy",
    "repeat_string",
    "table",
    "to_numpy",
]

_TYPES: dict[np.dtype[np.generic], pa.DataType] = {
    np.dtype(np.int8): pa.int8(),
    np.dtype(np.int16): pa.int16(),
    np.dtype(np.int32): pa.int32(),
    np.dtype(np.int64): pa.int64(),
    np.dtype(np.uint8): pa.uint8(),
    np.dtype(np.uint16): pa.uint16(),
    np.dtype(np.uint32): pa.uint32(),
    np.dtype(np.uint64): pa.uint64(),
    np.dtype(np.float32): pa.float32(),
    np.dtype(np.float64): pa.float64(),
}


def _bits(flags: npt.NDArray[np.bool_]) -> pa.Buffer:
    return pa.py_buffer(np.packbits(flags, bitorder="little"))


def from_numpy(
    values: npt.NDArray[np.generic], mask: npt.NDArray[np.bool_] | None = None
) -> pa.Array:
    """The 1-D numpy array ``values`` as the Arrow array of the same type (what
    ``pa.array(values, mask=mask)`` gives): numeric dtypes share the buffer where
    ``values`` is contiguous; booleans are bit-packed. ``mask``: True where null.
    """
    a = np.ascontiguousarray(values)
    if a.ndim != 1:
        raise ValueError(f"expected a 1-D array, got shape {a.shape}")
    n = a.size
    validity = None
    nulls = 0
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        nulls = int(m.sum())
        if nulls:
            validity = _bits(~m)
    if a.dtype == np.bool_:
        return pa.Array.from_buffers(pa.bool_(), n, [validity, _bits(a)], null_count=nulls)
    try:
        typ = _TYPES[a.dtype.newbyteorder("=")]
    except KeyError:
        raise TypeError(f"unsupported dtype {a.dtype}") from None
    if not a.dtype.isnative:
        a = a.astype(a.dtype.newbyteorder("="))
    return pa.Array.from_buffers(typ, n, [validity, pa.py_buffer(a)], null_count=nulls)


def binary_array(items: Sequence[bytes | bytearray | memoryview]) -> pa.LargeBinaryArray:
    """``items`` as one Arrow ``large_binary`` array (offsets and one joined buffer)."""
    offsets = np.zeros(len(items) + 1, np.int64)
    np.cumsum([len(p) for p in items], out=offsets[1:])
    return binary_from_offsets(offsets, b"".join(items))


def binary_from_offsets(offsets: npt.NDArray[np.int64], data: Any) -> pa.LargeBinaryArray:
    """The ``large_binary`` array whose value ``i`` is ``data[offsets[i]:offsets[i + 1]]``
    (``offsets``: N + 1 non-decreasing byte offsets; ``data``: any buffer; no copy)."""
    out: pa.LargeBinaryArray = pa.Array.from_buffers(
        pa.large_binary(),
        len(offsets) - 1,
        [None, pa.py_buffer(np.asarray(offsets, np.int64)), pa.py_buffer(data)],
    )
    return out


def binary_offsets(values: pa.LargeBinaryArray) -> npt.NDArray[np.int64]:
    """The N + 1 byte offsets of a ``large_binary`` array's values (a view, its slice offset
    applied)."""
    return np.frombuffer(values.buffers()[1], np.int64, len(values) + 1, values.offset * 8)


def binary_values(values: pa.LargeBinaryArray) -> pa.Buffer:
    """The bytes of a ``large_binary`` array's values, one after another (a slice, no copy)."""
    off = binary_offsets(values)
    out: pa.Buffer = values.buffers()[2].slice(int(off[0]), int(off[-1] - off[0]))
    return out


def repeat_string(value: str, n: int) -> pa.StringArray:
    """``value`` ``n`` times, as an Arrow ``string`` array (``pa.repeat(pa.scalar(value), n)``)."""
    data = value.encode()
    one = pa.Array.from_buffers(
        pa.string(), 1, [None, pa.py_buffer(np.array([0, len(data)], np.int32)), pa.py_buffer(data)]
    )
    out: pa.StringArray = pa.repeat(one[0], n)
    return out


def table(columns: Sequence[pa.Array], schema: pa.Schema) -> pa.Table:
    """``columns`` (Arrow arrays, in ``schema``'s order) as a table of ``schema``.

    Raises:
        TypeError: a column's type is not its field's (nothing is cast).
    """
    if len(columns) != len(schema):
        raise TypeError(f"{len(columns)} columns for a schema of {len(schema)} fields")
    for col, f in zip(columns, schema, strict=True):
        if col.type != f.type:
            raise TypeError(f"column {f.name!r}: {col.type}, the schema says {f.type}")
    return pa.Table.from_arrays(list(columns), schema=schema)


def to_numpy(values: pa.Array | pa.ChunkedArray) -> npt.NDArray[Any]:
    """The values of a numeric Arrow array without nulls, as numpy: a read-only view
    of the buffer (one chunk), else the chunks concatenated."""
    dtype = next((d for d, t in _TYPES.items() if t == values.type), None)
    if dtype is None:
        raise TypeError(f"to_numpy: unsupported type {values.type}")
    if values.null_count:
        raise ValueError("to_numpy: the array holds nulls")
    if isinstance(values, pa.ChunkedArray):
        if values.num_chunks == 1:
            return to_numpy(values.chunk(0))
        return np.concatenate([np.zeros(0, dtype), *(to_numpy(c) for c in values.chunks)])
    return np.frombuffer(values.buffers()[1], dtype, len(values), values.offset * dtype.itemsize)
