"""MCAP writing: whole channels at once, merged into log-time order, chunked in bulk.

The writer takes whole channels at once (numpy log times plus pre-encoded payloads:
JSON, or flat ROS 2 messages in CDR, see :mod:`morpinet_data.mcap.cdr`), merges them into
log-time order with a stable merge (ties keep channel order, so output is
byte-identical for identical input), and packs chunks in bulk:
each chunk's message records are framed column-wise when it is packed (its 31-byte
headers as a numpy structured array, interleaved with its payloads by one Arrow
gather, no Python object per message; the process holds a few chunks' records, not
the file's), the message indexes come from numpy arrays,
and the chunks are framed and compressed in threads (each on its own, so the bytes
do not depend on the thread count). Every non-message record is written with the ``mcap`` package's
own record classes, so the file layout follows the reference implementation.
Chunks are zstd-compressed with CRCs; the data section CRC and summary CRC are set,
and :func:`~morpinet_data.mcap.reader.read_mcap` checks both (the metadata has no CRC of
its own). The binary record layouts are named in :mod:`morpinet_data.mcap.layout`.

Writes are atomic: the file is written to a temporary sibling and renamed into
place only when complete, so a failed run leaves nothing behind.

JSON payloads are built column-wise with polars (:func:`json_payloads`): floats are

The payloads come encoded (:mod:`morpinet_data.mcap.payloads`: JSON built column-wise;
:mod:`morpinet_data.mcap.cdr`: flat ROS 2 messages).
"""

from __future__ import annotations

import hashlib
import io
import zlib
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from morpinet_data import __version__
from morpinet_data.core.arrow import (
    binary_array,
    binary_from_offsets,
    binary_offsets,
    binary_values,
    from_numpy,
)
from morpinet_data.core.atomic import atomic_output
from morpinet_data.core.cpus import usable_cpus
from morpinet_data.mcap.layout import (
    CHUNK_HEAD,
    DATA_END_HEAD,
    FOOTER_FIELDS,
    FOOTER_PREFIX,
    INDEX_FIELDS,
    INDEX_HEAD,
    MAGIC,
    MESSAGE_FIELDS,
    MESSAGE_HEAD,
    RECORD_HEAD,
    UINT64,
    ZSTD_FIELD,
)
from morpinet_data.mcap.names import MESSAGE_ENCODING, SCHEMA_ENCODING
from morpinet_data.mcap.payloads import PayloadArray

__all__ = ["LIBRARY", "ChannelStream", "write_mcap"]

LIBRARY = f"morpinet-data {__version__}"
PROFILE = ""
_DEFAULT_CHUNK_BYTES = 1 << 20
_COMPRESS_THREADS = 4  # at most; fewer where the process may use fewer cores


@dataclass(frozen=True)
class ChannelStream:
    """One channel's messages, ready to write.

    Attributes:
        topic: MCAP topic, e.g. ``/imu/4``.
        schema_name: schema name, e.g. ``morpinet.RawImu``.
        schema: the schema document (bytes) stored in the file: a JSON Schema, or
            the ``.msg`` text of a ROS 2 message.
        log_time_ns: int64 array (N,), nanoseconds on the clock the channel
            metadata names; must be non-decreasing and non-negative.
        payloads: N encoded messages.
        metadata: channel metadata (string to string), e.g. ``{"clock": "utc"}``.
        schema_encoding: ``jsonschema`` (default) or ``ros2msg``.
        message_encoding: ``json`` (default) or ``cdr`` (ROS 2 messages, see
            :mod:`morpinet_data.mcap.cdr`).
    """

    topic: str
    schema_name: str
    schema: bytes
    log_time_ns: npt.NDArray[np.int64]
    payloads: Sequence[bytes]
    metadata: Mapping[str, str] = field(default_factory=dict)
    schema_encoding: str = SCHEMA_ENCODING
    message_encoding: str = MESSAGE_ENCODING

    def __post_init__(self) -> None:
        n = len(self.payloads)
        if self.log_time_ns.shape != (n,):
            raise ValueError(
                f"{self.topic}: {self.log_time_ns.shape[0]} log times for {n} payloads"
            )
        if n and (self.log_time_ns[0] < 0 or np.any(np.diff(self.log_time_ns) < 0)):
            raise ValueError(f"{self.topic}: log times must be non-negative and sorted")


