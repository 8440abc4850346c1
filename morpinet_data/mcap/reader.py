"""MCAP reading: the summary and metadata, and whole topics as polars frames.

The reader parses JSON channels in bulk with polars and decodes CDR channels of a flat
type as one numpy view of their fixed-size records (the type from the channel's
``ros2msg`` schema). Chunk CRCs and the summary CRC are checked on every read, and the
data section against its DataEnd CRC (:mod:`morpinet_data.mcap.integrity`).
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import polars as pl
import zstandard
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.records import ChunkIndex, Schema
from mcap.summary import Summary

from morpinet_data.core.arrow import binary_from_offsets, binary_values, from_numpy
from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.mcap.cdr import FlatMessage, decode_flat, parse_flat_msg
from morpinet_data.mcap.chunks import chunk_body, indexed_offsets, message_runs, walk_offsets
from morpinet_data.mcap.integrity import check_data_section
from morpinet_data.mcap.layout import (
    MAGIC,
    MESSAGE_FIELDS,
    MESSAGE_HEAD,
    MIN_MCAP_BYTES,
    RECORD_HEAD,
)
from morpinet_data.mcap.names import CDR_ENCODING, MESSAGE_ENCODING, ROS2MSG_ENCODING

__all__ = [
    "McapContents",
    "flat_type",
    "read_mcap",
    "read_metadata",
    "read_topic_frame",
    "read_topic_frames",
]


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


def _open_reader(path: Path, f: io.BufferedReader) -> McapReader:
    size = os.fstat(f.fileno()).st_size
    if size == 0:
        raise InputFormatError(path, None, "empty file (0 bytes), expected an MCAP file")
    head = f.read(len(MAGIC))
    f.seek(max(0, size - len(MAGIC)))
    tail = f.read(len(MAGIC))
    f.seek(0)
    if head != MAGIC:
        raise InputFormatError(path, None, "not a valid MCAP file (no MCAP magic at its start)")
    if size < MIN_MCAP_BYTES or tail != MAGIC:
        raise InputFormatError(
            path,
            None,
            f"not a valid MCAP file (truncated: {size} bytes, no MCAP magic at its end)"
            if tail != MAGIC
            else f"not a valid MCAP file (truncated: {size} bytes, an MCAP file has at least "
            f"{MIN_MCAP_BYTES})",
        )
    try:
        return make_reader(f, validate_crcs=True)
    except (McapError, struct.error, ValueError, EOFError) as exc:
        detail = str(exc) or type(exc).__name__
        raise InputFormatError(path, None, f"not a valid MCAP file ({detail})") from None


def read_mcap(path: Path, check_data: bool = True) -> McapContents:
    """Read the summary and metadata records of an MCAP file (CRCs validated).

    ``check_data``: also check the data section against its CRC
    (:func:`~morpinet_data.mcap.integrity.check_data_section`: a pass over the file); False only where the caller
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
                    check_data_section(path, f, size, summary.channels.keys())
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
    buf = chunk_body(path, f.read(index.chunk_length), index.chunk_start_offset)
    wanted = set().union(*(g.channels for g in groups))
    arr = np.frombuffer(buf, dtype=np.uint8)
    # The message indexes lie outside the chunk (its CRC does not cover them): what
    # they locate is checked against the chunk's own records, and a chunk whose
    # index does not hold is walked instead.
    located = indexed_offsets(f, index, wanted)
    found = message_runs(arr, located) if located is not None else None
    if found is None:
        found = message_runs(arr, walk_offsets(buf, wanted))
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
    first, end = offs + MESSAGE_HEAD.itemsize - 1, offs + RECORD_HEAD.size + lens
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
        g.sizes.append(lens[sel] - MESSAGE_FIELDS)
        g.blobs.append(binary_values(picked).to_pybytes())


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
    try:
        with open(path, "rb") as f:
            reader = _open_reader(path, f)
            try:
                summary = reader.get_summary()
            except (McapError, struct.error, ValueError) as exc:
                raise InputFormatError(path, None, f"corrupt MCAP ({exc})") from None
            if summary is None:
                raise InputFormatError(path, None, "MCAP has no summary section")
            by_topic = _channel_ids(path, summary, topics)
            groups, layouts = _groups(path, summary, by_topic, schemas)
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
    return _frames(path, groups, layouts, by_topic)


def _channel_ids(path: Path, summary: Summary, topics: Sequence[str]) -> dict[str, int]:
    """Topic -> channel id of each of ``topics``; InputFormatError for one the file lacks."""
    ids = {c.topic: c.id for c in summary.channels.values()}
    by_topic: dict[str, int] = {}
    for topic in topics:
        if topic not in ids:
            raise InputFormatError(
                path, None, f"no topic {topic!r} (found: {sorted(ids) or 'none'})"
            )
        by_topic[topic] = ids[topic]
    return by_topic


def _groups(
    path: Path,
    summary: Summary,
    by_topic: Mapping[str, int],
    schemas: Mapping[str, Mapping[str, pl.DataType]] | None,
) -> tuple[list[_Group], dict[int, Mapping[str, pl.DataType] | None]]:
    """The parse groups of the wanted channels, and each channel's declared JSON layout.

    Topics with the same declared layout (JSON) or the same ROS 2 type (CDR) are
    parsed together.
    """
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
    return list(keyed.values()), layouts


def _frames(
    path: Path,
    groups: Sequence[_Group],
    layouts: Mapping[int, Mapping[str, pl.DataType] | None],
    by_topic: Mapping[str, int],
) -> dict[str, pl.DataFrame]:
    """Each wanted topic's frame (``log_time_ns`` first, log-time order) from its group."""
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


def _flat_type(
    path: Path, topic: str, summary: Summary, cid: int
) -> tuple[FlatMessage | None, str]:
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
    path: Path, summary: Summary, by_topic: Mapping[str, int], groups: Sequence[_Group]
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
