"""MCAP writing and reading for the raw and synced contracts.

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
and :func:`read_mcap` checks both (the metadata has no CRC of its own).

Writes are atomic: the file is written to a temporary sibling and renamed into
place only when complete, so a failed run leaves nothing behind.

JSON payloads are built column-wise with polars (:func:`json_payloads`): floats are
printed shortest-round-trip, so reading a message back gives the exact float64. The
reader parses JSON channels in bulk with polars and decodes CDR channels of a flat
type as one numpy view of their fixed-size records (the type from the channel's
``ros2msg`` schema).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import polars as pl
import pyarrow as pa
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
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
from morpinet_data.core.atomic import atomic_output  # re-exported: the writers' atomic file
from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.mcap.cdr import FlatMessage, decode_flat, parse_flat_msg
from morpinet_data.scale.engine import usable_cpus

__all__ = [
    "CDR_ENCODING",
    "IMU_TOPIC_PREFIX",
    "LIBRARY",
    "MESSAGE_ENCODING",
    "ROS2MSG_ENCODING",
    "SCHEMA_ENCODING",
    "TOPIC_RTK_FIX",
    "TOPIC_RTK_NED",
    "TOPIC_RTK_STATUS",
    "ChannelStream",
    "McapContents",
    "PayloadArray",
    "atomic_output",
    "flat_type",
    "imu_topic",
    "json_payloads",
    "read_mcap",
    "read_metadata",
    "read_topic_frame",
    "read_topic_frames",
    "write_mcap",
]

# One place for topic names and encodings (DESIGN style rule 5).
IMU_TOPIC_PREFIX = "/imu/"
TOPIC_RTK_FIX = "/rtk/fix"
TOPIC_RTK_STATUS = "/rtk/status"
TOPIC_RTK_NED = "/rtk/ned"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
CDR_ENCODING = "cdr"  # ROS 2 messages (flat ones: morpinet_data.mcap.cdr), schema encoding ros2msg
ROS2MSG_ENCODING = "ros2msg"
LIBRARY = f"morpinet-data {__version__}"
PROFILE = ""

_MAGIC = b"\x89MCAP0\r\n"
_DEFAULT_CHUNK_BYTES = 1 << 20
_COMPRESS_THREADS = 4  # at most; fewer where the process may use fewer cores
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, crc
_ZSTD_FIELD = struct.pack("<I", 4) + b"zstd"  # a Chunk record's compression string
_REC_HEAD = struct.Struct("<BQ")  # every record: opcode, length
_MSG_CHANNEL = struct.Struct("<H")  # a message record's channel id, after its 9-byte prefix


def imu_topic(imu_id: str) -> str:
    """Topic of one IMU's channel, e.g. ``/imu/4``."""
    return f"{IMU_TOPIC_PREFIX}{imu_id}"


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


class PayloadArray(Sequence[bytes]):
    """Encoded messages held in one Arrow ``large_binary`` array.

    A :class:`Sequence` of ``bytes`` for every caller, without one Python object
    per message: the writer gathers and frames the messages in bulk from the
    Arrow buffers (see :func:`_write_stream`).
    """

    __slots__ = ("array",)

    def __init__(self, array: pa.Array) -> None:
        if array.type != pa.large_binary():
            array = array.cast(pa.large_binary())
        self.array: pa.LargeBinaryArray = array

    def __len__(self) -> int:
        return len(self.array)

    def __getitem__(self, i: Any) -> Any:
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


def _record(builder: RecordBuilder, rec: Any) -> bytes:
    rec.write(builder)
    out: bytes = builder.end()  # type: ignore[no-untyped-call]
    return out


