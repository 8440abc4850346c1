"""The two MCAP contracts: raw (``ingest``) and synced (``import-published``, ``sync``).

Raw: ``/imu/<ID>`` per DOT sensor (``morpinet.RawImu``, sensor frame, native
units, log_time = unwrapped SampleTimeFine ns + a coarse UTC offset from ingest,
``log_time_offset_ns`` in the channel metadata; see ``ingest/timeline.py``), ``/rtk/fix``
(``foxglove.LocationFix``) and ``/rtk/status`` (``morpinet.RtkStatus``) at UTC ns.

Synced: ``/imu/<ID>`` (``morpinet_msgs/msg/SyncedImu``, a flat ROS 2 message in CDR:
body frame, m/s^2 and rad/s) and ``/rtk/ned`` (``morpinet.RtkNed``, JSON) on one time
base, exactly 12 IMU samples per RTK epoch for every IMU: sample ``12 k + j`` is
logged at epoch ``k``'s time plus ``j / 120 s`` (rounded to the ns). Synced files of
contract version 1 (JSON IMU messages, ``morpinet.SyncedImu``) are still read.

Both carry the metadata records ``recording`` and ``ingest_report`` (see
``schemas/metadata.*.json``). The JSON Schemas and the ``.msg`` definition in
``morpinet_data/schemas/`` (package data, read with :mod:`importlib.resources`; the
checkout's top-level ``schemas`` links there) are embedded in the files and are the
single source of truth for message fields.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data import __version__
from morpinet_data.core.arrow import binary_from_offsets
from morpinet_data.core.schema_files import load_schema, msg_bytes, schema_names
from morpinet_data.core.schema_files import schema_bytes as _schema_bytes
from morpinet_data.core.timebase import NS_PER_S
from morpinet_data.errors import InputFormatError, reads_file
from morpinet_data.ingest.dot_csv import DotExport
from morpinet_data.ingest.published import SAMPLES_PER_EPOCH, PublishedTrajectory
from morpinet_data.ingest.rtk import FixQuality, RtkFixes, RtkIngestReport
from morpinet_data.ingest.timeline import ImuClock, ImuTimeline, estimate_imu_timeline
from morpinet_data.mcap.cdr import FlatMessage, decode_flat, encode_flat, parse_flat_msg
from morpinet_data.mcap.io import (
    CDR_ENCODING,
    IMU_TOPIC_PREFIX,
    MESSAGE_ENCODING,
    ROS2MSG_ENCODING,
    SCHEMA_ENCODING,
    TOPIC_RTK_FIX,
    TOPIC_RTK_NED,
    TOPIC_RTK_STATUS,
    ChannelStream,
    McapContents,
    PayloadArray,
    imu_topic,
    json_payloads,
    read_mcap,
    read_topic_frames,
    write_mcap,
)

__all__ = [
    "CONTRACT_VERSION",
    "MCAP_ZSTD_LEVEL",
    "SCHEMA_DIR",
    "SCHEMA_NAMES",
    "SCHEMA_RAW_IMU_ROS2",
    "SCHEMA_SYNCED_IMU",
    "SYNCED_IMU_CHANNELS",
    "EncodedExport",
    "EncodedFixes",
    "PublishedArrays",
    "RawImuStream",
    "RawRecording",
    "SyncedRecording",
    "decode_synced_imu",
    "encode_export",
    "encode_fixes",
    "file_record",
    "import_published_job",
    "import_published_one",
    "imu_sample_times_ns",
    "load_schema",
    "published_arrays",
    "raw_imu_msg",
    "read_raw",
    "read_synced",
    "schema_names",
    "sha256_file",
    "synced_imu_channel",
    "synced_imu_type",
    "write_encoded_raw_mcap",
    "write_published_mcap",
    "write_raw_mcap",
    "write_synced_mcap",
]

CONTRACT_VERSION = "2"  # 2: /imu/<ID> in CDR (1: JSON; still read)
# Package data: morpinet_data/schemas/*.json (in the wheel; the checkout's schemas/ links here).
SCHEMA_DIR = Path(str(resources.files("morpinet_data").joinpath("schemas")))
SCHEMA_RAW_IMU = "morpinet.RawImu"  # the JSON raw IMU messages (an export with a text column)
# The raw IMU messages of a numeric export: a flat ROS 2 type of its columns, in CDR.
SCHEMA_RAW_IMU_ROS2 = "morpinet_msgs/msg/RawImu"
# The synced IMU stream is a flat ROS 2 message in CDR (morpinet_data.mcap.cdr): 60 bytes a
# sample, encoded and decoded as one numpy array (the JSON of v1 cost most of the import).
SCHEMA_SYNCED_IMU = "morpinet_msgs/msg/SyncedImu"
# The raw and synced files' chunk compression: most of their bytes are the IMU channels'
# float64 values, which zstd barely shrinks (level 1: 0.68 of the chunk bytes on r); fast
# level -3 writes them in about half the CPU for 12-19% larger files (synced r 0.76; paired
# runs of the paper's windows process, median 0.92x the wall time; ingest of g_4 best of 9,
# 3 pairs: 68-71 -> 72-84 MB/s, its raw MCAP 1.61 -> 1.92 MB).
MCAP_ZSTD_LEVEL = -3
SCHEMA_LOCATION_FIX = "foxglove.LocationFix"
SCHEMA_RTK_STATUS = "morpinet.RtkStatus"
SCHEMA_RTK_NED = "morpinet.RtkNed"
SCHEMA_NAMES = (  # the JSON Schemas of the contracts' channels
    SCHEMA_RAW_IMU,
    SCHEMA_LOCATION_FIX,
    SCHEMA_RTK_STATUS,
    SCHEMA_RTK_NED,
)
IMU_RATE_HZ = 120
RTK_PERIOD_NS = NS_PER_S // 10
# Approximate 1-sigma horizontal accuracy per fix quality (m), for LocationFix covariance.
_SIGMA_M = {
    FixQuality.FIXED: 0.02,
    FixQuality.FLOAT: 0.3,
    FixQuality.DGPS: 1.0,
    FixQuality.SINGLE: 3.0,
    FixQuality.NONE: 100.0,
}
_SIGMA_COLUMNS = ("sigma_north_m", "sigma_east_m", "sigma_up_m")  # optional, from the RTK log
# LocationFix ``color`` by fix quality (the Map panel colours each fix with it).
_FIX_COLOUR = {
    FixQuality.FIXED.value: '{"r":0.1,"g":0.75,"b":0.2,"a":1}',  # green
    FixQuality.FLOAT.value: '{"r":1,"g":0.65,"b":0,"a":1}',  # orange
    FixQuality.DGPS.value: '{"r":0.2,"g":0.45,"b":1,"a":1}',  # blue
    FixQuality.SINGLE.value: '{"r":0.9,"g":0.1,"b":0.1,"a":1}',  # red
    FixQuality.NONE.value: '{"r":0.5,"g":0.5,"b":0.5,"a":1}',  # grey
}


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB blocks (the one hash of every provenance record)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_record(path: Path) -> dict[str, object]:
    """Name, size in bytes and sha256 of a source file, for provenance."""
    return {
        "path": str(path),
        "name": Path(path).name,
        "size_bytes": Path(path).stat().st_size,
        "sha256": sha256_file(path),
    }


def _recording_meta(
    name: str,
    contract: str,
    imu_ids: Sequence[str],
    sources: Sequence[Mapping[str, object]],
    units: Mapping[str, str],
    frames: Mapping[str, str],
    time_base: str,
    **extra: object,
) -> dict[str, str]:
    """The ``recording`` metadata record; ``sources``: the :func:`file_record` of each input."""
    meta = {
        "name": name,
        "contract": contract,
        "imu_ids": json.dumps(list(imu_ids)),
        "source_files": json.dumps([dict(r) for r in sources]),
        "units": json.dumps(dict(units)),
        "frames": json.dumps(dict(frames)),
        "time_base": time_base,
        "tool": "morpinet-data",
        "tool_version": __version__,
        "schema_version": CONTRACT_VERSION,
    }
    for k, v in extra.items():
        meta[k] = v if isinstance(v, str) else json.dumps(v)
    return meta


# ---------------------------------------------------------------------------
# Raw contract


def _fix_covariance(columns: Sequence[str]) -> tuple[pl.Expr, pl.Expr, pl.Expr, pl.Expr]:
    """East, north, up variances (m^2) and the covariance type of each fix: expressions
    over a fixes frame with ``columns``.

    Type 2 (DIAGONAL_KNOWN) where the log states 1-sigma values (RTKLIB sdn/sde/sdu,
    NMEA GST: columns ``sigma_north_m``, ``sigma_east_m``, ``sigma_up_m``); else
    type 1 (APPROXIMATED) from the per-quality default :data:`_SIGMA_M`
    (horizontal sigma; vertical twice that).
    """
    sigma = pl.col("quality").replace_strict(
        {q.value: s for q, s in _SIGMA_M.items()}, return_dtype=pl.Float64
    )
    ve, vn, vu = sigma * sigma, sigma * sigma, sigma * sigma * 4.0
    if not all(c in columns for c in _SIGMA_COLUMNS):
        return ve, vn, vu, pl.repeat(1, pl.len(), dtype=pl.Int64)
    sn, se, su = (pl.col(c) for c in _SIGMA_COLUMNS)
    known = (
        sn.is_finite() & se.is_finite() & su.is_finite() & (sn >= 0) & (se >= 0) & (su >= 0)
    ).fill_null(False)
    return (
        pl.when(known).then(se * se).otherwise(ve),
        pl.when(known).then(sn * sn).otherwise(vn),
        pl.when(known).then(su * su).otherwise(vu),
        pl.when(known).then(2).otherwise(1).cast(pl.Int64),
    )


def _rtk_channels(fixes: RtkFixes) -> list[ChannelStream]:
    d = fixes.data
    t = d["utc_ns"].to_numpy()
    ve, vn, vu, ctype = _fix_covariance(d.columns)
    # One query over the fixes (seconds and nanoseconds split in numpy: floor division).
    fix_frame = d.select(
        pl.concat_str(
            [
                pl.lit('{"sec":'),
                pl.lit(pl.Series(t // NS_PER_S)).cast(pl.Utf8),
                pl.lit(',"nsec":'),
                pl.lit(pl.Series(t % NS_PER_S)).cast(pl.Utf8),
                pl.lit("}"),
            ]
        ).alias("timestamp"),
        pl.lit("rtk_antenna").alias("frame_id"),
        pl.col("latitude_deg").alias("latitude"),
        pl.col("longitude_deg").alias("longitude"),
        pl.col("height_m").alias("altitude"),
        pl.concat_str(
            [
                pl.lit("["),
                ve.cast(pl.Utf8),
                pl.lit(",0,0,0,"),
                vn.cast(pl.Utf8),
                pl.lit(",0,0,0,"),
                vu.cast(pl.Utf8),
                pl.lit("]"),
            ]
        ).alias("position_covariance"),
        ctype.alias("position_covariance_type"),
        pl.col("quality")
        .replace_strict(_FIX_COLOUR, default=_FIX_COLOUR["none"], return_dtype=pl.Utf8)
        .alias("color"),
    )
    status_frame = d.select(
        "quality",
        "quality_code",
        "satellites",
        pl.when(pl.col("hdop").is_nan()).then(None).otherwise(pl.col("hdop")).alias("hdop"),
        pl.col("line").alias("source_line"),
        pl.col("text").alias("source_text"),
    )
    if "offset" in d.columns:  # binary logs (GREIS): byte offset of the epoch's position message
        status_frame = status_frame.with_columns(d["offset"].alias("source_offset"))
    clock = {"clock": "utc", "time_source": fixes.time_source, "format": fixes.format}
    return [
        ChannelStream(
            TOPIC_RTK_FIX,
            SCHEMA_LOCATION_FIX,
            _schema_bytes(SCHEMA_LOCATION_FIX),
            t,
            json_payloads(fix_frame, raw=("timestamp", "position_covariance", "color")),
            {**clock, "altitude": f"metres above the {fixes.height_ref}"},
        ),
        ChannelStream(
            TOPIC_RTK_STATUS,
            SCHEMA_RTK_STATUS,
            _schema_bytes(SCHEMA_RTK_STATUS),
            t,
            json_payloads(status_frame),
            clock,
        ),
    ]


def _imu_timeline(exports: Sequence[DotExport], fixes: RtkFixes) -> dict[str, ImuTimeline]:
    """Coarse UTC offset of each IMU clock (``ingest/timeline.py``)."""
    utc = fixes.data["utc_ns"]
    clocks = [
        ImuClock(
            e.imu_id,
            int(e.data["device_time_ns"][0]) if e.data.height else 0,
            int(e.data["device_time_ns"][-1]) if e.data.height else 0,
            e.preamble,
        )
        for e in exports
    ]
    lo, hi = (int(utc[0]), int(utc[-1])) if utc.len() else (0, 0)  # sorted by utc_ns
    return estimate_imu_timeline(clocks, lo, hi)


@dataclass(frozen=True)
class EncodedExport:
    """A parsed DOT export with its raw-contract messages and provenance record.

    Attributes:
        export: the parsed export.
        payloads: one message per kept row (:func:`encode_export`): CDR of
            ``msg_text``, or JSON where ``msg_text`` is None.
        record: the source file's :func:`file_record`.
        msg_text: the ``.msg`` definition of the export's ``morpinet_msgs/msg/RawImu``
            (its columns); None: the export's messages are JSON (``morpinet.RawImu``).
    """

    export: DotExport
    payloads: PayloadArray
    record: dict[str, object]
    msg_text: bytes | None = None


@dataclass(frozen=True)
class EncodedFixes:
    """A parsed RTK log with its raw-contract channels and provenance record."""

    fixes: RtkFixes
    channels: list[ChannelStream]
    record: dict[str, object]


# polars dtype -> ROS 2 primitive of a raw IMU field.
_ROS2_TYPES = {
    pl.Int8: "int8",
    pl.Int16: "int16",
    pl.Int32: "int32",
    pl.Int64: "int64",
    pl.UInt8: "uint8",
    pl.UInt16: "uint16",
    pl.UInt32: "uint32",
    pl.UInt64: "uint64",
    pl.Float32: "float32",
    pl.Float64: "float64",
    pl.Boolean: "bool",
}


def raw_imu_msg(columns: pl.DataFrame) -> bytes | None:
    """The ``.msg`` definition of an export's raw IMU messages: one field per column, in
    order, named and typed as the reader gives them (units in the names: sensor frame,
    native units); None where a column is not numeric (a ``Label``) or its name is not
    a ROS 2 field name: those exports' messages stay JSON."""
    typed = _raw_imu_type(columns)
    return typed[0] if typed is not None else None


