"""Reading rosbag2 recordings with ``rosbags``: topics, and IMU and GNSS messages as arrays.

A bag is a rosbag2 folder (``metadata.yaml`` + ``.mcap`` or ``.db3`` files) or a bare
``.mcap`` / ``.db3`` file. Messages come in the bag's log-time order; every message
index in an error is 0-based within its topic in that order. Types are decoded with
the ROS 2 Humble type store plus the definitions the bag itself carries (so
``nmea_msgs/msg/Sentence`` and other non-core types decode without a ROS install).

``sensor_msgs/msg/Imu`` topics of fixed-size messages (one ``frame_id``, the common
case) are decoded in one numpy pass over the CDR bytes, checked field for field against
``rosbags``' own decoder on the first and last message; other topics message by message.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from morpinet_data.errors import InputFormatError, MorpinetError, error_detail

if TYPE_CHECKING:
    from rosbags.interfaces import Connection
    from rosbags.rosbag2 import Reader
    from rosbags.typesys.store import Typestore

__all__ = [
    "IMU_TYPE",
    "NAVSATFIX_TYPE",
    "SENTENCE_MSG",
    "SENTENCE_TYPE",
    "BagFixes",
    "BagImu",
    "BagSentences",
    "BagTopics",
    "imu_cdr",
    "open_bag",
    "read_fixes",
    "read_imu",
    "read_sentences",
    "require_rosbags",
]

IMU_TYPE = "sensor_msgs/msg/Imu"
NAVSATFIX_TYPE = "sensor_msgs/msg/NavSatFix"
SENTENCE_TYPE = "nmea_msgs/msg/Sentence"
# nmea_msgs/msg/Sentence (ros-drivers/nmea_msgs): the stock type stores lack it; a bag
# that carries no definition of its own is read with this one.
SENTENCE_MSG = "std_msgs/Header header\nstring sentence\n"
INSTALL_HINT = "pip install 'morpinet-data[ros]' (or pip install rosbags)"

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]


def require_rosbags(what: str = "reading a ROS 2 bag") -> None:
    """Raise a one-line error naming the install command when ``rosbags`` is missing."""
    try:
        import rosbags.rosbag2  # noqa: F401
    except ImportError:
        raise MorpinetError(
            f"{what} needs rosbags, which is not installed: {INSTALL_HINT}"
        ) from None


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _check_nanosec(bag: BagTopics, topic: str, nanosec: npt.NDArray[np.int64]) -> None:
    """``header.stamp.nanosec`` below 1e9 (builtin_interfaces/msg/Time), else an error."""
    bad = np.flatnonzero((nanosec < 0) | (nanosec >= 1_000_000_000))
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i}: header.stamp.nanosec {int(nanosec[i])}, expected "
            f"0 .. 999999999 ({bad.size} message(s))",
        )


@dataclass
class BagTopics:
    """An open bag: where it is, its reader and type store, and its topics.

    Attributes:
        path: the bag as given (folder or file).
        files: the storage files (what the provenance hashes).
        types: topic -> message type.
        counts: topic -> message count (from the bag's index or metadata).
    """

    path: Path
    files: list[Path]
    reader: Reader
    typestore: Typestore
    types: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def connections(self, topic: str) -> list[Connection]:
        """The reader's connections of ``topic``."""
        return [c for c in self.reader.connections if c.topic == topic]

    def of_type(self, msgtype: str) -> list[str]:
        """Topics of ``msgtype``, sorted."""
        return sorted(t for t, m in self.types.items() if m == msgtype)

    def raw_messages(self, topic: str) -> Iterator[tuple[int, bytes]]:
        """(log time ns, CDR bytes) of every message of ``topic``, in log-time order.

        Raises:
            InputFormatError: the storage cannot give the next message (a damaged
                file): names the topic and that message's index.
        """
        i = 0
        try:
            for _, t, raw in self.reader.messages(connections=self.connections(topic)):
                yield int(t), bytes(raw)
                i += 1
        except Exception as exc:  # rosbags' ReaderError, sqlite3 / zstd errors of a damaged file
            raise InputFormatError(
                self.path,
                None,
                f"{topic} message {i}: cannot be read, the storage file is damaged "
                f"({error_detail(exc)}; {i} message(s) read before it)",
            ) from None

    def decode(self, topic: str, index: int, raw: bytes) -> Any:
        """One message of ``topic`` decoded (error naming the topic and message index)."""
        try:
            return self.typestore.deserialize_cdr(raw, self.types[topic])
        except Exception as exc:  # a damaged CDR payload
            raise InputFormatError(
                self.path,
                None,
                f"{topic} message {index}: not a valid {self.types[topic]} ({error_detail(exc)})",
            ) from None


def _storage_files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3", ".zstd"))
    return [path]


def _register_bag_types(reader: Reader, store: Typestore) -> None:
    """Add the bag's own message definitions for types the store lacks."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    for c in reader.connections:
        if c.msgtype in store.fielddefs or c.msgdef.format == MessageDefinitionFormat.NONE:
            continue
        with contextlib.suppress(Exception):  # a definition rosbags cannot parse: topic unused
            if c.msgdef.format == MessageDefinitionFormat.IDL:
                store.register(get_types_from_idl(c.msgdef.data))
            else:
                store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
    if SENTENCE_TYPE not in store.fielddefs:
        store.register(get_types_from_msg(SENTENCE_MSG, SENTENCE_TYPE))


@contextlib.contextmanager
def open_bag(path: Path) -> Iterator[BagTopics]:
    """Open a rosbag2 folder or a bare ``.mcap`` / ``.db3`` file.

    Raises:
        InputFormatError: not a bag, metadata naming missing files, a damaged file.
    """
    require_rosbags()
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if not path.exists():
        raise InputFormatError(path, None, "bag not found")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        raise InputFormatError(
            path, None, "not a rosbag2 folder (no metadata.yaml); give the folder or its .mcap/.db3"
        )
    if not path.is_dir() and path.suffix not in (".mcap", ".db3"):
        raise InputFormatError(
            path,
            None,
            f"not a ROS 2 bag: expected a rosbag2 folder, .mcap or .db3, found {path.suffix or 'no suffix'}",
        )
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # ReaderError, sqlite3.DatabaseError, KeyError of a broken file
        what = error_detail(exc)
        gone = re.search(r"files are missing: \[(.*)\]", str(exc))
        if gone:
            names = ", ".join(Path(n.strip(" '\"")).name for n in gone.group(1).split(","))
            raise InputFormatError(
                path, None, f"metadata.yaml names storage file(s) not in the folder: {names}"
            ) from None
        raise InputFormatError(path, None, f"cannot open the bag ({what})") from None
    try:
        store = get_typestore(Stores.ROS2_HUMBLE)
        _register_bag_types(reader, store)
        bag = BagTopics(path, _storage_files(path), reader, store)
        for c in reader.connections:
            bag.types.setdefault(c.topic, c.msgtype)
            bag.counts[c.topic] = bag.counts.get(c.topic, 0) + int(c.msgcount)
            if bag.types[c.topic] != c.msgtype:
                raise InputFormatError(
                    path, None, f"{c.topic}: two message types ({bag.types[c.topic]}, {c.msgtype})"
                )
        yield bag
    finally:
        with contextlib.suppress(Exception):
            reader.close()


# ---------------------------------------------------------------------------
# IMU


@dataclass(frozen=True)
class BagImu:
    """One ``sensor_msgs/msg/Imu`` topic as arrays (N messages, log-time order).

    Attributes:
        topic: the topic.
        header_ns: int64 (N,) ``header.stamp`` (ns, ROS time).
        log_ns: int64 (N,) the bag's receive (log) time.
        accel_mps2, gyro_rps: float64 (N, 3) in the message's frame (REP-103).
        orientation_xyzw: float64 (N, 4).
        orientation_cov0: float64 (N,) ``orientation_covariance[0]`` (-1: no orientation).
        frame_ids: frame_id -> count.
    """

    topic: str
    header_ns: I64
    log_ns: I64
    accel_mps2: F64
    gyro_rps: F64
    orientation_xyzw: F64
    orientation_cov0: F64
    frame_ids: dict[str, int]


def _imu_layout(first: bytes) -> tuple[int, str] | None:
    """Byte offset of the 37 float64s of a little-endian Imu CDR message, and its frame_id."""
    if len(first) < 16 or first[:2] != b"\x00\x01":  # CDR_LE encapsulation
        return None
    n = int.from_bytes(first[12:16], "little")
    pos = 16 + n
    start = 4 + -(-(pos - 4) // 8) * 8
    if start + 37 * 8 != len(first):
        return None
    return start, first[16 : 16 + n - 1].decode("utf-8", "replace")


def read_imu(bag: BagTopics, topic: str) -> BagImu:
    """Every message of an IMU topic (see :class:`BagImu`).

    Raises:
        InputFormatError: the topic is not ``sensor_msgs/msg/Imu``, is empty, or a
            message cannot be decoded.
    """
    if bag.types.get(topic) != IMU_TYPE:
        raise InputFormatError(
            bag.path, None, f"{topic}: type {bag.types.get(topic)}, expected {IMU_TYPE}"
        )
    pairs = list(bag.raw_messages(topic))
    if not pairs:
        raise InputFormatError(bag.path, None, f"{topic}: no messages")
    log_ns = np.array([t for t, _ in pairs], dtype=np.int64)
    payloads = [p for _, p in pairs]
    layout = _imu_layout(payloads[0])
    size = len(payloads[0])
    if layout is not None and all(len(p) == size for p in payloads):
        start, _ = layout
        buf = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), size)
        head = buf[:, 4:16].copy().view("<u4")  # sec, nanosec, frame_id length
        if (head[:, 2] == head[0, 2]).all() and (buf[:, 16:start] == buf[0, 16:start]).all():
            vals = buf[:, start:].copy().view("<f8")  # (N, 37)
            sec = head[:, 0].view("<i4").astype(np.int64)
            _check_nanosec(bag, topic, head[:, 1].astype(np.int64))
            imu = BagImu(
                topic,
                sec * 1_000_000_000 + head[:, 1].astype(np.int64),
                log_ns,
                vals[:, 25:28].copy(),  # orientation 0:4, its covariance 4:13,
                vals[:, 13:16].copy(),  # angular velocity 13:16 (+ 9), linear acceleration 25:28
                vals[:, 0:4].copy(),
                vals[:, 4].copy(),
                {layout[1]: len(payloads)},
            )
            for i in (0, len(payloads) - 1):  # the fast path agrees with rosbags' decoder
                _check_imu_row(bag, topic, i, payloads[i], imu)
            return imu
    return _read_imu_slow(bag, topic, payloads, log_ns)


def _check_imu_row(bag: BagTopics, topic: str, i: int, raw: bytes, imu: BagImu) -> None:
    m = bag.decode(topic, i, raw)
    ref = (
        _stamp_ns(m),
        [m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z],
        [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z],
        [m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w],
    )
    got = (
        int(imu.header_ns[i]),
        imu.accel_mps2[i].tolist(),
        imu.gyro_rps[i].tolist(),
        imu.orientation_xyzw[i].tolist(),
    )
    same = ref[0] == got[0] and all(
        np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
        for a, b in zip(ref[1:], got[1:], strict=True)
    )
    if not same:  # a layout this reader does not know: a bug, not the input's fault
        raise AssertionError(f"{topic} message {i}: fast Imu decoding disagrees with rosbags")


def _read_imu_slow(bag: BagTopics, topic: str, payloads: Sequence[bytes], log_ns: I64) -> BagImu:
    n = len(payloads)
    stamps = np.empty(n, np.int64)
    acc, gyr, ori = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 4))
    cov0 = np.empty(n)
    nsec = np.empty(n, np.int64)
    frames: dict[str, int] = {}
    for i, raw in enumerate(payloads):
        m = bag.decode(topic, i, raw)
        stamps[i] = _stamp_ns(m)
        nsec[i] = int(m.header.stamp.nanosec)
        a, g, q = m.linear_acceleration, m.angular_velocity, m.orientation
        acc[i] = (a.x, a.y, a.z)
        gyr[i] = (g.x, g.y, g.z)
        ori[i] = (q.x, q.y, q.z, q.w)
        cov0[i] = m.orientation_covariance[0]
        frames[m.header.frame_id] = frames.get(m.header.frame_id, 0) + 1
    _check_nanosec(bag, topic, nsec)
    return BagImu(topic, stamps, log_ns, acc, gyr, ori, cov0, frames)


# ---------------------------------------------------------------------------
# GNSS


@dataclass(frozen=True)
class BagFixes:
    """One ``sensor_msgs/msg/NavSatFix`` topic as arrays (N messages, log-time order).

    Attributes:
        header_ns, log_ns: int64 (N,) header stamp and log time (ns).
        status: int8 (N,) ``status.status`` (-1 no fix, 0 fix, 1 SBAS, 2 GBAS).
        service: (N,) ``status.service`` bits.
        latitude_deg, longitude_deg, altitude_m: float64 (N,) WGS84, altitude above the ellipsoid.
        covariance: float64 (N, 9) ENU m^2, row-major; ``covariance_type`` (N,) 0-3.
    """

    topic: str
    header_ns: I64
    log_ns: I64
    status: npt.NDArray[np.int64]
    service: npt.NDArray[np.int64]
    latitude_deg: F64
    longitude_deg: F64
    altitude_m: F64
    covariance: F64
    covariance_type: npt.NDArray[np.int64]
    frame_ids: dict[str, int]


def read_fixes(bag: BagTopics, topic: str) -> BagFixes:
    """Every message of a NavSatFix topic (see :class:`BagFixes`)."""
    if bag.types.get(topic) != NAVSATFIX_TYPE:
        raise InputFormatError(
            bag.path, None, f"{topic}: type {bag.types.get(topic)}, expected {NAVSATFIX_TYPE}"
        )
    rows = []
    nsec: list[int] = []
    frames: dict[str, int] = {}
    for i, (t, raw) in enumerate(bag.raw_messages(topic)):
        m = bag.decode(topic, i, raw)
        frames[m.header.frame_id] = frames.get(m.header.frame_id, 0) + 1
        nsec.append(int(m.header.stamp.nanosec))
        rows.append(
            (
                _stamp_ns(m),
                t,
                int(m.status.status),
                int(m.status.service),
                float(m.latitude),
                float(m.longitude),
                float(m.altitude),
                np.asarray(m.position_covariance, dtype=np.float64),
                int(m.position_covariance_type),
            )
        )
    if not rows:
        raise InputFormatError(bag.path, None, f"{topic}: no messages")
    _check_nanosec(bag, topic, np.array(nsec, np.int64))
    cols = list(zip(*rows, strict=True))
    return BagFixes(
        topic,
        np.array(cols[0], np.int64),
        np.array(cols[1], np.int64),
        np.array(cols[2], np.int64),
        np.array(cols[3], np.int64),
        np.array(cols[4], np.float64),
        np.array(cols[5], np.float64),
        np.array(cols[6], np.float64),
        np.vstack(cols[7]).reshape(-1, 9),
        np.array(cols[8], np.int64),
        frames,
    )


@dataclass(frozen=True)
class BagSentences:
    """One ``nmea_msgs/msg/Sentence`` topic: the sentences and their stamps."""

    topic: str
    header_ns: I64
    log_ns: I64
    sentences: list[str]


def read_sentences(bag: BagTopics, topic: str) -> BagSentences:
    """Every message of an NMEA sentence topic."""
    if bag.types.get(topic) != SENTENCE_TYPE:
        raise InputFormatError(
            bag.path, None, f"{topic}: type {bag.types.get(topic)}, expected {SENTENCE_TYPE}"
        )
    stamps, logs, texts, nsec = [], [], [], []
    for i, (t, raw) in enumerate(bag.raw_messages(topic)):
        m = bag.decode(topic, i, raw)
        stamps.append(_stamp_ns(m))
        nsec.append(int(m.header.stamp.nanosec))
        logs.append(t)
        # One sentence per message: a line break inside would shift the line numbers
        # that name the messages in the NMEA reader's errors.
        texts.append(str(m.sentence).strip().replace("\r", " ").replace("\n", " "))
    if not texts:
        raise InputFormatError(bag.path, None, f"{topic}: no messages")
    _check_nanosec(bag, topic, np.array(nsec, np.int64))
    return BagSentences(topic, np.array(stamps, np.int64), np.array(logs, np.int64), texts)


def imu_cdr(
    header_ns: I64,
    frame_id: str,
    orientation_xyzw: F64,
    orientation_covariance: F64,
    gyro_rps: F64,
    gyro_covariance: F64,
    accel_mps2: F64,
    accel_covariance: F64,
) -> list[bytes]:
    """N ``sensor_msgs/msg/Imu`` messages as little-endian CDR, in one numpy pass.

    ``header_ns`` (N,) stamps; vectors (N, 3) / (N, 4); covariances (9,) or (N, 9).
    The layout is the one :func:`read_imu` decodes (header stamp, frame_id, then the
    37 float64 fields aligned to 8); callers check one message with ``rosbags``.
    """
    n = int(np.asarray(header_ns).size)
    name = frame_id.encode() + b"\x00"
    pos = 16 + len(name)
    start = 4 + -(-(pos - 4) // 8) * 8
    size = start + 37 * 8
    buf = np.zeros((n, size), dtype=np.uint8)
    buf[:, 1] = 1  # CDR_LE
    t = np.asarray(header_ns, dtype=np.int64)
    head = np.empty((n, 3), dtype="<u4")
    head[:, 0] = (t // 1_000_000_000).astype("<i4").view("<u4")
    head[:, 1] = t % 1_000_000_000
    head[:, 2] = len(name)
    buf[:, 4:16] = head.view(np.uint8).reshape(n, 12)
    buf[:, 16:pos] = np.frombuffer(name, dtype=np.uint8)
    vals = np.empty((n, 37), dtype="<f8")
    vals[:, 0:4] = orientation_xyzw
    vals[:, 4:13] = orientation_covariance
    vals[:, 13:16] = gyro_rps
    vals[:, 16:25] = gyro_covariance
    vals[:, 25:28] = accel_mps2
    vals[:, 28:37] = accel_covariance
    buf[:, start:] = vals.view(np.uint8).reshape(n, 37 * 8)
    return [row.tobytes() for row in buf]