_MSG_HEADER_DTYPE = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)  # packed: the 31 bytes of _MSG_HEADER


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
        head = np.empty(n, _MSG_HEADER_DTYPE)
        head["op"] = int(Opcode.MESSAGE)
        head["len"] = self.sizes[a:b] + 22
        head["ch"] = self.chan_ids[idx]
        head["seq"] = self.seqs[idx]
        head["log"] = self.times[idx]
        head["pub"] = head["log"]
        size = _MSG_HEADER_DTYPE.itemsize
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
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=threads) as pool:
        ahead: deque[Any] = deque()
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
        _write_stream(hashed, channels, metadata, chunk_bytes, compress_threads, zstd_level)  # type: ignore[arg-type]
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


def _write_stream(
    f: io.BufferedWriter,
    channels: Sequence[ChannelStream],
    metadata: Sequence[tuple[str, Mapping[str, str]]],
    chunk_bytes: int,
    compress_threads: int | None = None,
    zstd_level: int = 1,
) -> None:
    rb = RecordBuilder()
    crc = 0
    pos = 0

    def emit(data: bytes) -> None:
        nonlocal crc, pos
        f.write(data)
        crc = zlib.crc32(data, crc)
        pos += len(data)

    emit(_MAGIC)
    emit(_record(rb, Header(profile=PROFILE, library=LIBRARY)))

    # One Schema record per distinct (name, encoding, document): channels of one type
    # share it; the same name with another document gets a record of its own.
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
    for rec in (*schemas, *chans):
        emit(_record(rb, rec))

    # Merge all channels into log-time order (a stable merge of sorted runs).
    counts = [len(ch.payloads) for ch in channels]
    total = int(sum(counts))
    times = (
        np.concatenate([ch.log_time_ns for ch in channels]).astype(np.int64)
        if channels
        else np.zeros(0, np.int64)
    )
    chan_ids = np.repeat(np.arange(1, len(channels) + 1, dtype=np.int64), counts)
    seqs = np.concatenate([np.arange(c, dtype=np.int64) for c in counts]) if channels else chan_ids
    order = np.argsort(times, kind="stable")
    # The message records, framed column-wise chunk by chunk (the 31-byte headers
    # as a numpy structured array, joined to the payloads gathered from their
    # channels' Arrow arrays: no Python object per message).
    messages = _Messages(channels, order, times, chan_ids, seqs)
    sizes = messages.sizes
    rec_len = sizes + 31  # 9-byte record prefix + 22 bytes of fixed fields
    # Chunk boundaries: start a new chunk whenever the running size passes chunk_bytes.
    chunk_no = (np.cumsum(rec_len) - rec_len) // max(chunk_bytes, 1)
    bounds = np.flatnonzero(np.diff(chunk_no)) + 1
    starts = np.concatenate([[0], bounds]) if total else np.zeros(0, np.int64)
    ends = np.concatenate([bounds, [total]]) if total else np.zeros(0, np.int64)

    chunk_indexes: list[ChunkIndex] = []
    packed = _packed_chunks(messages, starts.tolist(), ends.tolist(), compress_threads, zstd_level)
    for a, b, (compressed, body_crc, body_size) in zip(
        starts.tolist(), ends.tolist(), packed, strict=True
    ):
        idx = order[a:b]
        t_chunk = times[idx]
        t_min, t_max = int(t_chunk.min()), int(t_chunk.max())
        c_chunk = chan_ids[idx]
        sz = sizes[a:b]
        offsets = np.cumsum(sz + 31) - (sz + 31)
        chunk_start = pos
        # The Chunk record as the mcap package frames it (start, end, uncompressed
        # size and CRC, compression, records), its zstd frame written as it is.
        fields = _CHUNK_HEAD.size - 9 + len(_ZSTD_FIELD) + 8  # after the 9-byte prefix
        emit(
            _CHUNK_HEAD.pack(
                int(Opcode.CHUNK), fields + len(compressed), t_min, t_max, body_size, body_crc
            )
            + _ZSTD_FIELD
            + struct.pack("<Q", len(compressed))
        )
        emit(compressed)
        chunk_len = pos - chunk_start
        index_offsets: dict[int, int] = {}
        index_start = pos
        for cid in np.unique(c_chunk).tolist():
            sel = c_chunk == cid
            pairs = np.empty((int(sel.sum()), 2), dtype="<u8")
            pairs[:, 0] = t_chunk[sel]
            pairs[:, 1] = offsets[sel]
            blob = pairs.tobytes()
            index_offsets[cid] = pos
            emit(
                struct.pack("<BQHI", int(Opcode.MESSAGE_INDEX), 6 + len(blob), cid, len(blob))
                + blob
            )
        chunk_indexes.append(
            ChunkIndex(
                message_start_time=t_min,
                message_end_time=t_max,
                chunk_start_offset=chunk_start,
                chunk_length=chunk_len,
                message_index_offsets=index_offsets,
                message_index_length=pos - index_start,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=body_size,
            )
        )

    metadata_indexes: list[MetadataIndex] = []
    for name, data in metadata:
        start = pos
        emit(_record(rb, Metadata(name=name, metadata=dict(data))))
        metadata_indexes.append(MetadataIndex(offset=start, length=pos - start, name=name))

    f.write(_record(rb, DataEnd(data_section_crc=crc)))
    pos += 9 + 4

    summary_start = pos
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
                    message_start_time=int(times.min()) if total else 0,
                    message_end_time=int(times.max()) if total else 0,
                    channel_message_counts={i + 1: c for i, c in enumerate(counts) if c},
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
        struct.pack("<BQQQ", int(Opcode.FOOTER), 20, summary_start, summary_offset_start),
        summary_crc,
    )
    f.write(bytes(summary))
    f.write(
        _record(
            rb,
            Footer(
                summary_start=summary_start,
                summary_offset_start=summary_offset_start,
                summary_crc=summary_crc,
            ),
        )
    )
    f.write(_MAGIC)


