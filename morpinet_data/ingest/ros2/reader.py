""":func:`read_bag`: a rosbag2 recording -> raw-contract exports and fixes (the package
docstring, :mod:`morpinet_data.ingest.ros2`, says how)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

from morpinet_data.errors import MorpinetError
from morpinet_data.ingest.ros2.bag import NAVSATFIX_TYPE, open_bag, read_fixes, read_imu
from morpinet_data.ingest.ros2.gnss import navsat_fixes, sentence_fixes
from morpinet_data.ingest.ros2.imu import imu_export
from morpinet_data.ingest.ros2.mount import Mount, parse_mount
from morpinet_data.ingest.ros2.reports import BagRecording
from morpinet_data.ingest.ros2.resample import MIN_IMU_HZ
from morpinet_data.ingest.ros2.topics import choose_gnss, choose_imus

__all__ = ["read_bag"]


def _mounts(
    path: Path, imu_ids: Iterable[str], mounts: Mapping[str, str | Mount] | None
) -> dict[str, Mount]:
    """IMU id -> its mounting (default ``flu``), every ``mounts`` id one of ``imu_ids``.

    Raises:
        MorpinetError: a mounting for an IMU the bag lacks, or a bad mounting text.
    """
    ids = list(imu_ids)
    unknown = sorted(set(mounts or {}) - set(ids))
    if unknown:
        raise MorpinetError(
            f"--mount for IMU id(s) {', '.join(unknown)}, not in the bag's IMUs ({', '.join(ids)})",
            path=path,
        )
    mount_of: dict[str, Mount] = {}
    for i in ids:
        m = (mounts or {}).get(i, "flu")
        try:
            mount_of[i] = m if isinstance(m, Mount) else parse_mount(m)
        except ValueError as exc:
            raise MorpinetError(str(exc), path=path) from None
    return mount_of


def read_bag(
    path: Path,
    imu: Mapping[str, str] | None = None,
    gnss: str | None = None,
    mounts: Mapping[str, str | Mount] | None = None,
    date: str | None = None,
    min_imu_hz: float = MIN_IMU_HZ,
) -> BagRecording:
    """Read a rosbag2 recording into raw-contract exports and fixes (package docstring).

    Args:
        path: a rosbag2 folder or a bare ``.mcap`` / ``.db3``.
        imu: IMU id -> topic (default: every Imu topic).
        gnss: the GNSS topic (default: the one NavSatFix, else the one Sentence topic).
        mounts: IMU id -> mounting (:func:`~.mount.parse_mount` text or a
            :class:`~.mount.Mount`); default ``flu`` (REP-103).
        date: ``YYYY-MM-DD`` for GGA-only NMEA sentences (default: the stamps' date).
        min_imu_hz: the IMU rate floor (default :data:`~.resample.MIN_IMU_HZ`, what the
            24-sample window needs; lower it only for a raw MCAP to sync or inspect).

    Raises:
        InputFormatError: one line naming the bag, the topic and the message index.
    """
    path = Path(path)
    with open_bag(path) as bag:
        topics = choose_imus(bag, imu)
        mount_of = _mounts(path, topics, mounts)
        gnss_topic = choose_gnss(bag, gnss)
        decoded = {i: read_imu(bag, t) for i, t in topics.items()}
        anchor = min(int(d.header_ns[0]) for d in decoded.values())
        exports = [
            imu_export(bag, i, d, mount_of[i], anchor, min_imu_hz) for i, d in decoded.items()
        ]
        if bag.types[gnss_topic] == NAVSATFIX_TYPE:
            fixes = navsat_fixes(bag, read_fixes(bag, gnss_topic))
        else:
            fixes = sentence_fixes(bag, gnss_topic, date)
        return BagRecording(path, bag.files, exports, fixes, dict(bag.types))
