"""Chunk records of an MCAP file: decompressed and checked, their messages located.

The message records of a chunk are located from its Message Index records (outside the
chunk, not covered by its CRC: each located record is checked against the chunk's own
bytes) or by walking the chunk's records one by one.
"""

from __future__ import annotations

import io
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import numpy.typing as npt
import zstandard
from mcap.opcode import Opcode
from mcap.records import ChunkIndex

from morpinet_data.errors import InputFormatError
from morpinet_data.mcap.layout import (
    CHUNK_HEAD,
    INDEX_HEAD,
    MESSAGE_CHANNEL,
    MESSAGE_FIELDS,
    MESSAGE_HEAD,
    MESSAGE_PREFIX,
    RECORD_HEAD,
    UINT32,
    UINT64,
)

__all__ = ["chunk_body", "indexed_offsets", "message_runs", "walk_offsets"]


def chunk_body(path: Path, rec: bytes, offset: int) -> bytes:
    """The records of the Chunk record ``rec`` (at byte ``offset`` of the file),
    decompressed, their size and CRC checked.

    Raises:
        InputFormatError: no chunk there, or one whose records do not hold.
    """
    op, _, _, _, usize, crc = CHUNK_HEAD.unpack_from(rec, 0)
    if op != Opcode.CHUNK:
        raise InputFormatError(path, None, f"no chunk at offset {offset}")
    pos = CHUNK_HEAD.size
    (clen,) = UINT32.unpack_from(rec, pos)
    compression = rec[pos + UINT32.size : pos + UINT32.size + clen].decode()
    pos += UINT32.size + clen
    (dlen,) = UINT64.unpack_from(rec, pos)
    data = rec[pos + UINT64.size : pos + UINT64.size + dlen]
    if compression == "zstd" and zstandard.frame_content_size(data) >= 0:
        buf = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
    elif compression == "zstd":  # no size in the frame: grown as it decodes, not usize
        buf = zstandard.ZstdDecompressor().decompressobj().decompress(data)
    elif compression == "":
        buf = data
    else:
        import lz4.frame  # optional: only for files written by other tools

        try:
            buf = lz4.frame.decompress(data)
        except RuntimeError as exc:  # the lz4 binding's error for a damaged frame
            raise InputFormatError(
                path, None, f"chunk at offset {offset}: not a whole {compression} frame ({exc})"
            ) from None
    if len(buf) != usize:
        raise InputFormatError(
            path,
            None,
            f"chunk at offset {offset}: {len(buf)} bytes of records, its header says {usize}",
        )
    if crc and zlib.crc32(buf) != crc:
        raise InputFormatError(path, None, f"chunk at offset {offset}: CRC mismatch")
    return buf


def message_runs(
    arr: npt.NDArray[np.uint8], located: Mapping[int, npt.NDArray[np.int64]]
) -> tuple[npt.NDArray[np.int64], ...] | None:
    """Offsets, log times (ns, as the records give them), channel ids and record lengths
    of the located messages, in offset order; ``None`` unless each offset starts a whole
    message record of the chunk ``arr`` on the channel it was located for, and no two
    records overlap."""
    located = {c: o for c, o in located.items() if o.size}
    if not located:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty, empty
    offs_all = np.concatenate(list(located.values()))
    owner_all = np.concatenate([np.full(o.size, c, np.int64) for c, o in located.items()])
    order = np.argsort(offs_all, kind="stable")
    offs, owner = offs_all[order], owner_all[order]
    if offs[0] < 0 or offs[-1] > arr.size - MESSAGE_HEAD.itemsize:
        return None
    head = arr[offs[:, None] + np.arange(MESSAGE_PREFIX.itemsize)].copy()
    fields = head.view(MESSAGE_PREFIX).ravel()
    lens = fields["len"].astype(np.int64)  # a length of 2^63 or more turns negative: refused
    ok = (
        (fields["op"] == int(Opcode.MESSAGE)).all()
        and (lens >= MESSAGE_FIELDS).all()
        and (lens <= arr.size - RECORD_HEAD.size - offs).all()
        and (offs[:-1] + RECORD_HEAD.size + lens[:-1] <= offs[1:]).all()
        and (fields["ch"] == owner).all()
    )
    return (offs, fields["log"].astype(np.int64), owner, lens) if ok else None


def indexed_offsets(
    f: io.BufferedReader, index: ChunkIndex, channels: Iterable[int]
) -> dict[int, npt.NDArray[np.int64]] | None:
    """Channel -> offsets of its messages in the chunk, from the chunk's message indexes
    (None: the chunk has none, or one is not a message index of that channel)."""
    if not index.message_index_offsets:  # written without message indexes: walk the records
        return None
    want = [c for c in channels if c in index.message_index_offsets]
    out: dict[int, npt.NDArray[np.int64]] = {}
    for cid in want:
        f.seek(index.message_index_offsets[cid])
        op, _, ch, nbytes = INDEX_HEAD.unpack(f.read(INDEX_HEAD.size))
        if op != Opcode.MESSAGE_INDEX or ch != cid:
            return None
        pairs = np.frombuffer(f.read(nbytes), dtype="<u8").reshape(-1, 2)  # (log time, offset)
        out[cid] = pairs[:, 1].astype(np.int64)
    return out


def walk_offsets(buf: bytes, channels: Iterable[int]) -> dict[int, npt.NDArray[np.int64]]:
    """Channel -> offsets of its messages, walking the chunk's records one by one (each
    record's position follows from the one before)."""
    wanted = set(channels)
    found: dict[int, list[int]] = {c: [] for c in wanted}
    pos, end = 0, len(buf)
    head, channel = RECORD_HEAD.unpack_from, MESSAGE_CHANNEL.unpack_from
    msg = int(Opcode.MESSAGE)
    while pos < end:
        op, length = head(buf, pos)
        if op == msg:
            (ch,) = channel(buf, pos + RECORD_HEAD.size)
            if ch in wanted:
                found[ch].append(pos)
        pos += RECORD_HEAD.size + length
    return {c: np.asarray(o, np.int64) for c, o in found.items()}