# ---------------------------------------------------------------------------
# Reading


@dataclass(frozen=True)
class McapContents:
    """Everything a reader needs about one MCAP file without its messages.

    Attributes:
        topics: topic -> (schema name, channel metadata, message count).
        metadata: metadata record name -> its key/value map.
        start_ns, end_ns: log time of the first and last message (ns).
        library: the writer's library string.
    """

    topics: dict[str, tuple[str, dict[str, str], int]]
    metadata: dict[str, dict[str, str]]
    start_ns: int
    end_ns: int
    library: str


# The smallest MCAP file: magic, an empty Header record, a Footer record, magic.
_MIN_MCAP_BYTES = 2 * len(_MAGIC) + (1 + 8 + 4 + 4) + (1 + 8 + 8 + 8 + 4)


def _open_reader(path: Path, f: io.BufferedReader) -> Any:
    size = os.fstat(f.fileno()).st_size
    if size == 0:
        raise InputFormatError(path, None, "empty file (0 bytes), expected an MCAP file")
    head = f.read(len(_MAGIC))
    f.seek(max(0, size - len(_MAGIC)))
    tail = f.read(len(_MAGIC))
    f.seek(0)
    if head != _MAGIC:
        raise InputFormatError(path, None, "not a valid MCAP file (no MCAP magic at its start)")
    if size < _MIN_MCAP_BYTES or tail != _MAGIC:
        raise InputFormatError(
            path,
            None,
            f"not a valid MCAP file (truncated: {size} bytes, no MCAP magic at its end)"
            if tail != _MAGIC
            else f"not a valid MCAP file (truncated: {size} bytes, an MCAP file has at least "
            f"{_MIN_MCAP_BYTES})",
        )
    try:
        return make_reader(f, validate_crcs=True)
    except (McapError, struct.error, ValueError, EOFError) as exc:
        detail = str(exc) or type(exc).__name__
        raise InputFormatError(path, None, f"not a valid MCAP file ({detail})") from None


