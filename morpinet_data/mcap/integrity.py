"""The data section of an MCAP file against the CRC in its DataEnd record.

The metadata records, the header and the data section's schema and channel records have
no CRC of their own (chunks and the summary do): this check is what catches a changed
byte in them.
"""

from __future__ import annotations

import io
import zlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import numpy.typing as npt
from mcap.opcode import Opcode

from morpinet_data.errors import InputFormatError
from morpinet_data.mcap.chunks import chunk_body, message_runs, walk_offsets
from morpinet_data.mcap.layout import (
    DATA_END_HEAD,
    FOOTER_FIELDS,
    FOOTER_HEAD,
    INDEX_FIELDS,
    INDEX_HEAD,
    MAGIC,
    MESSAGE_CHANNEL,
    RECORD_HEAD,
)

__all__ = ["check_data_section"]

_CRC_BLOCK = 1 << 22


def _data_section_end(f: io.BufferedReader, size: int) -> tuple[int, int] | None:
    """(offset of the DataEnd record, its data section CRC), located from the Footer's
    summary start; None where that is not a DataEnd record of 4 bytes (no summary, or a
    layout of another writer: nothing to check against)."""
    if size < len(MAGIC) + FOOTER_HEAD.size:
        return None
    f.seek(size - len(MAGIC) - FOOTER_HEAD.size)
    op, length, summary_start, _, _ = FOOTER_HEAD.unpack(f.read(FOOTER_HEAD.size))
    end = summary_start - DATA_END_HEAD.size
    if op != Opcode.FOOTER or length != FOOTER_FIELDS or not len(MAGIC) <= end <= size:
        return None
    f.seek(end)
    head = f.read(DATA_END_HEAD.size)
    if len(head) != DATA_END_HEAD.size:
        return None
    op, length, crc = DATA_END_HEAD.unpack(head)
    return (end, crc) if op == Opcode.DATA_END and length == 4 else None


def check_data_section(
    path: Path, f: io.BufferedReader, size: int, channels: Iterable[int]
) -> None:
    """Every byte of the data section against the DataEnd record's CRC, when its writer
    set one (the leading magic included, as the reference writer and stream reader take
    it).

    The metadata records, the header and the data section's schema and channel records
    have no CRC of their own (chunks and the summary do): this is what catches a
    changed byte in them. A mismatch that the chunks' message indexes alone explain
    (the CRC holds with each rebuilt from its chunk's records, every chunk whole) is no
    error: the reader checks what an index locates and walks the chunk where it does
    not hold (``channels``: the file's channel ids, whose indexes are rebuilt).

    Raises:
        InputFormatError: the data section does not match its CRC.
    """
    found = _data_section_end(f, size)
    if found is None or found[1] == 0:  # 0: the writer computed no CRC
        return
    end, want = found
    block = memoryview(bytearray(min(end, _CRC_BLOCK)))
    f.seek(0)
    crc, left = 0, end
    while left:
        n = f.readinto(block[: min(left, len(block))])
        if not n:
            break
        crc, left = zlib.crc32(block[:n], crc), left - n
    if crc == want or _indexes_explain(path, f, end, want, channels):
        return
    raise InputFormatError(
        path,
        None,
        "data section CRC mismatch: a record outside the chunks (metadata, header, schema "
        "or channel) is damaged",
    )


def _indexes_explain(
    path: Path, f: io.BufferedReader, end: int, want: int, channels: Iterable[int]
) -> bool:
    """Whether the data section's CRC is ``want`` with each Message Index record rebuilt
    from the records of the chunk before it (each chunk decompressed and checked: a
    damaged chunk raises its own error; its records walked once for all ``channels``).
    False where the records cannot be walked."""
    f.seek(0)
    data = f.read(end)
    crc, pos = zlib.crc32(data[: len(MAGIC)]), len(MAGIC)
    body: bytes | None = None
    located: dict[int, npt.NDArray[np.int64]] = {}
    while pos < end:
        if pos + RECORD_HEAD.size > end:
            return False
        op, length = RECORD_HEAD.unpack_from(data, pos)
        stop = pos + RECORD_HEAD.size + length
        if stop > end:
            return False
        rec = data[pos:stop]
        if op == Opcode.CHUNK:
            body = chunk_body(path, rec, pos)
            located = walk_offsets(body, channels)
        elif op == Opcode.MESSAGE_INDEX and body is not None and length >= INDEX_FIELDS:
            (channel,) = MESSAGE_CHANNEL.unpack_from(rec, RECORD_HEAD.size)
            none = np.zeros(0, np.int64)  # a channel with no message in the chunk
            rec = _message_index(body, channel, located.get(channel, none)) or rec
        crc, pos = zlib.crc32(rec, crc), stop
    return crc == want


def _message_index(body: bytes, channel: int, offsets: npt.NDArray[np.int64]) -> bytes | None:
    """The Message Index record of ``channel`` for the chunk records ``body``: (log time,
    offset) of each of its messages (at ``offsets``, in record order); None where those
    are not its whole message records."""
    found = message_runs(np.frombuffer(body, np.uint8), {channel: offsets})
    if found is None:
        return None
    offs, times, _, _ = found
    blob = np.column_stack([times, offs]).astype("<u8").tobytes()
    return (
        INDEX_HEAD.pack(int(Opcode.MESSAGE_INDEX), INDEX_FIELDS + len(blob), channel, len(blob))
        + blob
    )