def _raw_imu_type(columns: pl.DataFrame) -> tuple[bytes, FlatMessage] | None:
    """:func:`raw_imu_msg`'s definition and the flat type it parses to (parsed once)."""
    lines = [
        f"# {SCHEMA_RAW_IMU_ROS2}: one Movella DOT sample as exported, sensor frame (z up),",
        "# native units (in each field's name); the fields are the export's columns.",
    ]
    for name, dtype in columns.schema.items():
        kind = _ROS2_TYPES.get(dtype.base_type())
        if kind is None:
            return None
        lines.append(f"{kind} {name}")
    text = "\n".join(lines) + "\n"
    try:
        return text.encode(), parse_flat_msg(text)
    except ValueError:
        return None


def encode_export(export: DotExport) -> EncodedExport:
    """The raw ``/imu/<id>`` messages of ``export`` (one per row) and its file record.

    CDR of a flat ``morpinet_msgs/msg/RawImu`` of the export's columns
    (:func:`raw_imu_msg`); JSON (``morpinet.RawImu``) for an export with a text column.
    """
    columns = export.data.drop("line", "device_time_ns")
    typed = _raw_imu_type(columns)
    if typed is None:
        return EncodedExport(export, json_payloads(columns), file_record(export.path))
    text, msg = typed
    payloads = _cdr_payloads(msg, {n: columns[n].to_numpy() for n in columns.columns})
    return EncodedExport(export, payloads, file_record(export.path), text)