_FOOTER_HEAD = struct.Struct("<BQQQI")  # opcode, length (20), summary start, offsets start, CRC
_DATA_END_HEAD = struct.Struct("<BQI")  # opcode, length (4), data section CRC
_INDEX_HEAD = struct.Struct("<BQHI")  # a Message Index: opcode, length, channel id, bytes of pairs
_CRC_BLOCK = 1 << 22


def _data_section_end(f: io.BufferedReader, size: int) -> tuple[int, int] | None:
    """(offset of the DataEnd record, its data section CRC), located from the Footer's
    summary start; None where that is not a DataEnd record of 4 bytes (no summary, or a
    layout of another writer: nothing to check against)."""
    if size < len(_MAGIC) + _FOOTER_HEAD.size:
        return None
    f.seek(size - len(_MAGIC) - _FOOTER_HEAD.size)
    op, length, summary_start, _, _ = _FOOTER_HEAD.unpack(f.read(_FOOTER_HEAD.size))
    end = summary_start - _DATA_END_HEAD.size
    if op != Opcode.FOOTER or length != 20 or not len(_MAGIC) <= end <= size:
        return None
    f.seek(end)
    head = f.read(_DATA_END_HEAD.size)
    if len(head) != _DATA_END_HEAD.size:
        return None
    op, length, crc = _DATA_END_HEAD.unpack(head)
    return (end, crc) if op == Opcode.DATA_END and length == 4 else None


