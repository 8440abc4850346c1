"""A bag of trajectory g (IMUs 4 and 5 as sensor_msgs/msg/Imu at 120 Hz in REP-103, the
RTK track as NavSatFix) gives what the CSV path gives: the same sync, windows and PRMSE
with the shipped model; other rates within measured bounds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bagtools import Chain, sync_offset_samples

from morpinet_data.ingest.ros2 import read_bag
from morpinet_data.ingest.ros2.bag import open_bag, read_imu
from morpinet_data.synth.bags import FLU_FROM_SENSOR, write_recording_bag

pytest.importorskip("torch")


def _stamp_minus_device(bag: Path, sample_inputs) -> int:  # type: ignore[no-untyped-def]
    with open_bag(bag) as b:
        imu = read_imu(b, "/imu/4/data")
    return int(imu.header_ns[0] - sample_inputs[0]["4"].data["device_time_ns"][0])


def test_120hz_bag_equals_csv_path(csv_chain: Chain, bag_chain, bag_factory, sample_inputs) -> None:  # type: ignore[no-untyped-def]
    """Sync offset difference 0 samples; same window count and distance sum; PRMSE to 1e-6 m."""
    bag = bag_chain(120.0, 10.0)
    shift = _stamp_minus_device(bag_factory(120.0, 10.0), sample_inputs)
    d = sync_offset_samples(bag, csv_chain, shift)
    print(
        f"\n120 Hz / 10 Hz: sync offset diff {d:+.4f} samples, windows {bag.windows} vs "
        f"{csv_chain.windows}, dist {bag.dist_sum_m:.6f} vs {csv_chain.dist_sum_m:.6f} m, "
        f"PRMSE {bag.prmse_m:.9f} vs {csv_chain.prmse_m:.9f} m"
    )
    assert round(d) == 0 and abs(d) < 0.01
    assert bag.windows == csv_chain.windows
    assert bag.dist_sum_m == pytest.approx(csv_chain.dist_sum_m, abs=1e-9)
    assert abs(bag.prmse_m - csv_chain.prmse_m) < 1e-6
    assert bag.gt_interpolated == 0


def test_120hz_passes_through_bit_for_bit(bag_factory, sample_inputs) -> None:  # type: ignore[no-untyped-def]
    """At 120 Hz the samples are the bag's, exactly (REP-103 -> DOT sensor frame, sign flips)."""
    rec = read_bag(bag_factory(120.0, 10.0))
    src = sample_inputs[0]["4"].data
    got = rec.exports[0].data
    assert rec.exports[0].imu_id == "4" and got.height == src.height
    for ax in "xyz":
        assert np.array_equal(
            got[f"accel_{ax}_mps2"].to_numpy(), src[f"accel_{ax}_mps2"].to_numpy()
        )
    with open_bag(bag_factory(120.0, 10.0)) as b:
        imu = read_imu(b, "/imu/4/data")
    back = np.rad2deg(imu.gyro_rps * FLU_FROM_SENSOR)
    assert np.array_equal(got.select("gyro_x_dps", "gyro_y_dps", "gyro_z_dps").to_numpy(), back)
    assert rec.exports[0].report.to_json()["ros"]["log_minus_header_ns"]["median"] == 1_000_000


@pytest.mark.parametrize(("imu_hz", "gnss_hz"), [(100.0, 10.0), (200.0, 10.0), (120.0, 5.0)])
def test_other_rates(
    csv_chain: Chain, bag_chain, bag_factory, sample_inputs, imu_hz, gnss_hz
) -> None:  # type: ignore[no-untyped-def]
    """Resampled IMU / interpolated GNSS: sync within 2 samples (17 ms), windows within 2,
    PRMSE bounded."""
    c = bag_chain(imu_hz, gnss_hz)
    shift = _stamp_minus_device(bag_factory(120.0, 10.0), sample_inputs)
    d = sync_offset_samples(c, csv_chain, shift)
    print(
        f"\n{imu_hz:g} Hz IMU / {gnss_hz:g} Hz GNSS: sync offset diff {d:+.3f} samples, "
        f"windows {c.windows} vs {csv_chain.windows} ({c.gt_interpolated} GT interpolated), "
        f"dist {c.dist_sum_m:.4f} vs {csv_chain.dist_sum_m:.4f} m, PRMSE {c.prmse_m:.4f} vs "
        f"{csv_chain.prmse_m:.4f} m"
    )
    assert abs(d) < 2.0
    assert abs(c.windows - csv_chain.windows) <= 2
    if gnss_hz < 10:
        assert c.gt_interpolated > 0.3 * c.windows  # half the epochs are interpolated
        assert abs(c.prmse_m - csv_chain.prmse_m) < 0.05
    else:
        assert c.gt_interpolated == 0
        # D-Net reads accel content up to 60 Hz: a 100 Hz IMU loses 46-60 Hz (measured 5.5 m)
        assert csv_chain.prmse_m < c.prmse_m < 4 * csv_chain.prmse_m


def test_nmea_sentence_bag_equals_csv_path(
    tmp_path_factory, csv_chain: Chain, sample_inputs
) -> None:  # type: ignore[no-untyped-def]
    """GNSS as nmea_msgs/msg/Sentence (the sample's NMEA lines, one a message, through the
    NMEA reader): the same fixes, column for column, and the same sync (0 samples)."""
    from morpinet_data import api

    tmp = tmp_path_factory.mktemp("sentence")
    bag = write_recording_bag(tmp / "bag", *sample_inputs, gnss="sentence")
    raw = tmp / "mcap" / "raw" / "g.mcap"
    res = api.ingest_bag(bag, raw, recording="g")
    assert res.fixes.data.equals(sample_inputs[1].data)
    assert res.fixes.report.to_json()["ros"]["type"] == "nmea_msgs/msg/Sentence"
    s = api.sync(raw, tmp / "mcap" / "synced" / "g.mcap")
    shift = _stamp_minus_device(bag, sample_inputs)
    d = sync_offset_samples(Chain(tmp, s, 0, 0.0, 0.0, 0), csv_chain, shift)
    assert round(d) == 0 and abs(d) < 0.01
    assert s.report.clocks["4"].drift_ppm == csv_chain.sync.report.clocks["4"].drift_ppm
