"""Bad bags, built from the real sample through synth/bags.py: each is one line naming the
bag, the topic and the message index, and nothing is left behind."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from bagtools import rewritten

from morpinet_data import api
from morpinet_data.errors import MorpinetError
from morpinet_data.ingest.ros2 import read_bag
from morpinet_data.ingest.ros2.bag import open_bag
from morpinet_data.synth.bags import write_recording_bag

S = 1_000_000_000


def _refused(bag: Path, tmp: Path, pattern: str, **kw: object) -> str:
    """ingest_bag fails with one line matching ``pattern``, naming the bag; no output."""
    out = tmp / "out"
    out.mkdir(exist_ok=True)
    with pytest.raises(MorpinetError, match=pattern) as exc:
        api.ingest_bag(bag, out / "g.mcap", **kw)  # type: ignore[arg-type]
    text = str(exc.value)
    assert "\n" not in text and str(bag) in text, text
    assert list(out.iterdir()) == []
    return text


def _copy(bag: Path, tmp: Path, name: str) -> Path:
    return Path(shutil.copytree(bag, tmp / name))


def test_no_imu(tmp_path: Path, sample_inputs) -> None:  # type: ignore[no-untyped-def]
    bag = write_recording_bag(tmp_path / "gnss_only", {}, sample_inputs[1], span_s=5.0)
    _refused(
        bag,
        tmp_path,
        r"no sensor_msgs/msg/Imu topic \(found: /gnss/fix \(sensor_msgs/msg/NavSatFix\)\)",
    )


def test_imu_topic_of_another_type(tmp_path: Path, short_bag) -> None:  # type: ignore[no-untyped-def]
    _refused(
        short_bag["mcap"],
        tmp_path,
        "/gnss/fix: type sensor_msgs/msg/NavSatFix, expected sensor_msgs/msg/Imu",
        imu={"4": "/gnss/fix"},
    )


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_metadata_names_missing_files(tmp_path: Path, short_bag, storage: str) -> None:  # type: ignore[no-untyped-def]
    bag = _copy(short_bag[storage], tmp_path, "m")
    gone = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    gone.unlink()
    _refused(
        bag, tmp_path, f"metadata.yaml names storage file\\(s\\) not in the folder: {gone.name}"
    )


@pytest.mark.parametrize(
    ("storage", "pattern"),
    [
        ("mcap", r"cannot open the bag \(File end magic is invalid\)"),
        ("sqlite3", r"cannot open the bag \(.*database disk image is malformed\)"),
    ],
)
def test_truncated_storage(tmp_path: Path, short_bag, storage: str, pattern: str) -> None:  # type: ignore[no-untyped-def]
    bag = _copy(short_bag[storage], tmp_path, "cut")
    f = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    _refused(bag, tmp_path, pattern)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_overwritten_message_bytes(tmp_path: Path, short_bag, storage: str) -> None:  # type: ignore[no-untyped-def]
    """rosbag2 storage has no checksums (rosbags writes MCAP chunks without CRCs): bytes
    changed in a message decode as numbers. A gyro value beyond any IMU's range is named."""
    bag = _copy(short_bag[storage], tmp_path, "over")
    with open_bag(bag) as b:
        raw = [p for _, p in b.raw_messages("/imu/5/data")][700]
    f = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    data = f.read_bytes()
    at = data.find(raw)
    assert at > 0 and data.count(raw) == 1
    gyro_x = at + len(raw) - 24 * 8  # angular_velocity.x: 13 of the 37 float64s
    f.write_bytes(data[:gyro_x] + struct.pack("<d", 3.7e21) + data[gyro_x + 8 :])
    _refused(
        bag,
        tmp_path,
        r"/imu/5/data message 700: angular_velocity \[3\.7e\+21, .*\] rad/s, expected within "
        r"\+-100 \(beyond any IMU's range: a damaged message; 1 message\(s\)\)",
    )