def _check_data_section(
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
    crc, pos = zlib.crc32(data[: len(_MAGIC)]), len(_MAGIC)
    body: bytes | None = None
    located: dict[int, npt.NDArray[np.int64]] = {}
    while pos < end:
        if pos + _REC_HEAD.size > end:
            return False
        op, length = _REC_HEAD.unpack_from(data, pos)
        stop = pos + _REC_HEAD.size + length
        if stop > end:
            return False
        rec = data[pos:stop]
        if op == Opcode.CHUNK:
            body = _chunk_body(path, rec, pos)
            located = _walk_offsets(body, channels)
        elif op == Opcode.MESSAGE_INDEX and body is not None and length >= 6:
            (channel,) = _MSG_CHANNEL.unpack_from(rec, _REC_HEAD.size)
            none = np.zeros(0, np.int64)  # a channel with no message in the chunk
            rec = _message_index(body, channel, located.get(channel, none)) or rec
        crc, pos = zlib.crc32(rec, crc), stop
    return crc == want


def _message_index(body: bytes, channel: int, offsets: npt.NDArray[np.int64]) -> bytes | None:
    """The Message Index record of ``channel`` for the chunk records ``body``: (log time,
    offset) of each of its messages (at ``offsets``, in record order); None where those
    are not its whole message records."""
    found = _message_runs(np.frombuffer(body, np.uint8), {channel: offsets})
    if found is None:
        return None
    offs, times, _, _ = found
    blob = np.column_stack([times, offs]).astype("<u8").tobytes()
    return _INDEX_HEAD.pack(int(Opcode.MESSAGE_INDEX), 6 + len(blob), channel, len(blob)) + blob


def read_mcap(path: Path, check_data: bool = True) -> McapContents:
    """Read the summary and metadata records of an MCAP file (CRCs validated).

    ``check_data``: also check the data section against its CRC
    (:func:`_check_data_section`: a pass over the file); False only where the caller
    knows the bytes (it wrote them, or matched their sha256 to what their writer hashed).
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            reader = _open_reader(path, f)
            try:
                summary = reader.get_summary()
                header = reader.get_header()
                meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
                if check_data and summary is not None:
                    size = os.fstat(f.fileno()).st_size
                    _check_data_section(path, f, size, summary.channels.keys())
            except (McapError, struct.error, ValueError, zstandard.ZstdError) as exc:
                raise InputFormatError(path, None, f"corrupt MCAP ({exc})") from None
    except OSError as exc:
        raise MorpinetError(f"cannot read ({exc.strerror})", path=path) from None
    if summary is None or summary.statistics is None:
        raise InputFormatError(path, None, "MCAP has no summary section (unfinished write?)")
    stats = summary.statistics
    topics: dict[str, tuple[str, dict[str, str], int]] = {}
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        topics[ch.topic] = (
            schema.name if schema else "",
            dict(ch.metadata),
            int(stats.channel_message_counts.get(cid, 0)),
        )
    return McapContents(
        topics=topics,
        metadata=meta,
        start_ns=int(stats.message_start_time),
        end_ns=int(stats.message_end_time),
        library=header.library,
    )


def read_metadata(path: Path, name: str) -> dict[str, str]:
    """One metadata record of ``path`` by name.

    Raises:
        InputFormatError: the file has no record of that name.
    """
    meta = read_mcap(path).metadata
    if name not in meta:
        raise InputFormatError(
            path, None, f"no metadata record {name!r} (found: {sorted(meta) or 'none'})"
        )
    return meta[name]


@dataclass
class _Group:
    """Channels whose payloads share one layout: gathered and parsed together."""

    channels: set[int]
    times: list[npt.NDArray[np.int64]] = field(default_factory=list)
    owners: list[npt.NDArray[np.int64]] = field(default_factory=list)
    blobs: list[bytes] = field(default_factory=list)
    sizes: list[npt.NDArray[np.int64]] = field(default_factory=list)  # payload bytes
    flat: FlatMessage | None = None  # the ROS 2 type of a cdr group; None: JSON
    schema_name: str = ""


def _chunk_body(path: Path, rec: bytes, offset: int) -> bytes:
    """The records of the Chunk record ``rec`` (at byte ``offset`` of the file),
    decompressed, their size and CRC checked.

    Raises:
        InputFormatError: no chunk there, or one whose records do not hold.
    """
    op, _, _, _, usize, crc = _CHUNK_HEAD.unpack_from(rec, 0)
    if op != Opcode.CHUNK:
        raise InputFormatError(path, None, f"no chunk at offset {offset}")
    pos = _CHUNK_HEAD.size
    (clen,) = struct.unpack_from("<I", rec, pos)
    compression = rec[pos + 4 : pos + 4 + clen].decode()
    pos += 4 + clen
    (dlen,) = struct.unpack_from("<Q", rec, pos)
    data = rec[pos + 8 : pos + 8 + dlen]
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


def _chunk_messages(
    path: Path, f: io.BufferedReader, size: int, index: ChunkIndex, groups: Sequence[_Group]
) -> None:
    """Append each group's log times, channel ids, payload sizes and newline-joined
    payloads of one chunk.

    Messages are located with the chunk's message indexes (numpy, no loop over
    records), checked against the chunk's own records; a file without indexes, or
    whose index does not hold, falls back to walking the records. Each group's
    payloads are cut out with one gather. The chunk's bounds (``size``: the file's
    bytes), its records' size and its CRC are checked.
    """
    if index.chunk_start_offset + index.chunk_length > size:
        raise InputFormatError(
            path, None, f"chunk at offset {index.chunk_start_offset}: past the end of the file"
        )
    f.seek(index.chunk_start_offset)
    buf = _chunk_body(path, f.read(index.chunk_length), index.chunk_start_offset)
    wanted = set().union(*(g.channels for g in groups))
    arr = np.frombuffer(buf, dtype=np.uint8)
    # The message indexes lie outside the chunk (its CRC does not cover them): what
    # they locate is checked against the chunk's own records, and a chunk whose
    # index does not hold is walked instead.
    located = _indexed_offsets(f, index, wanted)
    found = _message_runs(arr, located) if located is not None else None
    if found is None:
        found = _message_runs(arr, _walk_offsets(buf, wanted))
    if found is None:
        raise InputFormatError(
            path, None, f"chunk at offset {index.chunk_start_offset}: corrupt message records"
        )
    if not found[0].size:
        return
    offs, times, owner, lens = found
    # Each message is the run [offset + 30, end): its last header byte (turned into
    # the newline separator) then its payload; between runs lie headers and any
    # other records.
    first, end = offs + 30, offs + 9 + lens
    lengths = np.empty(2 * offs.size + 1, np.int64)
    lengths[0:-1:2] = first - np.concatenate([[0], end[:-1]])
    lengths[1:-1:2] = end - first
    lengths[-1] = arr.size - int(end[-1])
    marked = arr.copy()
    marked[first] = 10
    # The chunk as an Arrow binary array of 2 N + 1 runs (gap, message, gap, ...):
    # each group's messages are one gather (memcpy per message), not a byte mask.
    runs = binary_from_offsets(np.concatenate([[0], np.cumsum(lengths)]), marked)
    for g in groups:
        sel = np.isin(owner, list(g.channels))
        if not sel.any():
            continue
        picked = runs.take(from_numpy(2 * np.flatnonzero(sel) + 1))
        g.times.append(times[sel])
        g.owners.append(owner[sel])
        g.sizes.append(lens[sel] - 22)
        g.blobs.append(binary_values(picked).to_pybytes())


# The fields of a message record before its publish time (packed, 23 bytes).
_MSG_PREFIX_DTYPE = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8")]
)


def _message_runs(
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
    if offs[0] < 0 or offs[-1] > arr.size - _MSG_HEADER_DTYPE.itemsize:
        return None
    head = arr[offs[:, None] + np.arange(_MSG_PREFIX_DTYPE.itemsize)].copy()
    fields = head.view(_MSG_PREFIX_DTYPE).ravel()
    lens = fields["len"].astype(np.int64)  # a length of 2^63 or more turns negative: refused
    ok = (
        (fields["op"] == int(Opcode.MESSAGE)).all()
        and (lens >= 22).all()
        and (lens <= arr.size - 9 - offs).all()
        and (offs[:-1] + 9 + lens[:-1] <= offs[1:]).all()
        and (fields["ch"] == owner).all()
    )
    return (offs, fields["log"].astype(np.int64), owner, lens) if ok else None


def _indexed_offsets(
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
        head = f.read(15)
        op, _, ch, nbytes = struct.unpack("<BQHI", head)
        if op != Opcode.MESSAGE_INDEX or ch != cid:
            return None
        pairs = np.frombuffer(f.read(nbytes), dtype="<u8").reshape(-1, 2)  # (log time, offset)
        out[cid] = pairs[:, 1].astype(np.int64)
    return out


def _walk_offsets(buf: bytes, channels: Iterable[int]) -> dict[int, npt.NDArray[np.int64]]:
    """Channel -> offsets of its messages, walking the chunk's records one by one (each
    record's position follows from the one before)."""
    wanted = set(channels)
    found: dict[int, list[int]] = {c: [] for c in wanted}
    pos, end = 0, len(buf)
    head, channel = _REC_HEAD.unpack_from, _MSG_CHANNEL.unpack_from
    msg = int(Opcode.MESSAGE)
    while pos < end:
        op, length = head(buf, pos)
        if op == msg:
            (ch,) = channel(buf, pos + 9)
            if ch in wanted:
                found[ch].append(pos)
        pos += 9 + length
    return {c: np.asarray(o, np.int64) for c, o in found.items()}