def _cdr_payloads(msg: FlatMessage, columns: Mapping[str, npt.ArrayLike]) -> PayloadArray:
    """``columns`` (field -> (N,) values) as N CDR messages of ``msg``, for a channel."""
    data = encode_flat(msg, columns)
    offsets = np.arange(0, data.size + 1, msg.dtype.itemsize, dtype=np.int64)
    return PayloadArray(binary_from_offsets(offsets, data))


def encode_fixes(fixes: RtkFixes) -> EncodedFixes:
    """The raw RTK channels of ``fixes`` (``/rtk/fix``, ``/rtk/status``) and its file record."""
    return EncodedFixes(fixes, _rtk_channels(fixes), file_record(fixes.path))


def write_raw_mcap(
    out: Path, recording: str, exports: Sequence[DotExport], fixes: RtkFixes
) -> None:
    """Write the raw contract for one recording, atomically.

    Args:
        out: the ``.mcap`` to create.
        recording: recording name (e.g. ``g``).
        exports: parsed DOT exports, one per IMU (ids unique).
        fixes: the parsed RTK log.
    """
    from concurrent.futures import ThreadPoolExecutor

    from morpinet_data.scale.engine import usable_cpus

    # The exports' JSON, the RTK channels and the source hashes at once: polars and
    # hashlib run without the GIL.
    with ThreadPoolExecutor(max_workers=usable_cpus(len(exports) + 1)) as pool:
        imu_jobs = [pool.submit(encode_export, e) for e in exports]
        rtk_job = pool.submit(encode_fixes, fixes)
        encoded = [j.result() for j in imu_jobs]
        rtk = rtk_job.result()
    write_encoded_raw_mcap(out, recording, encoded, rtk)