def _record(builder: RecordBuilder, rec: McapRecord) -> bytes:
    rec.write(builder)
    out: bytes = builder.end()  # type: ignore[no-untyped-call]
    return out


def _payload_array(payloads: Sequence[bytes]) -> pa.LargeBinaryArray:
    if isinstance(payloads, PayloadArray):
        return payloads.array
    items = list(payloads)
    bad = next((p for p in items if not isinstance(p, bytes | bytearray | memoryview)), None)
    if bad is not None:
        raise TypeError(f"payloads must be bytes, got {type(bad).__name__}")
    return binary_array(items)


class _Messages:
    """Every message record of the file in write order, framed one chunk at a time.

    The payloads stay in their channels' Arrow arrays; a chunk's records are
    gathered from them only when the chunk is packed (:meth:`body`), so the
    process holds a chunk's worth of framed records, not the whole file's (fresh
    memory is the dearest part of a write on the reference machine: the kernel
    zeroes every new page).

    Attributes:
        order: (N,) the channel-order index of each message, in write order.
        times, chan_ids, seqs: (N,) log time (ns), channel id (1-based) and
            sequence number of each message, in channel order.
        sizes: (N,) payload bytes of each message, in write order.
    """

    def __init__(
        self,
        channels: Sequence[ChannelStream],
        order: npt.NDArray[np.int64],
        times: npt.NDArray[np.int64],
        chan_ids: npt.NDArray[np.int64],
        seqs: npt.NDArray[np.int64],
    ) -> None:
        self.arrays = [_payload_array(ch.payloads) for ch in channels]
        counts = np.array([len(a) for a in self.arrays], np.int64)
        # The channel-order index of each channel's first message.
        self.base: npt.NDArray[np.int64] = np.cumsum(counts) - counts
        self.order, self.times, self.chan_ids, self.seqs = order, times, chan_ids, seqs
        sizes = [np.diff(binary_offsets(a)) for a in self.arrays if len(a)]
        self.sizes: npt.NDArray[np.int64] = (
            np.concatenate(sizes)[order] if sizes else np.zeros(0, np.int64)
        )

    def body(self, a: int, b: int) -> pa.Buffer:
        """The records of messages ``a:b`` (write order), concatenated: one chunk's body."""
        idx = self.order[a:b]
        ch = self.chan_ids[idx] - 1
        local = idx - self.base[ch]
        n = idx.size
        # A channel's messages in a chunk are one run of its array (its log times are
        # sorted and the merge is stable): one slice per channel. The records are then
        # one gather from [headers, slice, slice, ...]: header i, then its payload, for
        # each message in order (each byte copied once; no concatenation or join).
        pieces: list[pa.Array] = []
        gather = np.empty(2 * n, np.int64)
        gather[0::2] = np.arange(n)
        start = n  # the slices follow the n headers
        for c in np.unique(ch).tolist():
            sel = ch == c
            lo, hi = int(local[sel].min()), int(local[sel].max()) + 1
            pieces.append(self.arrays[c].slice(lo, hi - lo))
            gather[1::2][sel] = start + local[sel] - lo
            start += hi - lo
        head = np.empty(n, MESSAGE_HEAD)
        head["op"] = int(Opcode.MESSAGE)
        head["len"] = self.sizes[a:b] + MESSAGE_FIELDS
        head["ch"] = self.chan_ids[idx]
        head["seq"] = self.seqs[idx]
        head["log"] = self.times[idx]
        head["pub"] = head["log"]
        size = MESSAGE_HEAD.itemsize
        heads = binary_from_offsets(np.arange(0, (n + 1) * size, size), head.view(np.uint8))
        records = pa.chunked_array([heads, *pieces]).take(from_numpy(gather))
        return binary_values(
            records.combine_chunks() if records.num_chunks != 1 else records.chunk(0)
        )


