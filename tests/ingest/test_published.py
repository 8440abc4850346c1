"""Every published trajectory imports into the synced contract and reads back exactly."""

from __future__ import annotations

import numpy as np
import pytest

from morpinet_data.dataset.handoff import write_published_mcap
from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.ingest.published import list_trajectories, load_published
from morpinet_data.mcap.synced import imu_sample_times_ns, read_synced


def test_listing_has_periodic_trajectories_and_crops(data_root):
    names = list_trajectories(data_root)
    assert {"b", "g", "r"} <= set(names)
    assert "morpi_train/j" in names


def test_every_published_trajectory_round_trips(tmp_path, data_root):
    """Reading the synced MCAP back gives the .npy arrays; gyro deg/s -> rad/s the only change."""
    imported = 0
    for name in list_trajectories(data_root):
        try:
            traj = load_published(data_root, name)
        except MorpinetError as exc:
            assert name == "a" and "no IMU files" in str(exc)  # IMU_a_* are missing in this copy
            continue
        out = tmp_path / f"{name.replace('/', '_')}.mcap"
        write_published_mcap(out, traj)
        rec = read_synced(out)
        assert np.array_equal(rec.ned_m, traj.ned_m), name
        assert set(rec.imu) == set(traj.imu)
        for imu_id, arr in traj.imu.items():
            assert np.array_equal(rec.imu[imu_id][:, :3], arr[:, :3]), (name, imu_id)
            assert np.array_equal(rec.imu[imu_id][:, 3:], np.deg2rad(arr[:, 3:])), (name, imu_id)
            assert np.array_equal(rec.source_index[imu_id], np.arange(arr.shape[0]))
        assert rec.epoch_ns[0] == 0 and np.all(np.diff(rec.epoch_ns) == 100_000_000)
        imported += 1
    assert imported == len(list_trajectories(data_root)) - 1


def test_imu_grid_has_12_samples_per_epoch():
    t = imu_sample_times_ns(36, np.array([0, 100_000_000, 200_000_000]))
    assert t[12] == 100_000_000 and t[24] == 200_000_000
    assert t[1] == 8_333_333 and t[6] == 50_000_000
    assert np.all(np.diff(t) > 0)


def test_trajectory_a_without_imu_files_is_a_clear_error(data_root):
    with pytest.raises(MorpinetError, match=r"trajectory 'a': no IMU files"):
        load_published(data_root, "a")


def test_unknown_trajectory_lists_known_ones(data_root):
    with pytest.raises(MorpinetError, match=r"known: a, b, c"):
        load_published(data_root, "z")


def test_length_mismatch_breaks_the_contract(tmp_path, data_root):
    sd = tmp_path / "dataset" / "syncdata"
    (sd / "imu").mkdir(parents=True)
    (sd / "rtk").mkdir()
    src = data_root / "dataset" / "syncdata"
    np.save(sd / "rtk" / "ned_g.npy", np.load(src / "rtk" / "ned_g.npy"))
    np.save(sd / "imu" / "IMU_g_4.npy", np.load(src / "imu" / "IMU_g_4.npy")[:-5])
    with pytest.raises(InputFormatError, match=r"IMU_g_4.npy: 5143 IMU samples for 429 RTK epochs"):
        load_published(tmp_path, "g")


def test_import_is_byte_identical_twice(tmp_path, data_root):
    traj = load_published(data_root, "g")
    write_published_mcap(tmp_path / "a.mcap", traj)
    write_published_mcap(tmp_path / "b.mcap", traj)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
