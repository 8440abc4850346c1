"""The raw MCAP contract (``ingest``): the readers' records in, the device's own clocks.

``/imu/<ID>`` per DOT sensor (``morpinet_msgs/msg/RawImu`` in CDR, a flat ROS 2 type of
the export's columns; ``morpinet.RawImu`` JSON for an export with a text column), sensor
frame, native units, log_time = unwrapped SampleTimeFine ns + a coarse UTC offset from
ingest (``log_time_offset_ns`` in the channel metadata); ``/rtk/fix``
(``foxglove.LocationFix``) and ``/rtk/status`` (``morpinet.RtkStatus``) at UTC ns.
Metadata records ``recording`` and ``ingest_report`` (see ``schemas/metadata.*.json``).

The writer takes the readers' records through the small protocols below (what it reads
of them), so this layer does not depend on the readers' modules.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Generic, Protocol, TypeVar

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.core.digest import file_record
from morpinet_data.core.schema_files import schema_bytes as _schema_bytes
from morpinet_data.core.timebase import NS_PER_S
from morpinet_data.errors import InputFormatError, reads_file
from morpinet_data.mcap.cdr import FlatMessage, parse_flat_msg
from morpinet_data.mcap.contract import (
    MCAP_ZSTD_LEVEL,
    SCHEMA_LOCATION_FIX,
    SCHEMA_RAW_IMU,
    SCHEMA_RAW_IMU_ROS2,
    SCHEMA_RTK_STATUS,
    cdr_payloads,
    open_contract,
    recording_meta,
)
from morpinet_data.mcap.names import (
    CDR_ENCODING,
    IMU_TOPIC_PREFIX,
    MESSAGE_ENCODING,
    ROS2MSG_ENCODING,
    SCHEMA_ENCODING,
    TOPIC_RTK_FIX,
    TOPIC_RTK_STATUS,
    imu_topic,
)
from morpinet_data.mcap.payloads import PayloadArray, json_payloads
from morpinet_data.mcap.reader import read_topic_frames
from morpinet_data.mcap.writer import ChannelStream, write_mcap

__all__ = [
    "SIGMA_COLUMNS",
    "ClockPlacement",
    "EncodedExport",
    "EncodedFixes",
    "GnssFixes",
    "ImuExport",
    "RawImuStream",
    "RawRecording",
    "encode_export",
    "encode_fixes",
    "raw_imu_msg",
    "read_raw",
    "rtk_channels",
    "write_raw_contract",
]


class IngestReport(Protocol):
    """A reader's accounting of its input (rows or lines kept, dropped, why)."""

    def to_json(self) -> dict[str, object]: ...


class ImuExport(Protocol):
    """What the raw contract reads of a parsed DOT export (``ingest.dot_csv.DotExport``).

    ``data``: one row per kept sample, ``line`` and ``device_time_ns`` (int64, the
    unwrapped device clock) first, then the export's columns under their field names.
    """

    @property
    def path(self) -> Path: ...
    @property
    def imu_id(self) -> str: ...
    @property
    def preamble(self) -> dict[str, str]: ...
    @property
    def data(self) -> pl.DataFrame: ...
    @property
    def report(self) -> IngestReport: ...
    @property
    def device_tag(self) -> str | None: ...
    @property
    def sync_status(self) -> str | None: ...


class GnssFixes(Protocol):
    """What the ``/rtk`` channels read of a parsed RTK log (``ingest.rtk.RtkFixes``):
    ``data`` has the columns of the readers' fixes schema, sorted by ``utc_ns``."""

    @property
    def format(self) -> str: ...
    @property
    def time_source(self) -> str: ...
    @property
    def height_ref(self) -> str: ...
    @property
    def data(self) -> pl.DataFrame: ...


class RtkLog(GnssFixes, Protocol):
    """A parsed RTK log with its source file and accounting."""

    @property
    def path(self) -> Path: ...
    @property
    def report(self) -> IngestReport: ...


class ClockPlacement(Protocol):
    """How one IMU's samples are placed on UTC (``ingest.timeline.ImuTimeline``)."""

    @property
    def offset_ns(self) -> int: ...
    def metadata(self) -> dict[str, str]: ...


