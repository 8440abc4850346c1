"""Real robot bags (../shared/datasets/ros2-bags against truth.json), bad bags as one-line
errors naming the bag, topic and message, and export-bag read back by rosbags."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from bagtools import REAL_BAGS

from morpinet_data import api
from morpinet_data.errors import MorpinetError
from morpinet_data.ingest.ros2.bag import open_bag, read_fixes, read_imu

TRUTH = REAL_BAGS / "truth.json"
real = pytest.mark.skipif(not TRUTH.exists(), reason="../shared/datasets/ros2-bags not present")


@real
def test_husky_reader_matches_truth() -> None:
    truth = json.loads(TRUTH.read_text())["bags"]["rl_husky_gps"]["topics"]
    with open_bag(REAL_BAGS / "rl_husky_gps") as bag:
        imu = read_imu(bag, "/imu/data")
        fix = read_fixes(bag, "/fix")
    t, f = truth["/imu/data"], truth["/fix"]
    assert imu.header_ns.size == t["count"] and fix.header_ns.size == f["count"]
    assert (imu.header_ns[0], imu.header_ns[-1]) == (
        t["first_header_stamp_ns"],
        t["last_header_stamp_ns"],
    )
    assert (imu.log_ns[0], imu.log_ns[-1]) == (t["first_log_time_ns"], t["last_log_time_ns"])
    assert imu.accel_mps2[0].tolist() == t["first"]["linear_acceleration"]
    assert imu.orientation_xyzw[-1].tolist() == t["last"]["orientation_xyzw"]
    assert np.allclose(imu.accel_mps2.mean(axis=0), t["mean_linear_acceleration"], atol=1e-9)
    assert (
        fix.latitude_deg[0] == f["first"]["latitude"]
        and fix.altitude_m[-1] == f["last"]["altitude"]
    )
    assert fix.covariance[0].tolist() == f["first"]["position_covariance"]
    assert (fix.header_ns[0], fix.header_ns[-1]) == (
        f["first_header_stamp_ns"],
        f["last_header_stamp_ns"],
    )


@real
def test_husky_ingests_with_lowered_floor(tmp_path: Path) -> None:
    """30 Hz IMU: refused by default (one line), ingested with --min-imu-rate; 2.5 Hz GNSS
    interpolated onto 10 Hz, SBAS fixes as dgps, covariance type 1 carried over."""
    with pytest.raises(
        MorpinetError, match=r"/imu/data: IMU at 30\.0 Hz .*expected at least 60 Hz"
    ):
        api.ingest_bag(REAL_BAGS / "rl_husky_gps", tmp_path / "h.mcap")
    assert not list(tmp_path.iterdir())
    res = api.ingest_bag(REAL_BAGS / "rl_husky_gps", tmp_path / "h.mcap", min_imu_hz=25)
    ros = res.fixes.report.to_json()["ros"]
    assert ros["messages"] == 989 and ros["status_counts"] == {"1": 989}
    assert set(res.fixes.data["quality"].to_list()) == {"dgps"}
    assert res.fixes.data["position_covariance_type"].unique().to_list() == [1]
    assert (
        res.exports[0].report.to_json()["ros"]["orientation"]["messages_with_orientation"] == 11865
    )
    lag = res.exports[0].report.to_json()["ros"]["log_minus_header_ns"]
    assert (lag["min"], lag["max"]) == (20674934, 36330511)
    assert (tmp_path / "h.mcap").stat().st_size > 0


@real
@pytest.mark.parametrize(
    ("bag", "message"),
    [
        ("imu_tools_phidgets_db3", "no GNSS topic"),
        ("rviz_satellite_gps", r"no sensor_msgs/msg/Imu topic \(found: /gps/fix"),
    ],
)
def test_real_bags_without_imu_or_gnss(tmp_path: Path, bag: str, message: str) -> None:
    with pytest.raises(MorpinetError, match=message) as exc:
        api.ingest_bag(REAL_BAGS / bag, tmp_path / "x.mcap")
    assert "\n" not in str(exc.value) and bag in str(exc.value)
    assert not list(tmp_path.iterdir())


@real
def test_phidgets_gaps_and_jitter() -> None:
    """250 Hz with 0.7-10.9 ms steps (truth.json: 132 over 1.5x the median): the clock
    phase tells 36 of them jitter (a late stamp made up after) and 96 gaps losing 97
    samples, what the span says is missing; the ingest report states the same."""
    from morpinet_data.ingest.ros2.resample import find_gaps, median_rate_hz

    truth = json.loads(TRUTH.read_text())["bags"]["imu_tools_phidgets_db3"]["topics"]
    with open_bag(REAL_BAGS / "imu_tools_phidgets_db3") as bag:
        imu = read_imu(bag, "/imu/data_raw")
    t = imu.header_ns
    period = 1e9 / median_rate_hz(t)
    assert period == truth["/imu/data_raw"]["median_dt_header_ns"]
    gaps = find_gaps(t, period)
    assert gaps.long_steps == truth["/imu/data_raw"]["gaps_over_1_5_median_dt"] == 132
    assert (gaps.size, gaps.jitter_steps, int(gaps.lost.sum())) == (96, 36, 97)
    span_lost = round((t[-1] - t[0]) / period) - (t.size - 1)
    assert int(gaps.lost.sum()) == span_lost
    d = np.diff(t)
    jitter = np.setdiff1d(np.flatnonzero(d > 1.5 * period), gaps.index)
    # every jitter step is a late stamp: the next step is short by about as much
    assert np.all(np.abs(d[jitter] + d[jitter + 1] - 2 * period) < 0.5 * period)
    assert gaps.step_jitter_ns < 0.01 * period  # most steps are regular


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_export_bag_round_trip(tmp_path: Path, bag_chain, storage: str) -> None:  # type: ignore[no-untyped-def]
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from morpinet_data.mcap.synced import read_synced

    chain = bag_chain(120.0, 10.0)
    synced = chain.build / "mcap" / "synced" / "g.mcap"
    from typer.testing import CliRunner

    from morpinet_data.cli.app import app

    r = CliRunner().invoke(
        app, ["export-bag", str(synced), "--out", str(tmp_path / "out"), "--storage", storage]
    )
    assert r.exit_code == 0, r.output
    ext = ".db3" if storage == "sqlite3" else ".mcap"
    assert sorted(p.suffix for p in (tmp_path / "out").iterdir()) == sorted([ext, ".yaml"])
    said = {ln.split(": ")[0]: int(ln.split(": ")[1].split()[0]) for ln in r.stderr.splitlines()}
    src = read_synced(synced)
    store = get_typestore(Stores.ROS2_HUMBLE)
    counts: dict[str, int] = {}
    acc: list[list[float]] = []
    with Reader(tmp_path / "out") as r:
        for c in r.connections:
            if c.msgtype not in store.fielddefs:
                store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for c, _t, raw in r.messages():
            m = store.deserialize_cdr(raw, c.msgtype)  # every message decodes
            counts[c.topic] = counts.get(c.topic, 0) + 1
            if c.topic == "/imu/4/data":
                acc.append(
                    [m.linear_acceleration.x, -m.linear_acceleration.y, -m.linear_acceleration.z]
                )
    assert counts == said  # what export-bag says it wrote
    assert (
        counts["/imu/4/data"] == src.imu["4"].shape[0] and counts["/gt/pose"] == src.epoch_ns.size
    )
    assert np.array_equal(np.array(acc), src.imu["4"][:, :3])
    print(f"\nexport-bag ({storage}): {counts}")
