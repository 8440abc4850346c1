"""Flat ROS 2 messages in CDR: the binary message encoding of the synced IMU channels.

An MCAP channel with message encoding ``cdr`` and a ``ros2msg`` schema (the ``.msg``
text) is what Foxglove, ``ros2 bag`` and the ``mcap-ros2-support`` decoders read as a
ROS 2 message. The messages written here are *flat*: fixed-size primitive fields only
(no strings, arrays or nested types), so every message of a channel has the same size
and layout, and a whole channel is encoded or decoded as one numpy structured array
(no Python object per message).

Layout (OMG CDR, as ROS 2 writes it): the 4-byte encapsulation header ``00 01 00 00``
(CDR, little endian), then each field in order, aligned to its own size counted from
the end of the header, little endian; no trailing padding.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "CDR_LE_HEADER",
    "FlatMessage",
    "decode_flat",
    "encode_flat",
    "parse_flat_msg",
]

CDR_LE_HEADER = b"\x00\x01\x00\x00"  # encapsulation: CDR, little endian, no options
_HEADER_WORD = np.frombuffer(CDR_LE_HEADER, "<u4")[0]  # the header as its u4 field reads it

# ROS 2 primitive type -> numpy little-endian dtype (char and byte are 8-bit).
_PRIMITIVES = {
    "bool": "?",
    "byte": "u1",
    "char": "u1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float32": "<f4",
    "float64": "<f8",
}
_HEADER_FIELD = "_encapsulation"
# A ROS 2 field name: lower case, a letter first, no double or trailing underscore.
_NAME = re.compile(r"(?!.*__)(?!.*_\Z)[a-z][a-z0-9_]*\Z")


class FlatMessage:
    """A flat ROS 2 message type: its fields and their CDR layout.

    Attributes:
        fields: ``(name, ROS 2 type)`` of each field, in order.
        dtype: the numpy structured dtype of one serialized message, header
            included (the 4-byte ``_encapsulation`` field, a name no ROS field can
            have, then the fields at their CDR offsets); ``dtype.itemsize`` is the
            size of every message.
    """

    def __init__(self, fields: Sequence[tuple[str, str]]) -> None:
        self.fields = list(fields)
        names, formats, offsets = [_HEADER_FIELD], ["<u4"], [0]
        pos = 0  # counted from the end of the encapsulation header
        for name, kind in self.fields:
            dt = np.dtype(_PRIMITIVES[kind])
            pos += -pos % dt.itemsize
            names.append(name)
            formats.append(dt.str)
            offsets.append(len(CDR_LE_HEADER) + pos)
            pos += dt.itemsize
        self.dtype = np.dtype(
            {
                "names": names,
                "formats": formats,
                "offsets": offsets,
                "itemsize": len(CDR_LE_HEADER) + pos,
            }
        )

    @property
    def names(self) -> list[str]:
        """The field names, in order."""
        return [n for n, _ in self.fields]

    def decode_one(self, data: bytes) -> dict[str, Any]:
        """One serialized message as field name -> Python value (for streaming readers).

        Raises:
            ValueError: not ``dtype.itemsize`` bytes, or not the little-endian CDR header.
        """
        if len(data) != self.dtype.itemsize:
            raise ValueError(
                f"a message of {len(data)} bytes; this flat type serializes to "
                f"{self.dtype.itemsize}"
            )
        return {name: v[0].item() for name, v in decode_flat(self, data).items()}


def parse_flat_msg(text: str) -> FlatMessage:
    """The flat message type defined by ``.msg`` text (a ROS 2 ``ros2msg`` schema).

    Comments (``#``), blank lines and constants (``TYPE NAME=VALUE``) are skipped;
    each other line is ``TYPE NAME`` with an optional default value.

    Raises:
        ValueError: a field that is not a primitive scalar (string, array, nested
            message), a bad field name, a repeated name, or no field at all; the
            message names the line.
    """
    fields: list[tuple[str, str]] = []
    for no, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split(None, 2)
        if len(parts) < 2:
            raise ValueError(f"line {no}: expected 'TYPE NAME', got {raw.strip()!r}")
        kind, name = parts[0], parts[1]
        if "=" in name or (len(parts) == 3 and parts[2].startswith("=")):
            continue  # a constant: not part of the serialized message
        if kind not in _PRIMITIVES:
            raise ValueError(
                f"line {no}: field {name!r} has type {kind!r}; a flat message holds only "
                f"primitive scalars ({', '.join(_PRIMITIVES)})"
            )
        if not _NAME.match(name):
            raise ValueError(f"line {no}: bad field name {name!r}")
        if name in {n for n, _ in fields}:
            raise ValueError(f"line {no}: field {name!r} defined twice")
        fields.append((name, kind))
    if not fields:
        raise ValueError("no field defined")
    return FlatMessage(fields)


def encode_flat(msg: FlatMessage, columns: Mapping[str, npt.ArrayLike]) -> npt.NDArray[np.uint8]:
    """``columns`` (field name -> (N,) values) as N serialized messages, concatenated:
    (N * ``msg.dtype.itemsize``,) bytes. Values are cast to each field's type.

    Raises:
        ValueError: a field missing from ``columns``, or columns of different lengths.
    """
    missing = [n for n in msg.names if n not in columns]
    if missing:
        raise ValueError(f"no values for field(s) {missing}")
    sizes = {np.shape(columns[n])[0] for n in msg.names}
    if len(sizes) != 1:
        raise ValueError(f"fields of different lengths {sorted(sizes)}")
    out = np.zeros(sizes.pop(), msg.dtype)  # padding bytes stay zero
    out[_HEADER_FIELD] = _HEADER_WORD
    for name in msg.names:
        out[name] = columns[name]
    return out.view(np.uint8)


def decode_flat(msg: FlatMessage, data: bytes | npt.NDArray[np.uint8]) -> dict[str, np.ndarray]:
    """N serialized messages, concatenated, as field name -> (N,) values (copies).

    Raises:
        ValueError: ``data`` is not a whole number of messages, or a message does not
            start with the little-endian CDR header.
    """
    buf = np.frombuffer(data, np.uint8)
    size = msg.dtype.itemsize
    if buf.size % size:
        raise ValueError(f"{buf.size} bytes are not whole {size}-byte messages")
    rows = buf.view(msg.dtype)
    bad = np.flatnonzero(rows[_HEADER_FIELD] != _HEADER_WORD)
    if bad.size:
        head = buf[int(bad[0]) * size : int(bad[0]) * size + 4].tobytes()
        raise ValueError(
            f"message {int(bad[0])}: encapsulation header {head.hex(' ')}, expected "
            f"{CDR_LE_HEADER.hex(' ')} (CDR, little endian)"
        )
    return {name: rows[name].copy() for name in msg.names}