E = TypeVar("E", bound=ImuExport)
F = TypeVar("F", bound=RtkLog)

# Approximate 1-sigma horizontal accuracy per fix quality (m), for LocationFix covariance.
_SIGMA_M = {"fixed": 0.02, "float": 0.3, "dgps": 1.0, "single": 3.0, "none": 100.0}
SIGMA_COLUMNS = ("sigma_north_m", "sigma_east_m", "sigma_up_m")  # optional, from the RTK log
# LocationFix ``color`` by fix quality (the Map panel colours each fix with it).
_FIX_COLOUR = {
    "fixed": '{"r":0.1,"g":0.75,"b":0.2,"a":1}',  # green
    "float": '{"r":1,"g":0.65,"b":0,"a":1}',  # orange
    "dgps": '{"r":0.2,"g":0.45,"b":1,"a":1}',  # blue
    "single": '{"r":0.9,"g":0.1,"b":0.1,"a":1}',  # red
    "none": '{"r":0.5,"g":0.5,"b":0.5,"a":1}',  # grey
}


def _fix_covariance(columns: Sequence[str]) -> tuple[pl.Expr, pl.Expr, pl.Expr, pl.Expr]:
    """East, north, up variances (m^2) and the covariance type of each fix: expressions
    over a fixes frame with ``columns``.

    Type 2 (DIAGONAL_KNOWN) where the log states 1-sigma values (RTKLIB sdn/sde/sdu,
    NMEA GST: columns ``sigma_north_m``, ``sigma_east_m``, ``sigma_up_m``); else
    type 1 (APPROXIMATED) from the per-quality default :data:`_SIGMA_M`
    (horizontal sigma; vertical twice that).
    """
    sigma = pl.col("quality").replace_strict(_SIGMA_M, return_dtype=pl.Float64)
    ve, vn, vu = sigma * sigma, sigma * sigma, sigma * sigma * 4.0
    if not all(c in columns for c in SIGMA_COLUMNS):
        return ve, vn, vu, pl.repeat(1, pl.len(), dtype=pl.Int64)
    sn, se, su = (pl.col(c) for c in SIGMA_COLUMNS)
    known = (
        sn.is_finite() & se.is_finite() & su.is_finite() & (sn >= 0) & (se >= 0) & (su >= 0)
    ).fill_null(False)
    return (
        pl.when(known).then(se * se).otherwise(ve),
        pl.when(known).then(sn * sn).otherwise(vn),
        pl.when(known).then(su * su).otherwise(vu),
        pl.when(known).then(2).otherwise(1).cast(pl.Int64),
    )