def test_overwritten_mcap_record(tmp_path: Path, short_bag) -> None:  # type: ignore[no-untyped-def]
    """Bytes overwritten over MCAP record headers: the reader cannot go on; the message
    it stopped at is named."""
    bag = _copy(short_bag["mcap"], tmp_path, "rec")
    f = next(bag.glob("*.mcap"))
    data = bytearray(f.read_bytes())
    i = int(len(data) * 0.8)
    data[i : i + 4096] = b"\xff" * 4096
    f.write_bytes(bytes(data))
    _refused(
        bag, tmp_path, r"/imu/\d/data message \d+: cannot be read, the storage file is damaged"
    )


def _swap(h, lg):  # type: ignore[no-untyped-def]
    h = np.concatenate([h[:100], h[101:102], h[100:101], h[102:]])
    return np.arange(h.size), h, lg


def _header_jump(h, lg):  # type: ignore[no-untyped-def]
    return np.arange(h.size), np.where(np.arange(h.size) >= 500, h + 5 * S, h), lg


def _nanosec(h, lg):  # type: ignore[no-untyped-def]
    h = h.copy()
    h[300] = h[300] // S * S + S - 1  # sec unchanged below; nanosec patched in the CDR
    return np.arange(h.size), h, lg


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (
            _swap,
            r"/imu/4/data message 101: header stamp 8\.333 ms at or before message 100's \(out of order\)",
        ),
        (
            _header_jump,
            r"/imu/4/data message 500: header stamp jumps by \+5\.000 s against the log time",
        ),
    ],
    ids=["out-of-order", "header-jumps"],
)
def test_stamp_errors(tmp_path: Path, short_bag, edit, pattern: str) -> None:  # type: ignore[no-untyped-def]
    b = rewritten(short_bag["mcap"], tmp_path / "b", edit)
    _refused(b, tmp_path, pattern)


def _gap(at: int, seconds: float):  # type: ignore[no-untyped-def]
    """Messages from ``at`` on stamped and logged ``seconds`` later: the recorder lost
    that much (a gap, not a jump: the log time goes with it)."""

    def edit(h, lg):  # type: ignore[no-untyped-def]
        later = np.arange(h.size) >= at
        return np.arange(h.size), h + later * round(seconds * S), lg + later * round(seconds * S)

    return edit


def test_120hz_gap_passes_through_as_packet_gap(tmp_path: Path, short_bag) -> None:  # type: ignore[no-untyped-def]
    """At 120 Hz a gap passes through as a DOT export's does (sync rejects those epochs):
    3 s lost after message 999 is 360 samples, in the report."""
    b = rewritten(short_bag["mcap"], tmp_path / "b", _gap(1000, 3.0))
    rec = read_bag(b, imu={"4": "/imu/4/data"})
    gaps = rec.exports[0].report.gaps
    assert [(g.after_packet, g.missing) for g in gaps] == [(999, 360)]
    steps = rec.exports[0].report.to_json()["ros"]["stamp_steps"]
    assert steps["gaps"] == 1 and steps["lost_samples"] == 360


def test_200hz_gaps(tmp_path: Path, bag_factory) -> None:  # type: ignore[no-untyped-def]
    """Resampled IMUs must be gap-free: 3 samples dropped after message 999, 1 after 4999
    and 2 s lost after 19999 (stamps and log times leap together): the first is named,
    with the count of all."""

    def edit(h, lg):  # type: ignore[no-untyped-def]
        keep = np.ones(h.size, bool)
        keep[1000:1003] = False
        keep[5003] = False
        later = (np.arange(h.size) >= 20003) * 2 * S
        return np.flatnonzero(keep), (h + later)[keep], (lg + later)[keep]

    b = rewritten(bag_factory(200.0, 10.0), tmp_path / "gap", edit)
    _refused(
        b,
        tmp_path,
        r"/imu/4/data message 1000: a gap of 20\.0 ms after message 999 \(3 sample\(s\) lost at "
        r"200\.0 Hz; 3 gap\(s\), 404 sample\(s\) in all\); an IMU resampled to 120 Hz must be "
        r"gap-free",
    )