def _packed_chunks(
    messages: _Messages,
    starts: Sequence[int],
    ends: Sequence[int],
    compress_threads: int | None = None,
    zstd_level: int = 1,
) -> Iterator[tuple[bytes, int, int]]:
    """(zstd frame, CRC32 and size of the body) of each chunk, in order, framed and
    compressed in threads (Arrow's gather, zstd and crc32 release the GIL):
    ``compress_threads`` of them (default: up to 4, as many as the process may use;
    1: in the calling thread).

    Each chunk is compressed on its own, so the bytes do not depend on the number
    of threads: the output stays deterministic. Level 1 (the default) with a
    4096-entry match table (``hash_log`` 12, level 1's is 14): on JSON chunks 13-15%
    less CPU and 0-1% smaller frames (the table stays in the L1/L2 cache); a
    negative ``zstd_level`` is one of zstd's fast levels as they are. Decoding is
    unaffected. The threads run at most a few chunks ahead of the writer.
    """
    params = (
        zstandard.ZstdCompressionParameters.from_level(zstd_level, hash_log=12)
        if zstd_level >= 1
        else zstandard.ZstdCompressionParameters.from_level(zstd_level)
    )

    def one(ab: tuple[int, int]) -> tuple[bytes, int, int]:
        body = messages.body(*ab)
        out: bytes = zstandard.ZstdCompressor(compression_params=params).compress(body)
        return out, zlib.crc32(body), body.size

    jobs = list(zip(starts, ends, strict=True))
    threads = min(len(jobs), compress_threads or usable_cpus(_COMPRESS_THREADS))
    if threads <= 1:
        yield from map(one, jobs)
        return
    with ThreadPoolExecutor(max_workers=threads) as pool:
        ahead: deque[Future[tuple[bytes, int, int]]] = deque()
        for ab in jobs:
            ahead.append(pool.submit(one, ab))
            if len(ahead) > 2 * threads:
                yield ahead.popleft().result()
        while ahead:
            yield ahead.popleft().result()


def write_mcap(
    path: Path,
    channels: Sequence[ChannelStream],
    metadata: Sequence[tuple[str, Mapping[str, str]]] = (),
    chunk_bytes: int = _DEFAULT_CHUNK_BYTES,
    compress_threads: int | None = None,
    zstd_level: int = 1,
) -> str:
    """Write ``channels`` and ``metadata`` records to ``path`` atomically.

    Messages of all channels are merged into log-time order (stable: equal times
    keep the order of ``channels``); each message's sequence number is its index
    in its channel. Output is deterministic: the same input gives the same bytes,
    whatever ``compress_threads`` (threads compressing the chunks; default up to 4,
    as many as the process may use; 1 for a caller that already runs one writer per
    core, where more threads would only take turns). ``zstd_level``: the chunks'
    compression level (1; negative: zstd's fast levels, see :func:`_packed_chunks`).

    Returns:
        the hex sha256 of the file's bytes, hashed as they are written (no re-read).
    """
    with atomic_output(path) as f:
        hashed = _HashingWriter(f)
        _write_stream(hashed, channels, metadata, chunk_bytes, compress_threads, zstd_level)
    return hashed.sha256.hexdigest()


class _HashingWriter:
    """A file's ``write`` that also feeds every byte to a sha256."""

    __slots__ = ("f", "sha256")

    def __init__(self, f: io.BufferedWriter) -> None:
        self.f = f
        self.sha256 = hashlib.sha256()

    def write(self, data: bytes) -> int:
        self.sha256.update(data)
        return self.f.write(data)


class _Sink:
    """The file being written: every byte goes through :meth:`emit`, which keeps the
    position and the CRC of the data section written so far."""

    __slots__ = ("crc", "f", "pos")

    def __init__(self, f: _HashingWriter) -> None:
        self.f = f
        self.crc = 0
        self.pos = 0

    def emit(self, data: bytes, in_data_section: bool = True) -> None:
        self.f.write(data)
        if in_data_section:
            self.crc = zlib.crc32(data, self.crc)
        self.pos += len(data)


def _schemas_and_channels(channels: Sequence[ChannelStream]) -> tuple[list[Schema], list[Channel]]:
    """One Schema record per distinct (name, encoding, document): channels of one type
    share it; the same name with another document gets a record of its own."""
    schema_ids: dict[tuple[str, str, bytes], int] = {}
    schemas: list[Schema] = []
    chans: list[Channel] = []
    for ch in channels:
        key = (ch.schema_name, ch.schema_encoding, bytes(ch.schema))
        if key not in schema_ids:
            sid = len(schemas) + 1
            schema_ids[key] = sid
            schemas.append(
                Schema(id=sid, name=ch.schema_name, encoding=ch.schema_encoding, data=ch.schema)
            )
        chans.append(
            Channel(
                id=len(chans) + 1,
                topic=ch.topic,
                message_encoding=ch.message_encoding,
                schema_id=schema_ids[key],
                metadata=dict(ch.metadata),
            )
        )
    return schemas, chans