def rtk_channels(fixes: GnssFixes) -> list[ChannelStream]:
    """``/rtk/fix`` (``foxglove.LocationFix``) and ``/rtk/status`` of ``fixes``, at UTC."""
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
    if "position_covariance" in d.columns:  # stated in full by the source (a ROS NavSatFix)
        cov = d["position_covariance"].to_numpy().reshape(-1, 9).tolist()
        fix_frame = fix_frame.with_columns(
            pl.Series("position_covariance", ["[" + ",".join(map(repr, r)) + "]" for r in cov]),
            d["position_covariance_type"].alias("position_covariance_type"),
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


@dataclass(frozen=True)
class EncodedExport(Generic[E]):
    """A parsed DOT export with its raw-contract messages and provenance record.

    Attributes:
        export: the parsed export.
        payloads: one message per kept row (:func:`encode_export`): CDR of
            ``msg_text``, or JSON where ``msg_text`` is None.
        record: the source file's :func:`file_record`.
        msg_text: the ``.msg`` definition of the export's ``morpinet_msgs/msg/RawImu``
            (its columns); None: the export's messages are JSON (``morpinet.RawImu``).
    """

    export: E
    payloads: PayloadArray
    record: dict[str, object]
    msg_text: bytes | None = None


@dataclass(frozen=True)
class EncodedFixes(Generic[F]):
    """A parsed RTK log with its raw-contract channels and provenance record."""

    fixes: F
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


def encode_export(export: E) -> EncodedExport[E]:
    """The raw ``/imu/<id>`` messages of ``export`` (one per row) and its file record.

    CDR of a flat ``morpinet_msgs/msg/RawImu`` of the export's columns
    (:func:`raw_imu_msg`); JSON (``morpinet.RawImu``) for an export with a text column.
    """
    columns = export.data.drop("line", "device_time_ns")
    typed = _raw_imu_type(columns)
    if typed is None:
        return EncodedExport(export, json_payloads(columns), file_record(export.path))
    text, msg = typed
    payloads = cdr_payloads(msg, {n: columns[n].to_numpy() for n in columns.columns})
    return EncodedExport(export, payloads, file_record(export.path), text)


def encode_fixes(fixes: F) -> EncodedFixes[F]:
    """The raw RTK channels of ``fixes`` (``/rtk/fix``, ``/rtk/status``) and its file record."""
    return EncodedFixes(fixes, rtk_channels(fixes), file_record(fixes.path))


def _imu_channel(enc: EncodedExport[E], placement: ClockPlacement) -> ChannelStream:
    """The ``/imu/<ID>`` raw channel of one encoded export, at its coarse UTC placement."""
    e = enc.export
    cdr = enc.msg_text is not None
    return ChannelStream(
        imu_topic(e.imu_id),
        SCHEMA_RAW_IMU_ROS2 if cdr else SCHEMA_RAW_IMU,
        enc.msg_text if enc.msg_text is not None else _schema_bytes(SCHEMA_RAW_IMU),
        e.data["device_time_ns"].to_numpy() + placement.offset_ns,
        enc.payloads,
        {
            "clock": f"dot_device:{e.device_tag or e.imu_id}",
            "clock_note": "device time = unwrapped SampleTimeFine (us) * 1000 "
            "= log_time - log_time_offset_ns",
            **placement.metadata(),
            "frame": "dot_sensor (z up)",
            "imu_id": e.imu_id,
            "source": e.path.name,
            "sync_status": e.sync_status or "unknown",
        },
        schema_encoding=ROS2MSG_ENCODING if cdr else SCHEMA_ENCODING,
        message_encoding=CDR_ENCODING if cdr else MESSAGE_ENCODING,
    )


def _raw_metadata(
    recording: str, encoded: Sequence[EncodedExport[E]], rtk: EncodedFixes[F]
) -> dict[str, str]:
    """The raw contract's ``recording`` metadata: units, frames, time base, sources."""
    exports, fixes = [e.export for e in encoded], rtk.fixes
    ids = [e.imu_id for e in exports]
    return recording_meta(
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


def write_raw_contract(
    out: Path,
    recording: str,
    encoded: Sequence[EncodedExport[E]],
    rtk: EncodedFixes[F],
    timeline: Mapping[str, ClockPlacement],
) -> None:
    """Write the raw contract for one recording, atomically, from exports and fixes
    already encoded (:func:`encode_export`, :func:`encode_fixes`).

    Args:
        out: the ``.mcap`` to create.
        recording: recording name (e.g. ``g``).
        encoded: one encoded DOT export per IMU (ids unique).
        rtk: the encoded RTK log.
        timeline: IMU id -> its coarse UTC placement (log time = device time + offset).
    """
    exports, fixes = [e.export for e in encoded], rtk.fixes
    ids = [e.imu_id for e in exports]
    if len(set(ids)) != len(ids):
        raise InputFormatError(out, None, f"IMU ids must be unique, got {ids}")
    channels = [_imu_channel(enc, timeline[enc.export.imu_id]) for enc in encoded]
    channels.extend(rtk.channels)
    meta = _raw_metadata(recording, encoded, rtk)
    report = {f"imu/{e.imu_id}": json.dumps(e.report.to_json()) for e in exports}
    report["rtk"] = json.dumps(fixes.report.to_json())
    write_mcap(
        out, channels, [("recording", meta), ("ingest_report", report)], zstd_level=MCAP_ZSTD_LEVEL
    )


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
    contents, rec, imu_topics = open_contract(path, "raw", "a raw MCAP from ingest")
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