def write_encoded_raw_mcap(
    out: Path, recording: str, encoded: Sequence[EncodedExport], rtk: EncodedFixes
) -> None:
    """:func:`write_raw_mcap` of exports and fixes already encoded (:func:`encode_export`,
    :func:`encode_fixes`), e.g. each in the thread that parsed it."""
    exports, fixes = [e.export for e in encoded], rtk.fixes
    ids = [e.imu_id for e in exports]
    if len(set(ids)) != len(ids):
        raise InputFormatError(out, None, f"IMU ids must be unique, got {ids}")
    channels: list[ChannelStream] = []
    timeline = _imu_timeline(exports, fixes)  # one timeline: coarse UTC for the IMU clocks
    for enc in encoded:
        e = enc.export
        cdr = enc.msg_text is not None
        channels.append(
            ChannelStream(
                imu_topic(e.imu_id),
                SCHEMA_RAW_IMU_ROS2 if cdr else SCHEMA_RAW_IMU,
                enc.msg_text if enc.msg_text is not None else _schema_bytes(SCHEMA_RAW_IMU),
                e.data["device_time_ns"].to_numpy() + timeline[e.imu_id].offset_ns,
                enc.payloads,
                {
                    "clock": f"dot_device:{e.device_tag or e.imu_id}",
                    "clock_note": "device time = unwrapped SampleTimeFine (us) * 1000 "
                    "= log_time - log_time_offset_ns",
                    **timeline[e.imu_id].metadata(),
                    "frame": "dot_sensor (z up)",
                    "imu_id": e.imu_id,
                    "source": e.path.name,
                    "sync_status": e.sync_status or "unknown",
                },
                schema_encoding=ROS2MSG_ENCODING if cdr else SCHEMA_ENCODING,
                message_encoding=CDR_ENCODING if cdr else MESSAGE_ENCODING,
            )
        )
    channels.extend(rtk.channels)
    meta = _recording_meta(
        recording,
        "raw",
        ids,
        [*(e.record for e in encoded), rtk.record],
        units={
            "accel": "m/s^2",
            "gyro": "deg/s",
            "euler": "deg",
            "mag": "a.u.",
            "latitude": "deg",
            "longitude": "deg",
            "altitude": "m",
            "time": "ns",
        },
        frames={
            "imu": "DOT sensor frame, z up (body = diag(-1, 1, -1) sensor)",
            "rtk": "WGS84 geodetic",
        },
        time_base="UTC: RTK exact; IMU coarse (device time + the channel's log_time_offset_ns, "
        "estimated at ingest; sync refines it)",
        dot_preamble={e.imu_id: e.preamble for e in exports},
        rtk={
            "format": fixes.format,
            "time_source": fixes.time_source,
            "height_ref": fixes.height_ref,
            "epochs": fixes.data.height,
        },
    )
    report = {f"imu/{e.imu_id}": json.dumps(e.report.to_json()) for e in exports}
    report["rtk"] = json.dumps(fixes.report.to_json())
    write_mcap(
        out, channels, [("recording", meta), ("ingest_report", report)], zstd_level=MCAP_ZSTD_LEVEL
    )


# ---------------------------------------------------------------------------
# Synced contract