def read_topic_frames(
    path: Path,
    topics: Sequence[str],
    schemas: Mapping[str, Mapping[str, pl.DataType]] | None = None,
) -> dict[str, pl.DataFrame]:
    """All messages of each of ``topics`` as polars frames, ``log_time_ns`` first.

    One pass over the file: only chunks that index a wanted topic are read, each
    decompressed once with its CRC validated; the JSON payloads are parsed in
    bulk by polars as newline-delimited JSON, so float64 fields come back exactly
    as written, and CDR payloads of a flat ROS 2 type are one numpy view of their
    records (each checked: size, CDR header). Rows are in log-time order.
    ``schemas`` (topic -> column types) skips type inference for known JSON message
    layouts and, for a CDR topic, names the fields it must have (cast to those types).

    Raises:
        InputFormatError: a topic does not exist, the file is corrupt, or a topic's
            messages do not fit its encoding or ``schemas``.
    """
    path = Path(path)
    by_topic: dict[str, int] = {}
    try:
        with open(path, "rb") as f:
            reader = _open_reader(path, f)
            try:
                summary = reader.get_summary()
            except (McapError, struct.error, ValueError) as exc:
                raise InputFormatError(path, None, f"corrupt MCAP ({exc})") from None
            if summary is None:
                raise InputFormatError(path, None, "MCAP has no summary section")
            ids = {c.topic: c.id for c in summary.channels.values()}
            for topic in topics:
                if topic not in ids:
                    raise InputFormatError(
                        path, None, f"no topic {topic!r} (found: {sorted(ids) or 'none'})"
                    )
                by_topic[topic] = ids[topic]
            # Topics with the same declared layout (JSON) or the same ROS 2 type (CDR)
            # are parsed together.
            keyed: dict[object, _Group] = {}
            layouts: dict[int, Mapping[str, pl.DataType] | None] = {}
            for topic, cid in by_topic.items():
                layout = (schemas or {}).get(topic)
                flat, schema_name = _flat_type(path, topic, summary, cid)
                key: object = tuple(layout.items()) if layout is not None else ("topic", topic)
                if flat is not None:
                    key = ("cdr", schema_name, tuple(flat.fields))
                group = keyed.setdefault(key, _Group(channels=set(), flat=flat))
                group.channels.add(cid)
                group.schema_name = schema_name
                layouts[cid] = layout
            groups = list(keyed.values())
            size = os.fstat(f.fileno()).st_size
            try:
                for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                    offsets = index.message_index_offsets
                    if not offsets or set(by_topic.values()) & offsets.keys():
                        _chunk_messages(path, f, size, index, groups)
            except (struct.error, zstandard.ZstdError, UnicodeDecodeError) as exc:
                raise InputFormatError(path, None, f"corrupt MCAP ({exc})") from None
    except OSError as exc:
        raise MorpinetError(f"cannot read ({exc.strerror})", path=path) from None
    _check_counts(path, summary, by_topic, groups)
    frames: dict[str, pl.DataFrame] = {}
    topic_of = {cid: t for t, cid in by_topic.items()}
    for g in groups:
        if not g.blobs:
            for cid in g.channels:
                frames[topic_of[cid]] = pl.DataFrame({"log_time_ns": pl.Series([], dtype=pl.Int64)})
            continue
        layout = layouts[next(iter(g.channels))]
        t_arr, owners = np.concatenate(g.times), np.concatenate(g.owners)
        if g.flat is not None:
            body = _flat_frame(path, g, topic_of, layout, owners)
        else:
            text = b"".join(g.blobs)[1:]  # each message is preceded by a newline
            body = pl.read_ndjson(io.BytesIO(text), schema=layout, infer_schema_length=None)
        body = body.insert_column(0, pl.Series("log_time_ns", t_arr))
        for cid in g.channels:
            frame = body.filter(pl.Series(owners == cid)) if len(g.channels) > 1 else body
            if frame.height > 1 and not frame["log_time_ns"].is_sorted():
                frame = frame.sort("log_time_ns", maintain_order=True)
            frames[topic_of[cid]] = frame
    return frames


