"""``export-bag``: a synced or results MCAP -> a rosbag2 folder of standard ROS 2 types.

What is written (every type a stock ROS 2 install knows, so ``ros2 bag play``, rviz2,
Foxglove and ``rosbags`` read it without this package):

| topic | type | from |
|---|---|---|
| ``/imu/<ID>/data`` | ``sensor_msgs/msg/Imu`` | the synced ``/imu/<ID>`` (body FRD -> REP-103 FLU ``base_link``: ``diag(1, -1, -1)``, exact); no orientation (``orientation_covariance[0] = -1``), other covariances 0 (unknown) |
| ``/gnss/fix`` | ``sensor_msgs/msg/NavSatFix`` | ``/rtk/ned`` through ``recording.ned_origin`` (synced from raw files): status 2 fixed or float, 1 DGPS, 0 single, -1 interpolated (an outage); covariance type 1, the per-quality default |
| ``/gt/pose``, ``/<method>/<ID>/pose`` | ``geometry_msgs/msg/PoseStamped`` | ``/rtk/ned`` (synced) or the results' ``foxglove.PoseInFrame`` poses, frame ``map`` (ENU: x east, y north, z up; REP-103) |
| ``/tf`` | ``tf2_msgs/msg/TFMessage`` | ``map -> base_link`` at each ground-truth pose |
| ``/morpinet/imu/<ID>`` | ``morpinet_msgs/msg/SyncedImu`` | the synced IMU messages as they are (CDR, their ``.msg`` embedded): the body-frame values and ``packet_counter`` (the source sample of each), which no standard type holds |

Times: every message at the source message's log time; header stamps the same.
The folder is written in a hidden staging sibling and renamed into place at the end
(an existing folder is replaced only then): a failure leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import heapq
import json
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from morpinet_data.core.atomic import check_output_paths, swap_in_folder
from morpinet_data.errors import InputFormatError, MorpinetError, error_detail
from morpinet_data.ingest.ros2.bag import IMU_TYPE, NAVSATFIX_TYPE, imu_cdr, require_rosbags

__all__ = ["BODY_TO_FLU", "STORAGES", "BagExport", "export_bag"]

BODY_TO_FLU = np.array([1.0, -1.0, -1.0])  # diagonal: REP-103 FLU = this * body FRD
STORAGES = ("mcap", "sqlite3")
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
TF_TYPE = "tf2_msgs/msg/TFMessage"
SYNCED_IMU_TYPE = "morpinet_msgs/msg/SyncedImu"
_STATUS = {"fixed": 2, "float": 2, "dgps": 1, "single": 0, "none": -1}
_SIGMA_M = {"fixed": 0.02, "float": 0.3, "dgps": 1.0, "single": 3.0, "none": 100.0}
_Streams = dict[str, tuple[str, list[tuple[int, bytes]]]]  # topic -> (type, [(log ns, CDR)])


@dataclass(frozen=True)
class BagExport:
    """A written bag: its folder, storage and the message count per topic."""

    out: Path
    storage: str
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)


@dataclass
class _Source:
    """An MCAP read with the ``mcap`` reader: messages per topic, schemas, metadata."""

    topics: dict[str, list[tuple[int, bytes]]]
    schema_name: dict[str, str]
    schema_data: dict[str, bytes]
    metadata: dict[str, dict[str, str]]


def _read_mcap(path: Path) -> _Source:
    from mcap.reader import make_reader

    topics: dict[str, list[tuple[int, bytes]]] = {}
    names: dict[str, str] = {}
    data: dict[str, bytes] = {}
    meta: dict[str, dict[str, str]] = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                topics.setdefault(channel.topic, []).append((message.log_time, message.data))
                if schema is not None:
                    names[channel.topic] = schema.name
                    data[channel.topic] = schema.data
            f.seek(0)
            for m in make_reader(f).iter_metadata():
                meta[m.name] = dict(m.metadata)
    except OSError as exc:
        raise InputFormatError(path, None, f"cannot read ({exc.strerror})") from None
    except Exception as exc:  # the mcap reader's errors of a damaged file
        raise InputFormatError(path, None, f"not a readable MCAP ({error_detail(exc)})") from None
    return _Source(topics, names, data, meta)


def _synced_imu(
    msgs: list[tuple[int, bytes]],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Log times and (N, 6) body values of flat SyncedImu CDR messages (60 bytes each)."""
    t = np.array([m[0] for m in msgs], dtype=np.int64)
    raw = np.frombuffer(b"".join(m[1] for m in msgs), dtype=np.uint8).reshape(len(msgs), -1)
    if raw.shape[1] != 60:
        raise MorpinetError(f"SyncedImu messages of {raw.shape[1]} bytes, expected 60")
    vals = raw[:, 12:].copy().view("<f8")
    return t, vals


