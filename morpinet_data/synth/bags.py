"""ROS 2 bags made from this project's real recordings (test inputs for ``ingest --bag``).

How a bag derives from the real data (trajectory g of ``data/sample``: the raw DOT
exports of IMUs 4 and 5 and the RTK log rebuilt from the published track):

* each DOT sample becomes one ``sensor_msgs/msg/Imu`` on ``/imu/<ID>/data`` in the
  REP-103 frame: ``msg = diag(-1, -1, 1) @ sensor`` (the inverse of what ingest does
  for ``flu``: ``sensor = diag(-1, 1, -1) @ diag(1, -1, -1) @ msg``), gyro deg/s ->
  rad/s (``deg2rad``), accel as is; orientation none (``orientation_covariance[0] = -1``,
  REP-145: the exports' quaternions are the DOT filter's, not a ROS orientation);
* ``header.stamp`` = the sample's device time (unwrapped SampleTimeFine, ns) plus the
  offset ingest's timeline gives the CSV path (one offset for both IMUs: they share the
  DOT clock), so the bag's IMUs sit where the CSV path's raw MCAP puts them;
  the log time is the stamp plus :data:`LATENCY_NS` (a recorder's receive delay);
* each RTK epoch becomes one ``sensor_msgs/msg/NavSatFix`` on ``/gnss/fix``, stamped at
  its UTC: status 2 (GBAS) for fixed and float, 1 (SBAS) for DGPS, 0 for single, -1 for
  none; the covariance the CSV path's ``/rtk/fix`` states (type 1, the per-quality
  default; type 2 with the log's sigmas);
* or (``gnss="sentence"``) each line of the NMEA log (``fixes.path``) becomes one
  ``nmea_msgs/msg/Sentence`` on ``/gnss/sentence`` (type registered from its ``.msg``
  definition, :data:`~morpinet_data.ingest.ros2.bag.SENTENCE_MSG`), stamped at the
  sentence's own UTC (its time of day on the recording's date), as ``nmea_navsat_driver``
  does; ``gnss="none"``: no GNSS topic;
* other rates (``imu_hz``, ``gnss_hz``): the IMU resampled from the 120 Hz samples with
  the windowed-sinc interpolator of ``ingest/ros2/resample.py`` (``rate/120`` of the
  samples), the GNSS decimated to every ``10/gnss_hz``-th epoch;
* ``span_s``: only the first ``span_s`` seconds of every topic (from the first RTK
  epoch), for tests that need a bag, not the trajectory.

Written with ``rosbags`` (``Writer``, rosbag2 version 8, MCAP or SQLite 3 storage).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from morpinet_data.ingest.dot_csv import DotExport
from morpinet_data.ingest.ros2.bag import (
    IMU_TYPE,
    NAVSATFIX_TYPE,
    SENTENCE_MSG,
    SENTENCE_TYPE,
    imu_cdr,
    require_rosbags,
)
from morpinet_data.ingest.ros2.resample import resample_imu, resample_kernel
from morpinet_data.ingest.rtk import RtkFixes
from morpinet_data.ingest.timeline import ImuClock, estimate_imu_timeline

__all__ = ["FLU_FROM_SENSOR", "GNSS_KINDS", "LATENCY_NS", "write_recording_bag"]

FLU_FROM_SENSOR = np.array([-1.0, -1.0, 1.0])  # diagonal: REP-103 message = this * DOT sensor
LATENCY_NS = 1_000_000
GNSS_KINDS = ("navsatfix", "sentence", "none")
_STATUS = {"fixed": 2, "float": 2, "dgps": 1, "single": 0, "none": -1}
_SIGMA_M = {"fixed": 0.02, "float": 0.3, "dgps": 1.0, "single": 3.0, "none": 100.0}
_Stream = tuple[str, str, list[tuple[int, bytes]]]  # (topic, type, [(log time ns, CDR)])


def _imu_offset_ns(exports: Mapping[str, DotExport], fixes: RtkFixes) -> int:
    clocks = [
        ImuClock(i, int(e.data["device_time_ns"][0]), int(e.data["device_time_ns"][-1]), {})
        for i, e in exports.items()
    ]
    utc = fixes.data["utc_ns"]
    tl = estimate_imu_timeline(clocks, int(utc[0]), int(utc[-1]))
    offsets = {t.offset_ns for t in tl.values()}
    return min(offsets)


def _navsatfix(fixes: RtkFixes, every: int, store: object) -> list[tuple[int, bytes]]:
    from rosbags.typesys.stores.ros2_humble import (
        builtin_interfaces__msg__Time as Time,
    )
    from rosbags.typesys.stores.ros2_humble import (
        sensor_msgs__msg__NavSatFix as NavSatFix,
    )
    from rosbags.typesys.stores.ros2_humble import (
        sensor_msgs__msg__NavSatStatus as NavSatStatus,
    )
    from rosbags.typesys.stores.ros2_humble import (
        std_msgs__msg__Header as Header,
    )

    d = fixes.data[::every]
    sig = [c for c in ("sigma_north_m", "sigma_east_m", "sigma_up_m") if c in d.columns]
    out = []
    for k, row in enumerate(d.iter_rows(named=True)):
        t = int(row["utc_ns"])
        q = str(row["quality"])
        s = _SIGMA_M.get(q, 100.0)
        ve, vn, vu, ctype = s * s, s * s, 4 * s * s, 1
        if len(sig) == 3 and all(np.isfinite(row[c]) and row[c] >= 0 for c in sig):
            vn, ve, vu, ctype = row[sig[0]] ** 2, row[sig[1]] ** 2, row[sig[2]] ** 2, 2
        msg = NavSatFix(
            header=Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="gnss"),
            status=NavSatStatus(status=_STATUS.get(q, -1), service=1),
            latitude=float(row["latitude_deg"]),
            longitude=float(row["longitude_deg"]),
            altitude=float(row["height_m"]),
            position_covariance=np.array([ve, 0, 0, 0, vn, 0, 0, 0, vu], dtype=np.float64),
            position_covariance_type=ctype,
        )
        out.append((t + LATENCY_NS // 4 + k % 3, bytes(store.serialize_cdr(msg, NAVSATFIX_TYPE))))  # type: ignore[attr-defined]
    return out


def _sentences(fixes: RtkFixes, store: Any) -> list[tuple[int, bytes]]:
    """Every line of the NMEA log as (log time, Sentence CDR), stamped at its own UTC."""
    import datetime as dt
    import gzip

    from rosbags.typesys import get_types_from_msg

    if SENTENCE_TYPE not in store.fielddefs:
        store.register(get_types_from_msg(SENTENCE_MSG, SENTENCE_TYPE))
    raw = Path(fixes.path).read_bytes()
    if raw[:2] == b"\x1f\x8b":
        raw = gzip.decompress(raw)
    day0 = int(fixes.data["utc_ns"][0]) // 86_400_000_000_000 * 86_400_000_000_000
    cls = store.types[SENTENCE_TYPE]
    header, stamp_cls = (
        store.types["std_msgs/msg/Header"],
        store.types["builtin_interfaces/msg/Time"],
    )
    out: list[tuple[int, bytes]] = []
    t, same = day0, 0
    for line in raw.decode("ascii").splitlines():
        if not line.strip():
            continue
        tod = line.split(",")[1] if line.count(",") else ""
        if len(tod) >= 6 and tod[:6].isdigit():
            secs = int(tod[:2]) * 3600 + int(tod[2:4]) * 60 + float(tod[4:])
            t_new = day0 + round(secs * 1e9)
            same = same + 1 if t_new == t else 0
            t = t_new
        else:
            same += 1
        msg = cls(
            header=header(stamp=stamp_cls(sec=t // 10**9, nanosec=t % 10**9), frame_id="gnss"),
            sentence=line.strip(),
        )
        # Received in the log's order: the sentences of one epoch 1 ns apart.
        out.append((t + LATENCY_NS // 4 + same, bytes(store.serialize_cdr(msg, SENTENCE_TYPE))))
    if not out or dt.datetime.fromtimestamp(out[0][0] / 1e9, tz=dt.UTC).year < 2000:
        raise ValueError(f"{fixes.path}: no NMEA sentences with a time of day")
    return out


def write_recording_bag(
    out: Path,
    exports: Mapping[str, DotExport],
    fixes: RtkFixes,
    imu_hz: float = 120.0,
    gnss_hz: float = 10.0,
    storage: str = "mcap",
    gnss: str = "navsatfix",
    span_s: float | None = None,
) -> Path:
    """Write a rosbag2 folder ``out`` from DOT exports (id -> export) and an RTK log.

    See the module docstring for how every field derives from the real data
    (``gnss``: one of :data:`GNSS_KINDS`; ``exports`` may be empty: a bag without IMU).
    ``out`` must not exist (rosbags' writer refuses it). Returns ``out``.
    """
    if gnss not in GNSS_KINDS:
        raise ValueError(f"gnss {gnss!r}: expected one of {', '.join(GNSS_KINDS)}")
    require_rosbags("writing a ROS 2 bag")
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    every = round(10 / gnss_hz)
    if every < 1 or abs(10 / every - gnss_hz) > 1e-9:
        raise ValueError(f"gnss_hz {gnss_hz}: expected 10 / n for a whole n")
    offset = _imu_offset_ns(exports, fixes) if exports else 0
    anchor = min((int(e.data["device_time_ns"][0]) for e in exports.values()), default=0) + offset
    streams = [_imu_stream(i, e, offset, anchor, imu_hz, store) for i, e in exports.items()]
    if gnss == "navsatfix":
        streams.append(("/gnss/fix", NAVSATFIX_TYPE, _navsatfix(fixes, every, store)))
    elif gnss == "sentence":
        streams.append(("/gnss/sentence", SENTENCE_TYPE, _sentences(fixes, store)))
    if span_s is not None:
        end = int(fixes.data["utc_ns"][0]) + round(span_s * 1e9)
        streams = [(topic, kind, [m for m in msgs if m[0] <= end]) for topic, kind, msgs in streams]
    _write(Path(out), storage, store, streams)
    return Path(out)


def _grid(anchor: int, lo: int, hi: int, hz: float) -> npt.NDArray[np.int64]:
    k0 = int(np.ceil((lo - anchor) * hz / 1e9))
    k1 = int(np.floor((hi - anchor) * hz / 1e9))
    k = np.arange(max(k0, 0), k1 + 1, dtype=np.int64)
    return anchor + np.rint(k * 1e9 / hz).astype(np.int64)


def _imu_stream(
    imu_id: str, e: DotExport, offset_ns: int, anchor_ns: int, imu_hz: float, store: Any
) -> _Stream:
    """One DOT export as ``/imu/<ID>/data`` Imu messages (REP-103, rad/s; resampled to
    ``imu_hz`` on the grid from ``anchor_ns``), logged :data:`LATENCY_NS` after their stamps."""
    d = e.data
    t = d["device_time_ns"].to_numpy().astype(np.int64) + offset_ns
    acc = d.select("accel_x_mps2", "accel_y_mps2", "accel_z_mps2").to_numpy() * FLU_FROM_SENSOR
    gyr = (
        np.deg2rad(d.select("gyro_x_dps", "gyro_y_dps", "gyro_z_dps").to_numpy()) * FLU_FROM_SENSOR
    )
    if abs(imu_hz - 120.0) > 1e-9:
        _, half = resample_kernel(120.0, imu_hz)
        g = _grid(anchor_ns, int(t[0]) + half, int(t[-1]) - half, imu_hz)
        vals = resample_imu(t, np.column_stack([acc, gyr]), g, 120.0, imu_hz)
        t, acc, gyr = g, vals[:, :3], vals[:, 3:]
    no_cov = np.zeros(9)
    no_cov[0] = -1.0
    payloads = imu_cdr(
        t,
        f"imu_{imu_id}",
        np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1)),
        no_cov,
        gyr,
        np.diag([1e-5] * 3).ravel(),
        acc,
        np.diag([1e-3] * 3).ravel(),
    )
    ref: Any = store.deserialize_cdr(payloads[0], IMU_TYPE)  # the packer agrees with rosbags
    if ref.linear_acceleration.z != acc[0, 2] or ref.header.frame_id != f"imu_{imu_id}":
        raise AssertionError("Imu CDR packing disagrees with rosbags")
    return (
        f"/imu/{imu_id}/data",
        IMU_TYPE,
        list(zip((t + LATENCY_NS).tolist(), payloads, strict=True)),
    )


def _write(out: Path, storage: str, store: Any, streams: list[_Stream]) -> None:
    """The streams, merged by log time, as the rosbag2 folder ``out`` (version 8)."""
    import heapq

    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(out, version=8, storage_plugin=plugin) as writer:
        conns = {
            topic: writer.add_connection(topic, kind, typestore=store) for topic, kind, _ in streams
        }
        merged = heapq.merge(
            *[[(t, topic, raw) for t, raw in msgs] for topic, _, msgs in streams],
            key=lambda m: m[0],
        )
        for when, topic, raw in merged:
            writer.write(conns[topic], when, raw)