def flat_type(message_encoding: str, schema: Schema | None) -> FlatMessage | None:
    """The flat ROS 2 type of a ``cdr`` channel's messages, from its ``ros2msg`` schema
    (None for a ``json`` channel): for every reader of this project's channels.

    Raises:
        ValueError: another message encoding, or a ``cdr`` channel without a ``ros2msg``
            schema of a flat type (see :func:`morpinet_data.mcap.cdr.parse_flat_msg`).
    """
    if message_encoding == MESSAGE_ENCODING:
        return None
    if message_encoding != CDR_ENCODING:
        raise ValueError(
            f"message encoding {message_encoding!r}, expected "
            f"{MESSAGE_ENCODING!r} or {CDR_ENCODING!r}"
        )
    if schema is None or schema.encoding != ROS2MSG_ENCODING:
        raise ValueError(f"cdr messages without a {ROS2MSG_ENCODING!r} schema")
    try:
        return parse_flat_msg(schema.data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"ros2msg schema {schema.name!r}: {exc}") from None


def _flat_type(path: Path, topic: str, summary: Any, cid: int) -> tuple[FlatMessage | None, str]:
    """:func:`flat_type` of channel ``cid`` of the file's summary, and its schema name.

    Raises:
        InputFormatError: what :func:`flat_type` refuses, naming the file and topic.
    """
    channel = summary.channels[cid]
    schema = summary.schemas.get(channel.schema_id)
    try:
        flat = flat_type(channel.message_encoding, schema)
    except ValueError as exc:
        raise InputFormatError(path, None, f"{topic}: {exc}") from None
    return flat, schema.name if schema is not None else ""