def _stamp(t: int) -> dict[str, int]:
    return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}


def _yaw_quat(yaw: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return np.column_stack(
        [np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)]
    )


class _Messages:
    """Typed message builders over a rosbags type store."""

    def __init__(self, store: Any) -> None:
        self.store = store
        self.t = store.types

    def header(self, t: int, frame: str) -> Any:
        Time = self.t["builtin_interfaces/msg/Time"]
        Header = self.t["std_msgs/msg/Header"]
        return Header(stamp=Time(**_stamp(t)), frame_id=frame)

    def pose(self, t: int, frame: str, p: Any, q: Any) -> bytes:
        T = self.t
        msg = T[POSE_TYPE](
            header=self.header(t, frame),
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=T["geometry_msgs/msg/Quaternion"](
                    x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
                ),
            ),
        )
        return bytes(self.store.serialize_cdr(msg, POSE_TYPE))

    def tf(self, t: int, parent: str, child: str, p: Any, q: Any) -> bytes:
        T = self.t
        ts = T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t, parent),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](
                    x=float(p[0]), y=float(p[1]), z=float(p[2])
                ),
                rotation=T["geometry_msgs/msg/Quaternion"](
                    x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
                ),
            ),
        )
        return bytes(self.store.serialize_cdr(T[TF_TYPE](transforms=[ts]), TF_TYPE))

    def fix(self, t: int, lat: float, lon: float, alt: float, quality: str) -> bytes:
        T = self.t
        s = _SIGMA_M.get(quality, 100.0)
        msg = T[NAVSATFIX_TYPE](
            header=self.header(t, "gnss"),
            status=T["sensor_msgs/msg/NavSatStatus"](status=_STATUS.get(quality, -1), service=1),
            latitude=float(lat),
            longitude=float(lon),
            altitude=float(alt),
            position_covariance=np.array([s * s, 0, 0, 0, s * s, 0, 0, 0, 4 * s * s], np.float64),
            position_covariance_type=1,
        )
        return bytes(self.store.serialize_cdr(msg, NAVSATFIX_TYPE))


def _ned_to_enu(n: float, e: float, d: float) -> tuple[float, float, float]:
    return e, n, -d