def imu_sample_times_ns(
    n_samples: int, epoch_times_ns: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """Log times of ``n_samples`` IMU samples on the grid of ``epoch_times_ns``.

    Sample ``12 k + j`` is at ``epoch_times_ns[k] + round(j * 1e9 / 120)``.
    """
    k = np.arange(n_samples) // SAMPLES_PER_EPOCH
    j = np.arange(n_samples) % SAMPLES_PER_EPOCH
    offset = (j * NS_PER_S * 2 + IMU_RATE_HZ) // (2 * IMU_RATE_HZ)
    return np.asarray(epoch_times_ns, dtype=np.int64)[k] + offset


@cache
def synced_imu_type() -> FlatMessage:
    """The ROS 2 type of the synced IMU messages (``morpinet_msgs/msg/SyncedImu``)."""
    return parse_flat_msg(msg_bytes(SCHEMA_SYNCED_IMU).decode())


def decode_synced_imu(payloads: Sequence[bytes]) -> dict[str, npt.NDArray[Any]]:
    """Synced ``/imu/<ID>`` messages as they come from a generic MCAP reader (each one's
    60 CDR bytes, e.g. the ``data`` column of ``ray.data.read_mcap``) -> field name ->
    (N,) values: ``packet_counter`` int64, ``accel_*_mps2`` and ``gyro_*_rps`` float64,
    body frame (x forward, y right, z down).

    Raises:
        ValueError: a message of another size, or not little-endian CDR.
    """
    msg = synced_imu_type()
    sizes = np.fromiter(map(len, payloads), np.int64, len(payloads))
    bad = np.flatnonzero(sizes != msg.dtype.itemsize)
    if bad.size:
        raise ValueError(
            f"message {int(bad[0])}: {int(sizes[bad[0]])} bytes, expected "
            f"{msg.dtype.itemsize} ({SCHEMA_SYNCED_IMU} in CDR)"
        )
    return decode_flat(msg, b"".join(payloads))


def synced_imu_channel(
    topic: str,
    log_time_ns: npt.NDArray[np.int64],
    source_index: npt.NDArray[np.int64],
    body: npt.NDArray[np.float64],
    metadata: Mapping[str, str],
) -> ChannelStream:
    """One synced IMU channel: ``body`` (N, 6) accel m/s^2 then gyro rad/s, body frame
    (x forward, y right, z down), as ``morpinet_msgs/msg/SyncedImu`` messages in CDR;
    ``source_index``: (N,) ``packet_counter``; ``log_time_ns``: (N,) sample times."""
    cols: dict[str, npt.ArrayLike] = {"packet_counter": source_index}
    cols.update({name: body[:, i] for i, name in enumerate(SYNCED_IMU_CHANNELS)})
    return ChannelStream(
        topic,
        SCHEMA_SYNCED_IMU,
        msg_bytes(SCHEMA_SYNCED_IMU),
        log_time_ns,
        _cdr_payloads(synced_imu_type(), cols),
        metadata,
        schema_encoding=ROS2MSG_ENCODING,
        message_encoding=CDR_ENCODING,
    )


def _synced_channels(
    imus: Mapping[str, tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]],
    epoch_ns: npt.NDArray[np.int64],
    ned_m: npt.NDArray[np.float64],
    quality: Sequence[str] | str,
    interpolated: npt.NDArray[np.bool_] | None = None,
) -> list[ChannelStream]:
    channels: list[ChannelStream] = []
    for imu_id, (source_index, body) in imus.items():
        channels.append(
            synced_imu_channel(
                imu_topic(imu_id),
                imu_sample_times_ns(body.shape[0], epoch_ns),
                source_index,
                body,
                {
                    "frame": "body (x forward, y right, z down)",
                    "imu_id": imu_id,
                    "rate_hz": str(IMU_RATE_HZ),
                    "samples_per_epoch": str(SAMPLES_PER_EPOCH),
                },
            )
        )
    q = [quality] * len(epoch_ns) if isinstance(quality, str) else list(quality)
    ned = pl.DataFrame(
        {
            "north_m": ned_m[:, 0],
            "east_m": ned_m[:, 1],
            "down_m": ned_m[:, 2],
            "epoch": np.arange(len(epoch_ns)),
            "quality": q,
            "interpolated": np.zeros(len(epoch_ns), dtype=bool)
            if interpolated is None
            else interpolated,
        }
    )
    channels.append(
        ChannelStream(
            TOPIC_RTK_NED,
            SCHEMA_RTK_NED,
            _schema_bytes(SCHEMA_RTK_NED),
            np.asarray(epoch_ns, np.int64),
            json_payloads(ned),
            {"frame": "local NED about metadata recording.ned_origin", "rate_hz": "10"},
        )
    )
    channels.extend(_ned_pose_channels(np.asarray(epoch_ns, np.int64), ned_m))
    return channels


TOPIC_RTK_POSE = "/rtk/pose"
TOPIC_TF = "/tf"


def _ned_pose_channels(
    epoch_ns: npt.NDArray[np.int64], ned_m: npt.NDArray[np.float64]
) -> list[ChannelStream]:
    """The ``/rtk/ned`` track in well-known schemas: ``/rtk/pose`` and ``/tf`` (enu -> ned).

    ``/rtk/pose`` (``foxglove.PoseInFrame``, frame ``ned``): the RTK position of each
    epoch, oriented along the direction of travel (from the step to the next epoch;
    held through steps under 1 cm, so a static antenna does not spin).
    """
    from morpinet_data.mcap.foxglove import (
        FRAME_NED,
        frame_transform,
        pose_payloads,
        schema_bytes,
        yaw_quaternion_ned,
    )

    if epoch_ns.size == 0:
        return []
    step = np.diff(ned_m[:, :2], axis=0, append=ned_m[-1:, :2])
    heading = pl.Series(np.arctan2(step[:, 0], step[:, 1]))
    moving = pl.Series(np.hypot(step[:, 0], step[:, 1]) >= 0.01)
    held = pl.select(pl.when(moving).then(heading).otherwise(None)).to_series()
    held = held.fill_null(strategy="forward").fill_null(strategy="backward").fill_null(0.0)
    q = yaw_quaternion_ned(held.to_numpy())
    return [
        ChannelStream(
            TOPIC_RTK_POSE,
            "foxglove.PoseInFrame",
            schema_bytes("foxglove.PoseInFrame"),
            epoch_ns,
            pose_payloads(epoch_ns, ned_m, q),
            {"frame": f"{FRAME_NED} (x north, y east, z down) = /rtk/ned", "rate_hz": "10"},
        ),
        ChannelStream(
            TOPIC_TF,
            "foxglove.FrameTransform",
            schema_bytes("foxglove.FrameTransform"),
            epoch_ns[:1],
            [frame_transform(int(epoch_ns[0]))],
            {"frames": "enu (x east, y north, z up) -> ned (x north, y east, z down)"},
        ),
    ]


# Epoch times (ns) and, per IMU id, (packet_counter, (12 M, 6) body values) of a published import.
PublishedArrays = tuple[
    npt.NDArray[np.int64], dict[str, tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]]
]