@dataclass(frozen=True)
class _Order:
    """Every message of the file merged into log-time order (a stable merge of sorted runs).

    Attributes:
        counts: messages per channel, in channel order.
        times, chan_ids, seqs: (N,) log time (ns), channel id (1-based) and sequence
            number of each message, in channel order.
        order: (N,) the channel-order index of each message, in write order.
    """

    counts: list[int]
    times: npt.NDArray[np.int64]
    chan_ids: npt.NDArray[np.int64]
    seqs: npt.NDArray[np.int64]
    order: npt.NDArray[np.int64]

    @classmethod
    def of(cls, channels: Sequence[ChannelStream]) -> _Order:
        counts = [len(ch.payloads) for ch in channels]
        times = (
            np.concatenate([ch.log_time_ns for ch in channels]).astype(np.int64)
            if channels
            else np.zeros(0, np.int64)
        )
        chan_ids = np.repeat(np.arange(1, len(channels) + 1, dtype=np.int64), counts)
        seqs = (
            np.concatenate([np.arange(c, dtype=np.int64) for c in counts]) if channels else chan_ids
        )
        return cls(counts, times, chan_ids, seqs, np.argsort(times, kind="stable"))


def _chunk_bounds(
    sizes: npt.NDArray[np.int64], chunk_bytes: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """(first, end) message (write order) of each chunk: a new chunk starts whenever the
    running size of the message records passes ``chunk_bytes``."""
    total = sizes.size
    rec_len = sizes + MESSAGE_HEAD.itemsize
    chunk_no = (np.cumsum(rec_len) - rec_len) // max(chunk_bytes, 1)
    bounds = np.flatnonzero(np.diff(chunk_no)) + 1
    starts = np.concatenate([[0], bounds]) if total else np.zeros(0, np.int64)
    ends = np.concatenate([bounds, [total]]) if total else np.zeros(0, np.int64)
    return starts, ends


def _write_chunk(
    out: _Sink,
    msgs: _Order,
    sizes: npt.NDArray[np.int64],
    a: int,
    b: int,
    packed: tuple[bytes, int, int],
) -> ChunkIndex:
    """Write messages ``a:b`` (write order) as one Chunk record and its Message Index
    records; return its Chunk Index."""
    compressed, body_crc, body_size = packed
    idx = msgs.order[a:b]
    t_chunk = msgs.times[idx]
    t_min, t_max = int(t_chunk.min()), int(t_chunk.max())
    c_chunk = msgs.chan_ids[idx]
    rec_len = sizes[a:b] + MESSAGE_HEAD.itemsize
    offsets = np.cumsum(rec_len) - rec_len
    chunk_start = out.pos
    # The Chunk record as the mcap package frames it (start, end, uncompressed
    # size and CRC, compression, records), its zstd frame written as it is.
    fields = CHUNK_HEAD.size - RECORD_HEAD.size + len(ZSTD_FIELD) + UINT64.size
    out.emit(
        CHUNK_HEAD.pack(
            int(Opcode.CHUNK), fields + len(compressed), t_min, t_max, body_size, body_crc
        )
        + ZSTD_FIELD
        + UINT64.pack(len(compressed))
    )
    out.emit(compressed)
    chunk_len = out.pos - chunk_start
    index_offsets: dict[int, int] = {}
    index_start = out.pos
    for cid in np.unique(c_chunk).tolist():
        sel = c_chunk == cid
        pairs = np.empty((int(sel.sum()), 2), dtype="<u8")
        pairs[:, 0] = t_chunk[sel]
        pairs[:, 1] = offsets[sel]
        blob = pairs.tobytes()
        index_offsets[cid] = out.pos
        out.emit(
            INDEX_HEAD.pack(int(Opcode.MESSAGE_INDEX), INDEX_FIELDS + len(blob), cid, len(blob))
            + blob
        )
    return ChunkIndex(
        message_start_time=t_min,
        message_end_time=t_max,
        chunk_start_offset=chunk_start,
        chunk_length=chunk_len,
        message_index_offsets=index_offsets,
        message_index_length=out.pos - index_start,
        compression="zstd",
        compressed_size=len(compressed),
        uncompressed_size=body_size,
    )


def _write_summary(
    out: _Sink,
    rb: RecordBuilder,
    schemas: Sequence[Schema],
    chans: Sequence[Channel],
    msgs: _Order,
    chunk_indexes: Sequence[ChunkIndex],
    metadata_indexes: Sequence[MetadataIndex],
) -> None:
    """The summary section (its groups and their Summary Offsets), the Footer and the magic."""
    summary_start = out.pos
    total = int(msgs.times.size)
    groups: list[tuple[Opcode, bytes]] = [
        (Opcode.SCHEMA, b"".join(_record(rb, s) for s in schemas)),
        (Opcode.CHANNEL, b"".join(_record(rb, c) for c in chans)),
        (
            Opcode.STATISTICS,
            _record(
                rb,
                Statistics(
                    message_count=total,
                    schema_count=len(schemas),
                    channel_count=len(chans),
                    attachment_count=0,
                    metadata_count=len(metadata_indexes),
                    chunk_count=len(chunk_indexes),
                    message_start_time=int(msgs.times.min()) if total else 0,
                    message_end_time=int(msgs.times.max()) if total else 0,
                    channel_message_counts={i + 1: c for i, c in enumerate(msgs.counts) if c},
                ),
            ),
        ),
        (Opcode.CHUNK_INDEX, b"".join(_record(rb, c) for c in chunk_indexes)),
        (Opcode.METADATA_INDEX, b"".join(_record(rb, m) for m in metadata_indexes)),
    ]
    summary = bytearray()
    offsets_rec: list[SummaryOffset] = []
    for opcode, blob in groups:
        if blob:
            offsets_rec.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + len(summary),
                    group_length=len(blob),
                )
            )
            summary += blob
    summary_offset_start = summary_start + len(summary)
    for so in offsets_rec:
        summary += _record(rb, so)
    summary_crc = zlib.crc32(bytes(summary))
    summary_crc = zlib.crc32(
        FOOTER_PREFIX.pack(int(Opcode.FOOTER), FOOTER_FIELDS, summary_start, summary_offset_start),
        summary_crc,
    )
    out.emit(bytes(summary), in_data_section=False)
    out.emit(
        _record(
            rb,
            Footer(
                summary_start=summary_start,
                summary_offset_start=summary_offset_start,
                summary_crc=summary_crc,
            ),
        ),
        in_data_section=False,
    )
    out.emit(MAGIC, in_data_section=False)


