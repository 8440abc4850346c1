"""The synced MCAP contract (``sync``, ``import-published``): one time base, body frame, SI.

``/imu/<ID>`` (``morpinet_msgs/msg/SyncedImu``, a flat ROS 2 message in CDR: body frame,
m/s^2 and rad/s) and ``/rtk/ned`` (``morpinet.RtkNed``, JSON) on one time base, exactly
12 IMU samples per RTK epoch for every IMU: sample ``12 k + j`` is logged at epoch ``k``'s
time plus ``j / 120 s`` (rounded to the ns); ``/rtk/pose`` and ``/tf`` show the RTK track
in Foxglove. Synced files of contract version 1 (JSON IMU messages, ``morpinet.SyncedImu``)
are still read. Metadata records ``recording`` and ``ingest_report`` (see
``schemas/metadata.*.json``), plus ``sync_report`` for a recording synced from raw files.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.core.digest import file_record
from morpinet_data.core.rates import SAMPLES_PER_EPOCH
from morpinet_data.core.schema_files import msg_bytes
from morpinet_data.core.schema_files import schema_bytes as _schema_bytes
from morpinet_data.core.timebase import NS_PER_S
from morpinet_data.errors import InputFormatError, reads_file
from morpinet_data.mcap.cdr import FlatMessage, decode_flat, parse_flat_msg
from morpinet_data.mcap.contract import (
    MCAP_ZSTD_LEVEL,
    SCHEMA_RTK_NED,
    SCHEMA_SYNCED_IMU,
    cdr_payloads,
    open_contract,
    recording_meta,
)
from morpinet_data.mcap.foxglove import (
    FRAME_NED,
    frame_transform,
    pose_payloads,
    schema_bytes,
    yaw_quaternion_ned,
)
from morpinet_data.mcap.names import (
    CDR_ENCODING,
    IMU_TOPIC_PREFIX,
    ROS2MSG_ENCODING,
    TOPIC_RTK_NED,
    TOPIC_RTK_POSE,
    TOPIC_TF,
    imu_topic,
)
from morpinet_data.mcap.payloads import json_payloads
from morpinet_data.mcap.raw import SIGMA_COLUMNS, RawRecording, rtk_channels
from morpinet_data.mcap.reader import read_topic_frames
from morpinet_data.mcap.writer import ChannelStream, write_mcap

__all__ = [
    "IMU_RATE_HZ",
    "RTK_PERIOD_NS",
    "SAMPLES_PER_EPOCH",
    "SYNCED_IMU_CHANNELS",
    "ImuBody",
    "SyncedRecording",
    "decode_synced_imu",
    "imu_sample_times_ns",
    "read_synced",
    "synced_channels",
    "synced_imu_channel",
    "synced_imu_type",
    "write_synced_mcap",
]

IMU_RATE_HZ = 120
RTK_PERIOD_NS = NS_PER_S // 10
# Per IMU id: (packet_counter (N,), (N, 6) body values), the /imu/<ID> channels' contents.
ImuBody = Mapping[str, tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]]
SYNCED_IMU_CHANNELS = (
    "accel_x_mps2",
    "accel_y_mps2",
    "accel_z_mps2",
    "gyro_x_rps",
    "gyro_y_rps",
    "gyro_z_rps",
)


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


def decode_synced_imu(
    payloads: Sequence[bytes],
) -> dict[str, npt.NDArray[np.int64] | npt.NDArray[np.float64]]:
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
        cdr_payloads(synced_imu_type(), cols),
        metadata,
        schema_encoding=ROS2MSG_ENCODING,
        message_encoding=CDR_ENCODING,
    )


def synced_channels(
    imus: ImuBody,
    epoch_ns: npt.NDArray[np.int64],
    ned_m: npt.NDArray[np.float64],
    quality: Sequence[str] | str,
    interpolated: npt.NDArray[np.bool_] | None = None,
) -> list[ChannelStream]:
    """Every channel of the synced contract but ``/rtk/fix``: the IMUs, ``/rtk/ned`` (one
    ``quality`` for all epochs, or one each), ``/rtk/pose`` and ``/tf``."""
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


def _ned_pose_channels(
    epoch_ns: npt.NDArray[np.int64], ned_m: npt.NDArray[np.float64]
) -> list[ChannelStream]:
    """The ``/rtk/ned`` track in well-known schemas: ``/rtk/pose`` and ``/tf`` (enu -> ned).

    ``/rtk/pose`` (``foxglove.PoseInFrame``, frame ``ned``): the RTK position of each
    epoch, oriented along the direction of travel (from the step to the next epoch;
    held through steps under 1 cm, so a static antenna does not spin).
    """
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


@dataclass(frozen=True)
class _FixesOfRaw:
    """The geodetic fixes of a raw recording, as the ``/rtk/fix`` channel reads them."""

    data: pl.DataFrame
    format: str = "raw mcap"
    time_source: str = "UTC (from the raw MCAP)"
    height_ref: str = "ellipsoid"

    @classmethod
    def of(cls, raw: RawRecording) -> _FixesOfRaw:
        n = raw.rtk_utc_ns.size
        sigmas = (
            {c: raw.sigma_neu_m[:, i] for i, c in enumerate(SIGMA_COLUMNS)}
            if raw.sigma_neu_m is not None
            else {}
        )
        return cls(
            pl.DataFrame(
                {
                    "utc_ns": raw.rtk_utc_ns,
                    "latitude_deg": raw.latitude_deg,
                    "longitude_deg": raw.longitude_deg,
                    "height_m": raw.height_m,
                    "quality": raw.quality,
                    "quality_code": np.zeros(n, np.int64),
                    "satellites": np.zeros(n, np.int64),
                    "hdop": np.full(n, np.nan),
                    "line": np.ones(n, np.int64),
                    "text": [""] * n,
                    **sigmas,
                },
            )
        )


def write_synced_mcap(
    out: Path,
    raw: RawRecording,
    epoch_ns: npt.NDArray[np.int64],
    ned_m: npt.NDArray[np.float64],
    quality: Sequence[str],
    interpolated: npt.NDArray[np.bool_],
    imus: ImuBody,
    origin: tuple[float, float, float],
    origin_utc_ns: int,
    sync_report: Mapping[str, object],
) -> None:
    """Write the synced contract for a recording synchronized from raw files, atomically.

    Adds to the published-import contract: ``/rtk/fix`` (the raw geodetic fixes
    at UTC), the NED origin (WGS84) in ``recording.ned_origin``, and the
    ``sync_report`` metadata record (clock models, spans, grid policy).
    """
    channels = synced_channels(imus, epoch_ns, ned_m, quality, interpolated)
    channels.append(rtk_channels(_FixesOfRaw.of(raw))[0])
    raw_rec = raw.metadata.get("recording", {})
    sources = [Path(f["path"]) for f in json.loads(raw_rec.get("source_files", "[]"))]
    present = [p for p in sources if p.exists()]
    meta = recording_meta(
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


@reads_file("MCAP file")
def read_synced(path: Path) -> SyncedRecording:
    """Read a synced-contract MCAP into arrays and check the contract.

    Raises:
        InputFormatError: not a synced MCAP, or an IMU without exactly 12
            samples per RTK epoch.
    """
    path = Path(path)
    contents, rec, imu_topics = open_contract(path, "synced", "a synced MCAP")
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