def published_arrays(traj: PublishedTrajectory) -> PublishedArrays:
    """Epoch times (ns) and, per IMU, (packet_counter, body values) of a published import.

    Time base: 0 ns at the first epoch, 100 ms per epoch. Accel copied, gyro
    deg/s -> rad/s; ``packet_counter`` is the row of the source ``.npy``. The values
    are column-major (each channel contiguous), the layout of the messages' columns
    and of the hand-off: neither copies them again.
    """
    epoch_ns = np.arange(traj.ned_m.shape[0], dtype=np.int64) * RTK_PERIOD_NS
    imus = {
        i: (np.arange(a.shape[0], dtype=np.int64), _body_values(a)) for i, a in traj.imu.items()
    }
    return epoch_ns, imus


def _body_values(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(N, 6) published accel (m/s^2) and gyro (deg/s) -> accel and gyro (rad/s), column-major."""
    out = np.empty(a.shape, np.float64, order="F")
    out[:, :3] = a[:, :3]
    np.deg2rad(a[:, 3:], out=out[:, 3:])
    return out


def write_published_mcap(
    out: Path,
    traj: PublishedTrajectory,
    arrays: PublishedArrays | None = None,
    compress_threads: int | None = None,
) -> str:
    """Write one published trajectory in the synced contract, atomically
    (``compress_threads``: as :func:`~morpinet_data.mcap.io.write_mcap`).

    Time base: 0 ns at the first epoch, 100 ms per epoch. Accel is copied
    unchanged, gyro converted deg/s -> rad/s (``np.deg2rad``), nothing else.
    ``packet_counter`` is the row of the source ``.npy``. ``arrays``: what
    :func:`published_arrays` gives for ``traj``, when the caller has it already.

    Returns:
        the written file's sha256 (hex).
    """
    epoch_ns, imus = arrays if arrays is not None else published_arrays(traj)
    channels = _synced_channels(imus, epoch_ns, traj.ned_m, "unknown")
    meta = _recording_meta(
        traj.name.replace("/", "_"),
        "synced",
        list(traj.imu),
        [file_record(p) for p in traj.files],
        units={"accel": "m/s^2", "gyro": "rad/s", "ned": "m", "time": "ns"},
        frames={"imu": "body: x forward, y right, z down", "rtk": "local NED (north, east, down)"},
        time_base="published epochs: 0 ns at the first epoch, 100 ms per epoch, 12 IMU samples each",
        ned_origin={
            "kind": "first published epoch",
            "epoch": 0,
            "note": "the publisher's origin; its geodetic position was not published",
        },
        source="public MoRPINet dataset (published synced arrays)",
        trajectory=traj.name,
    )
    report = {
        "published": json.dumps(
            {
                "epochs": int(traj.ned_m.shape[0]),
                "imu_samples": {i: int(a.shape[0]) for i, a in traj.imu.items()},
                "changes": "gyro deg/s -> rad/s; nothing else",
            }
        )
    }
    return write_mcap(
        out,
        channels,
        [("recording", meta), ("ingest_report", report)],
        compress_threads=compress_threads,
        zstd_level=MCAP_ZSTD_LEVEL,
    )


def write_synced_mcap(
    out: Path,
    raw: RawRecording,
    epoch_ns: npt.NDArray[np.int64],
    ned_m: npt.NDArray[np.float64],
    quality: Sequence[str],
    interpolated: npt.NDArray[np.bool_],
    imus: Mapping[str, tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]],
    origin: tuple[float, float, float],
    origin_utc_ns: int,
    sync_report: Mapping[str, object],
) -> None:
    """Write the synced contract for a recording synchronized from raw files, atomically.

    Adds to the published-import contract: ``/rtk/fix`` (the raw geodetic fixes
    at UTC), the NED origin (WGS84) in ``recording.ned_origin``, and the
    ``sync_report`` metadata record (clock models, spans, grid policy).
    """
    channels = _synced_channels(imus, epoch_ns, ned_m, quality, interpolated)
    fixes = RtkFixes(
        path=raw.path,
        format="raw mcap",
        time_source="UTC (from the raw MCAP)",
        height_ref="ellipsoid",
        data=pl.DataFrame(
            {
                "utc_ns": raw.rtk_utc_ns,
                "latitude_deg": raw.latitude_deg,
                "longitude_deg": raw.longitude_deg,
                "height_m": raw.height_m,
                "quality": raw.quality,
                "quality_code": np.zeros(raw.rtk_utc_ns.size, np.int64),
                "satellites": np.zeros(raw.rtk_utc_ns.size, np.int64),
                "hdop": np.full(raw.rtk_utc_ns.size, np.nan),
                "line": np.ones(raw.rtk_utc_ns.size, np.int64),
                "text": [""] * raw.rtk_utc_ns.size,
                **(
                    {c: raw.sigma_neu_m[:, i] for i, c in enumerate(_SIGMA_COLUMNS)}
                    if raw.sigma_neu_m is not None
                    else {}
                ),
            },
        ),
        report=RtkIngestReport(),
    )
    channels.append(_rtk_channels(fixes)[0])
    raw_rec = raw.metadata.get("recording", {})
    sources = [Path(f["path"]) for f in json.loads(raw_rec.get("source_files", "[]"))]
    present = [p for p in sources if p.exists()]
    meta = _recording_meta(
        raw.name,
        "synced",
        list(imus),
        [file_record(p) for p in (raw.path, *present)],
        units={"accel": "m/s^2", "gyro": "rad/s", "ned": "m", "time": "ns"},
        frames={"imu": "body: x forward, y right, z down", "rtk": "local NED (north, east, down)"},
        time_base="UTC ns (GNSS), RTK 10 Hz grid, 12 IMU samples per epoch",
        ned_origin={
            "kind": "first fixed epoch of the motion span",
            "latitude_deg": origin[0],
            "longitude_deg": origin[1],
            "height_m": origin[2],
            "utc_ns": origin_utc_ns,
        },
        raw_source_files=raw_rec.get("source_files", "[]"),
        dot_preamble=raw_rec.get("dot_preamble", "{}"),
    )
    report_meta = {k: json.dumps(v) for k, v in sync_report.items()}
    ingest = dict(raw.metadata.get("ingest_report", {}))
    write_mcap(
        out,
        channels,
        [("recording", meta), ("ingest_report", ingest), ("sync_report", report_meta)],
        zstd_level=MCAP_ZSTD_LEVEL,
    )


def import_published_one(
    root: Path, name: str, out: Path, compress_threads: int | None = None
) -> tuple[str, SyncedRecording | None]:
    """Import published trajectory ``name`` to the synced MCAP ``out`` and its hand-off
    (``compress_threads``: as :func:`~morpinet_data.mcap.io.write_mcap`).

    Returns:
        the MCAP's sha256 (hex), as its writer hashed it, and the synced recording
        as ``windows`` reads it from the hand-off (from memory; see
        :func:`morpinet_data.dataset.handoff.write_handoff`).
    """
    from morpinet_data.dataset.handoff import write_published_handoff
    from morpinet_data.ingest.published import load_published

    traj = load_published(Path(root), name)
    arrays = published_arrays(traj)
    digest = write_published_mcap(Path(out), traj, arrays, compress_threads)
    return digest, write_published_handoff(Path(out), traj, arrays, digest)


def import_published_job(args: tuple[str, str, str], compress_threads: int | None = None) -> str:
    """Worker entry point: (dataset root, trajectory, output path) -> import it."""
    root, name, out = args
    import_published_one(Path(root), name, Path(out), compress_threads)
    return name


@dataclass(frozen=True)
class SyncedRecording:
    """A synced MCAP read back into arrays.

    Attributes:
        name: recording name.
        epoch_ns: int64 (M,) RTK epoch times on the common time base.
        ned_m: float64 (M, 3) north, east, down metres.
        quality: (M,) fix quality strings.
        interpolated: bool (M,) epochs without a fix (position interpolated).
        imu: IMU id -> float64 (12 M, 6): accel m/s^2, gyro rad/s, body frame.
        imu_time_ns: IMU id -> int64 (12 M,) sample times.
        source_index: IMU id -> int64 (12 M,) source sample index (packet_counter).
        metadata: every metadata record.
    """

    name: str
    epoch_ns: npt.NDArray[np.int64]
    ned_m: npt.NDArray[np.float64]
    quality: list[str]
    interpolated: npt.NDArray[np.bool_]
    imu: dict[str, npt.NDArray[np.float64]]
    imu_time_ns: dict[str, npt.NDArray[np.int64]]
    source_index: dict[str, npt.NDArray[np.int64]]
    metadata: dict[str, dict[str, str]]


def _open_contract(
    path: Path, contract: str, what: str, check_data: bool = True
) -> tuple[McapContents, dict[str, str], list[str]]:
    """Summary, ``recording`` record and IMU topics of an MCAP of the given contract
    (``check_data``: as :func:`~morpinet_data.mcap.io.read_mcap`)."""
    contents = read_mcap(path, check_data=check_data)
    rec = contents.metadata.get("recording", {})
    if rec.get("contract") != contract:
        raise InputFormatError(
            path, None, f"not {what} (recording.contract={rec.get('contract')!r})"
        )
    return contents, rec, sorted(t for t in contents.topics if t.startswith(IMU_TOPIC_PREFIX))


_SYNCED_IMU_SCHEMA: dict[str, pl.DataType] = {
    "packet_counter": pl.Int64(),
    **{
        f"{q}_{a}_{u}": pl.Float64() for q, u in (("accel", "mps2"), ("gyro", "rps")) for a in "xyz"
    },
}
_RTK_NED_SCHEMA: dict[str, pl.DataType] = {
    "north_m": pl.Float64(),
    "east_m": pl.Float64(),
    "down_m": pl.Float64(),
    "epoch": pl.Int64(),
    "quality": pl.Utf8(),
    "interpolated": pl.Boolean(),
}
SYNCED_IMU_CHANNELS = (
    "accel_x_mps2",
    "accel_y_mps2",
    "accel_z_mps2",
    "gyro_x_rps",
    "gyro_y_rps",
    "gyro_z_rps",
)


@reads_file("MCAP file")
def read_synced(path: Path) -> SyncedRecording:
    """Read a synced-contract MCAP into arrays and check the contract.

    Raises:
        InputFormatError: not a synced MCAP, or an IMU without exactly 12
            samples per RTK epoch.
    """
    path = Path(path)
    contents, rec, imu_topics = _open_contract(path, "synced", "a synced MCAP")
    layout = {t: _SYNCED_IMU_SCHEMA for t in imu_topics}
    layout[TOPIC_RTK_NED] = _RTK_NED_SCHEMA
    frames = read_topic_frames(path, [TOPIC_RTK_NED, *imu_topics], layout)
    ned = frames[TOPIC_RTK_NED]
    m = ned.height
    imu: dict[str, npt.NDArray[np.float64]] = {}
    times: dict[str, npt.NDArray[np.int64]] = {}
    index: dict[str, npt.NDArray[np.int64]] = {}
    for topic in imu_topics:
        frame = frames[topic]
        imu_id = topic[len(IMU_TOPIC_PREFIX) :]
        if frame.height != SAMPLES_PER_EPOCH * m:
            raise InputFormatError(
                path,
                None,
                f"{topic}: {frame.height} samples for {m} RTK epochs; the synced contract needs "
                f"exactly {SAMPLES_PER_EPOCH} per epoch ({SAMPLES_PER_EPOCH * m})",
            )
        imu[imu_id] = frame.select(SYNCED_IMU_CHANNELS).to_numpy().astype(np.float64)
        times[imu_id] = frame["log_time_ns"].to_numpy()
        index[imu_id] = frame["packet_counter"].to_numpy()
    return SyncedRecording(
        name=rec.get("name", path.stem),
        epoch_ns=ned["log_time_ns"].to_numpy(),
        ned_m=ned.select("north_m", "east_m", "down_m").to_numpy().astype(np.float64),
        quality=ned["quality"].to_list(),
        interpolated=ned["interpolated"].to_numpy().astype(bool),
        imu=imu,
        imu_time_ns=times,
        source_index=index,
        metadata=contents.metadata,
    )


# ---------------------------------------------------------------------------
# Reading the raw contract back


@dataclass(frozen=True)
class RawImuStream:
    """One ``/imu/<ID>`` channel of a raw MCAP, as arrays.

    Attributes:
        device_time_ns: int64 (N,) unwrapped SampleTimeFine, device clock.
        packet_counter: int64 (N,) DOT PacketCounter.
        sample_time_fine_us: int64 (N,) raw SampleTimeFine.
        accel_mps2: float64 (N, 3) sensor frame.
        gyro_dps: float64 (N, 3) sensor frame, deg/s.
        metadata: channel metadata (clock, sync status, source file).
    """

    device_time_ns: npt.NDArray[np.int64]
    packet_counter: npt.NDArray[np.int64]
    sample_time_fine_us: npt.NDArray[np.int64]
    accel_mps2: npt.NDArray[np.float64]
    gyro_dps: npt.NDArray[np.float64]
    metadata: dict[str, str]


@dataclass(frozen=True)
class RawRecording:
    """A raw MCAP read back: IMU streams and the RTK fixes (UTC ns, WGS84)."""

    path: Path
    name: str
    imus: dict[str, RawImuStream]
    rtk_utc_ns: npt.NDArray[np.int64]
    latitude_deg: npt.NDArray[np.float64]
    longitude_deg: npt.NDArray[np.float64]
    height_m: npt.NDArray[np.float64]
    quality: list[str]
    dot_preamble: dict[str, dict[str, str]]
    metadata: dict[str, dict[str, str]]
    sigma_neu_m: npt.NDArray[np.float64] | None = None  # (M, 3) stated 1-sigma, NaN if not stated


@reads_file("MCAP file")
def read_raw(path: Path) -> RawRecording:
    """Read a raw-contract MCAP (``ingest`` output) into arrays.

    Raises:
        InputFormatError: not a raw MCAP, or no IMU or RTK channel.
    """
    path = Path(path)
    contents, rec, imu_topics = _open_contract(path, "raw", "a raw MCAP from ingest")
    if not imu_topics:
        raise InputFormatError(path, None, "no /imu/<ID> channel")
    for needed in (TOPIC_RTK_FIX, TOPIC_RTK_STATUS):
        if needed not in contents.topics or contents.topics[needed][2] == 0:
            raise InputFormatError(path, None, f"no RTK fixes ({needed} missing or empty)")
    frames = read_topic_frames(path, [*imu_topics, TOPIC_RTK_FIX, TOPIC_RTK_STATUS])
    imus: dict[str, RawImuStream] = {}
    for topic in imu_topics:
        f = frames[topic]
        # log_time = device time + the coarse UTC offset of ingest (0 in files before it).
        offset = int(contents.topics[topic][1].get("log_time_offset_ns", "0"))
        imus[topic[len(IMU_TOPIC_PREFIX) :]] = RawImuStream(
            device_time_ns=f["log_time_ns"].to_numpy() - offset,
            packet_counter=f["packet_counter"].to_numpy().astype(np.int64),
            sample_time_fine_us=f["sample_time_fine_us"].to_numpy().astype(np.int64),
            accel_mps2=f.select("accel_x_mps2", "accel_y_mps2", "accel_z_mps2").to_numpy(),
            gyro_dps=f.select("gyro_x_dps", "gyro_y_dps", "gyro_z_dps").to_numpy(),
            metadata=contents.topics[topic][1],
        )
    fix = frames[TOPIC_RTK_FIX]
    status = frames[TOPIC_RTK_STATUS]
    preamble = json.loads(rec.get("dot_preamble", "{}"))
    return RawRecording(
        path=path,
        name=rec.get("name", path.stem),
        imus=imus,
        rtk_utc_ns=fix["log_time_ns"].to_numpy(),
        latitude_deg=fix["latitude"].to_numpy().astype(np.float64),
        longitude_deg=fix["longitude"].to_numpy().astype(np.float64),
        height_m=fix["altitude"].to_numpy().astype(np.float64),
        quality=status["quality"].to_list(),
        dot_preamble=preamble,
        metadata=contents.metadata,
        sigma_neu_m=_stated_sigmas(fix),
    )


def _stated_sigmas(fix: pl.DataFrame) -> npt.NDArray[np.float64]:
    """(M, 3) north, east, up 1-sigma (m) of fixes with covariance type 2; NaN otherwise."""
    out = np.full((fix.height, 3), np.nan)
    if "position_covariance" not in fix.columns or fix.height == 0:
        return out
    cov = np.asarray(fix["position_covariance"].to_list(), dtype=np.float64).reshape(-1, 9)
    known = fix["position_covariance_type"].to_numpy() == 2
    diag = np.sqrt(cov[:, [4, 0, 8]])  # ENU row-major: east [0], north [4], up [8]
    out[known] = diag[known]
    return out