def _gt_streams(src: _Source, mk: _Messages, out: _Streams) -> None:
    """From a synced MCAP's ``/rtk/ned``: ``/gt/pose``, ``/tf`` and ``/gnss/fix``."""
    rows = [(t, json.loads(b)) for t, b in src.topics["/rtk/ned"]]
    t = np.array([r[0] for r in rows], np.int64)
    enu = np.array([_ned_to_enu(r["north_m"], r["east_m"], r["down_m"]) for _, r in rows])
    v = np.gradient(enu[:, :2], axis=0) if len(rows) > 1 else np.zeros((len(rows), 2))
    yaw = np.arctan2(v[:, 1], v[:, 0])
    q = _yaw_quat(yaw)
    out["/gt/pose"] = (
        POSE_TYPE,
        [(int(ti), mk.pose(int(ti), "map", p, qq)) for ti, p, qq in zip(t, enu, q, strict=True)],
    )
    out["/tf"] = (
        TF_TYPE,
        [
            (int(ti), mk.tf(int(ti), "map", "base_link", p, qq))
            for ti, p, qq in zip(t, enu, q, strict=True)
        ],
    )
    origin = json.loads(src.metadata.get("recording", {}).get("ned_origin", "null") or "null")
    if isinstance(origin, dict):
        from morpinet_data.core.frames import ned_to_geodetic

        ned = np.array([[r["north_m"], r["east_m"], r["down_m"]] for _, r in rows])
        lat, lon, h = ned_to_geodetic(
            ned, (origin["latitude_deg"], origin["longitude_deg"], origin["height_m"])
        )
        out["/gnss/fix"] = (
            NAVSATFIX_TYPE,
            [
                (
                    int(ti),
                    mk.fix(int(ti), la, lo, al, "none" if r["interpolated"] else r["quality"]),
                )
                for ti, la, lo, al, (_, r) in zip(t, lat, lon, h, rows, strict=True)
            ],
        )


def _result_poses(src: _Source, mk: _Messages, out: _Streams) -> None:
    """A results MCAP's ``foxglove.PoseInFrame`` topics (frame ``ned``) as PoseStamped in ``map``."""
    for topic, msgs in src.topics.items():
        if src.schema_name.get(topic) != "foxglove.PoseInFrame":
            continue
        conv = []
        for t, b in msgs:
            doc = json.loads(b)
            p, o = doc["pose"]["position"], doc["pose"]["orientation"]
            # NED pose -> ENU: positions swap (n, e, d) -> (e, n, -d); a yaw about down
            # psi (from north, clockwise) is a yaw about up of pi/2 - psi.
            qn = (o["x"], o["y"], o["z"], o["w"])
            psi = 2 * np.arctan2(qn[2], qn[3])
            qe = _yaw_quat(np.array([np.pi / 2 - psi]))[0]
            conv.append((t, mk.pose(t, "map", _ned_to_enu(p["x"], p["y"], p["z"]), qe)))
        if topic == "/gt/pose":
            out["/tf"] = (
                TF_TYPE,
                [(t, mk.tf(t, "map", "base_link", *_pose_of(mk, raw))) for t, raw in conv],
            )
        out[topic] = (POSE_TYPE, conv)


