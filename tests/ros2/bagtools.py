"""Helpers of the ROS 2 tests (imported by the test modules and conftest.py): the CSV and
bag chains' figures, the sync comparison, and bags rewritten from a synthesized one."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from morpinet_data import api

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "sample"
PIPELINE = ROOT / "pipelines" / "sample.yaml"
MODEL = ROOT / "models" / "paper"
REAL_BAGS = ROOT.parent / "shared" / "datasets" / "ros2-bags"


@dataclass(frozen=True)
class Chain:
    """ingest -> sync -> windows -> evaluate of one recording, and its figures."""

    build: Path
    sync: api.SyncOutcome
    windows: int
    dist_sum_m: float
    prmse_m: float
    gt_interpolated: int


def run_chain(build: Path, ingest: object) -> Chain:
    raw = build / "mcap" / "raw" / "g.mcap"
    ingest(raw)  # type: ignore[operator]
    s = api.sync(raw, build / "mcap" / "synced" / "g.mcap")
    w = api.windows(PIPELINE, build=build)
    e = api.evaluate(PIPELINE, model_dir=MODEL, build=build)
    table = pq.read_table(w.out / "windows" / "g.parquet")
    rec = w.card.recordings[0]
    return Chain(
        build,
        s,
        int(rec["windows_before"]),
        float(np.sum(table.column("dist_m").to_numpy())),
        float(e.metrics.prmse_m("MoRPINet")),
        int(rec["gt_interpolated_windows"]),
    )


def _to_utc(clock: object, device_ns: float) -> float:
    """``ClockModel.to_utc_ns`` of a sync report's clock (float ns, no rounding)."""
    rel = device_ns - clock.device_mid_ns  # type: ignore[attr-defined]
    return device_ns + clock.offset_ns + rel * clock.drift_ppm * 1e-6  # type: ignore[attr-defined]


def sync_offset_samples(bag: Chain, csv: Chain, stamp_minus_device_ns: int) -> float:
    """Where the two clock fits put the same IMU sample, bag minus CSV, in 120 Hz samples
    (at the CSV clock's middle; the bag's device time is the stamp = device + offset)."""
    c_csv = csv.sync.report.clocks["4"]
    c_bag = bag.sync.report.clocks["4"]
    mid = float(c_csv.device_mid_ns)
    return (_to_utc(c_bag, mid + stamp_minus_device_ns) - _to_utc(c_csv, mid)) / (1e9 / 120)


def rewritten(src: Path, out: Path, edit, topic: str = "/imu/4/data") -> Path:  # type: ignore[no-untyped-def]
    """A copy of bag ``src`` (an Imu topic and ``/gnss/fix``) with the Imu messages of
    ``topic`` re-packed after ``edit(header_ns, log_ns) -> (kept indices, header_ns,
    log_ns)``; written with rosbags as the synthesized bags are."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from morpinet_data.ingest.ros2.bag import imu_cdr, open_bag, read_imu

    store = get_typestore(Stores.ROS2_HUMBLE)
    with open_bag(src) as bag:
        imu = read_imu(bag, topic)
        fixes = list(bag.raw_messages("/gnss/fix"))
    keep, stamps, logs = edit(imu.header_ns.copy(), imu.log_ns.copy())
    no = np.zeros(9)
    no[0] = -1
    payloads = imu_cdr(
        stamps,
        "imu_4",
        imu.orientation_xyzw[keep],
        no,
        imu.gyro_rps[keep],
        np.zeros(9),
        imu.accel_mps2[keep],
        np.zeros(9),
    )
    with Writer(out, version=8) as w:
        ci = w.add_connection(topic, "sensor_msgs/msg/Imu", typestore=store)
        cg = w.add_connection("/gnss/fix", "sensor_msgs/msg/NavSatFix", typestore=store)
        msgs = [(int(t), p, ci) for t, p in zip(logs, payloads, strict=True)]
        msgs += [(t, p, cg) for t, p in fixes]
        for t, p, c in sorted(msgs, key=lambda m: m[0]):
            w.write(c, t, p)
    return out