def _flat_frame(
    path: Path,
    g: _Group,
    topic_of: Mapping[int, str],
    layout: Mapping[str, pl.DataType] | None,
    owners: npt.NDArray[np.int64],
) -> pl.DataFrame:
    """The CDR messages of a flat-type group as one frame of their fields (column-wise:
    one numpy view of the fixed-size records), each checked: size, CDR header, and
    the fields of ``layout`` (cast to its types)."""
    assert g.flat is not None
    size = g.flat.dtype.itemsize
    sizes = np.concatenate(g.sizes)
    bad = np.flatnonzero(sizes != size)
    if bad.size:
        raise InputFormatError(
            path,
            None,
            f"{topic_of[int(owners[bad[0]])]}: a message of {int(sizes[bad[0]])} bytes; the "
            f"flat ROS 2 type {g.schema_name!r} serializes to {size}",
        )
    # Each message comes after its newline byte: drop that column of the records.
    rows = np.frombuffer(b"".join(g.blobs), np.uint8).reshape(-1, size + 1)[:, 1:]
    try:
        cols = decode_flat(g.flat, np.ascontiguousarray(rows).ravel())
    except ValueError as exc:
        topics = sorted(topic_of[c] for c in g.channels)
        raise InputFormatError(path, None, f"{', '.join(topics)}: {exc}") from None
    frame = pl.DataFrame(cols)
    if layout is None:
        return frame
    for name, want in layout.items():
        have = frame.schema.get(name)
        if have is None or not (
            have == want
            or (have.is_integer() and want.is_integer())
            or (have.is_float() and want.is_float())
        ):
            kind = dict(g.flat.fields).get(name, "no such field")
            raise InputFormatError(
                path,
                None,
                f"{g.schema_name!r}: field {name!r} ({kind}), expected {want} "
                f"(its fields: {g.flat.names})",
            )
    return frame.select(pl.col(n).cast(t) for n, t in layout.items())


def _check_counts(
    path: Path, summary: Any, by_topic: Mapping[str, int], groups: Sequence[_Group]
) -> None:
    """Each topic's messages found in the chunks number what the file's statistics say
    (a damaged message index could otherwise drop messages silently)."""
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    for topic, cid in by_topic.items():
        want = counts.get(cid)
        got = sum(int((o == cid).sum()) for g in groups if cid in g.channels for o in g.owners)
        if want is not None and got != want:
            raise InputFormatError(
                path, None, f"{topic}: {got} messages in the chunks, the statistics say {want}"
            )


def read_topic_frame(path: Path, topic: str) -> pl.DataFrame:
    """All messages of one topic; see :func:`read_topic_frames`."""
    return read_topic_frames(path, [topic])[topic]