def _pose_of(
    mk: _Messages, raw: bytes
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    m = mk.store.deserialize_cdr(raw, POSE_TYPE)
    p, q = m.pose.position, m.pose.orientation
    return (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)


@contextlib.contextmanager
def _staged_folder(out: Path) -> Iterator[Path]:
    """A hidden sibling to write into; renamed over ``out`` when the block succeeds."""
    stage = out.parent / f".{out.name}.partial"
    shutil.rmtree(stage, ignore_errors=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    swap_in_folder(stage, out)


def _check_paths(source: Path, out: Path, storage: str) -> None:
    """The storage is known, ``source`` a file and ``out`` new or an earlier export.

    Raises:
        MorpinetError: an unknown storage, or ``out`` a file or a folder of something else.
        InputFormatError: ``source`` missing.
    """
    if storage not in STORAGES:
        raise MorpinetError(f"--storage {storage!r}: expected {' or '.join(STORAGES)}")
    if not source.is_file():
        raise InputFormatError(source, None, "MCAP not found")
    if (
        out.exists()
        and not (out / "metadata.yaml").exists()
        and (not out.is_dir() or any(out.iterdir()))
    ):
        raise MorpinetError(
            "exists and is not a rosbag2 folder; expected a new name or an earlier export",
            path=out,
        )
    check_output_paths(out, folder=True)


def _is_results(source: Path, src: _Source) -> bool:
    """True for a results MCAP, False for a synced one.

    Raises:
        InputFormatError: an MCAP of neither kind.
    """
    contract = src.metadata.get("recording", {}).get("contract")
    results = "/gt/pose" in src.topics and "/rtk/ned" not in src.topics
    if contract != "synced" and not results:
        raise InputFormatError(
            source,
            None,
            f"neither a synced MCAP nor a results MCAP (recording.contract={contract!r})",
        )
    return results


def _imu_streams(src: _Source, imu_topics: list[str], out: _Streams) -> None:
    """Per synced ``/imu/<ID>``: ``/imu/<ID>/data`` (Imu, FLU ``base_link``) and
    ``/morpinet/imu/<ID>`` (the SyncedImu messages as they are)."""
    no_cov = np.zeros(9)
    no_cov[0] = -1.0
    for topic in imu_topics:
        imu_id = topic[len("/imu/") :]
        t, body = _synced_imu(src.topics[topic])
        flu = body.copy()
        flu[:, :3] *= BODY_TO_FLU
        flu[:, 3:] *= BODY_TO_FLU
        payloads = imu_cdr(
            t,
            "base_link",
            np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1)),
            no_cov,
            flu[:, 3:],
            np.zeros(9),
            flu[:, :3],
            np.zeros(9),
        )
        out[f"/imu/{imu_id}/data"] = (IMU_TYPE, list(zip(t.tolist(), payloads, strict=True)))
        out[f"/morpinet/imu/{imu_id}"] = (SYNCED_IMU_TYPE, list(src.topics[topic]))


def _write_bag(out: Path, storage: str, store: Any, streams: _Streams) -> None:
    """The streams, merged by log time, as the rosbag2 folder ``out`` (staged, then renamed)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with _staged_folder(out) as stage:
        with Writer(stage, version=8, storage_plugin=plugin) as writer:
            conns = {
                topic: writer.add_connection(topic, kind, typestore=store)
                for topic, (kind, _) in sorted(streams.items())
            }
            merged = heapq.merge(
                *[
                    [(t, topic, raw) for t, raw in msgs]
                    for topic, (_, msgs) in sorted(streams.items())
                ],
                key=lambda m: m[0],
            )
            for when, topic, raw in merged:
                writer.write(conns[topic], when, raw)
        # rosbags names the storage file after the folder it was given: the final name.
        for f in stage.iterdir():
            if f.stem == stage.name and f.suffix in (".mcap", ".db3"):
                f.rename(stage / f"{out.name}{f.suffix}")
        meta = stage / "metadata.yaml"
        meta.write_text(meta.read_text().replace(f"{stage.name}.", f"{out.name}."))


def export_bag(source: Path, out: Path, storage: str = "mcap") -> BagExport:
    """Write ``source`` (a synced or results MCAP) as the rosbag2 folder ``out``.

    Raises:
        MorpinetError: an unknown storage, an MCAP of neither kind, rosbags missing.
    """
    require_rosbags("export-bag")
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    source, out = Path(source), Path(out)
    _check_paths(source, out, storage)
    src = _read_mcap(source)
    results = _is_results(source, src)
    store = get_typestore(Stores.ROS2_HUMBLE)
    imu_topics = sorted(
        t for t in src.topics if t.startswith("/imu/") and src.schema_name.get(t) == SYNCED_IMU_TYPE
    )
    if imu_topics:
        store.register(get_types_from_msg(src.schema_data[imu_topics[0]].decode(), SYNCED_IMU_TYPE))
    mk = _Messages(store)
    streams: _Streams = {}
    _imu_streams(src, imu_topics, streams)
    if results:
        _result_poses(src, mk, streams)
    else:
        _gt_streams(src, mk, streams)
    _write_bag(out, storage, store, streams)
    return BagExport(
        out,
        storage,
        {t: len(m) for t, (_, m) in sorted(streams.items())},
        {t: k for t, (k, _) in sorted(streams.items())},
    )