def _write_stream(
    f: _HashingWriter,
    channels: Sequence[ChannelStream],
    metadata: Sequence[tuple[str, Mapping[str, str]]],
    chunk_bytes: int,
    compress_threads: int | None = None,
    zstd_level: int = 1,
) -> None:
    """The whole file: magic, header, schemas and channels, the chunks with their message
    indexes, the metadata, the data end, then the summary and footer."""
    rb = RecordBuilder()
    out = _Sink(f)
    out.emit(MAGIC)
    out.emit(_record(rb, Header(profile=PROFILE, library=LIBRARY)))
    schemas, chans = _schemas_and_channels(channels)
    for rec in (*schemas, *chans):
        out.emit(_record(rb, rec))

    msgs = _Order.of(channels)
    # The message records, framed column-wise chunk by chunk (the 31-byte headers
    # as a numpy structured array, joined to the payloads gathered from their
    # channels' Arrow arrays: no Python object per message).
    messages = _Messages(channels, msgs.order, msgs.times, msgs.chan_ids, msgs.seqs)
    starts, ends = _chunk_bounds(messages.sizes, chunk_bytes)
    packed = _packed_chunks(messages, starts.tolist(), ends.tolist(), compress_threads, zstd_level)
    chunk_indexes = [
        _write_chunk(out, msgs, messages.sizes, a, b, p)
        for a, b, p in zip(starts.tolist(), ends.tolist(), packed, strict=True)
    ]

    metadata_indexes: list[MetadataIndex] = []
    for name, data in metadata:
        start = out.pos
        out.emit(_record(rb, Metadata(name=name, metadata=dict(data))))
        metadata_indexes.append(MetadataIndex(offset=start, length=out.pos - start, name=name))

    data_end = _record(rb, DataEnd(data_section_crc=out.crc))
    assert len(data_end) == DATA_END_HEAD.size
    out.emit(data_end, in_data_section=False)
    _write_summary(out, rb, schemas, chans, msgs, chunk_indexes, metadata_indexes)
