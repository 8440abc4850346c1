"""Windows and the dataset card, against independent computations from the .npy files.

Synced MCAPs are written into tmp_path by import (write_published_mcap) from the
public dataset; small pipelines for the tests are written there too.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest
import yaml

from morpinet_data.dataset.card import train_statistics, window_columns
from morpinet_data.dataset.handoff import write_published_mcap
from morpinet_data.dataset.pipeline import CleaningConfig, WindowConfig, load_pipeline
from morpinet_data.dataset.windows import (
    FLAG_DISTANCE,
    FLAG_FIRST,
    FLAG_HEADING,
    FLAG_NEIGHBOUR,
    WINDOW_SCHEMA,
    _TrainStatistics,
    build_dataset,
    load_split,
    recording_windows,
    synced_mcap_path,
    window_table,
)
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.published import load_published
from morpinet_data.mcap.reader import read_mcap
from morpinet_data.mcap.synced import read_synced
from morpinet_data.mcap.writer import ChannelStream, write_mcap

WIN, CLEAN = WindowConfig(), CleaningConfig()


@pytest.fixture(scope="module")
def synced_dir(tmp_path_factory, data_root) -> Path:
    """Build folder with the published d, e, f, g (test), h (train), b (ins) imported."""
    build = tmp_path_factory.mktemp("build")
    for name in ("d", "e", "f", "g", "h", "b"):
        out = build / "mcap" / "synced" / "published" / f"{name}.mcap"
        write_published_mcap(out, load_published(data_root, name))
    return build


def _pipeline(tmp: Path, recs: list[dict], name: str = "t") -> Path:
    d = tmp / "pipelines"
    d.mkdir(exist_ok=True)
    p = d / f"{name}.yaml"
    p.write_text(yaml.safe_dump({"schema_version": 1, "name": name, "recordings": recs}))
    return p


def test_test_windows_match_an_independent_computation(synced_dir, data_root):
    """Stride 2 on d, e, f, g: counts and GT distances from ned_<traj>.npy, samples from IMU_*.npy."""
    for traj in "defg":
        ned = np.load(data_root / "dataset" / "syncdata" / "rtk" / f"ned_{traj}.npy")
        m = ned.shape[0]
        k = np.arange(0, m - 2, 2)  # every complete window: epochs k .. k + 2
        dn, de = (ned[k + 2, :2] - ned[k, :2]).T
        dist = np.hypot(dn, de)
        synced = read_synced(synced_dir / "mcap" / "synced" / "published" / f"{traj}.mcap")
        w = recording_windows(synced, "test", WIN, CLEAN)
        assert w.start_epoch.size == (m - 3) // 2 + 1
        assert np.array_equal(w.start_epoch, k)
        assert np.array_equal(w.dist_m, dist)
        assert not w.flags.any()  # test windows are never cleaned
        imu = np.load(data_root / "dataset" / "syncdata" / "imu" / f"IMU_{traj}_3.npy")
        rec = load_pipeline(
            _pipeline(synced_dir, [{"name": traj, "source": "published", "split": "test"}]),
            data_root,
        ).available()[0]
        table = window_table(rec, synced, w, WIN)
        rows = table.filter(pads.field("imu") == "3")
        x = np.asarray(rows.column("samples").combine_chunks().values).reshape(-1, 6, 24)
        for i in (0, 7, x.shape[0] - 1):
            expect = imu[12 * k[i] : 12 * k[i] + 24].copy()
            expect[:, 3:] = np.deg2rad(expect[:, 3:])
            assert np.array_equal(x[i], expect.T.astype(np.float32)), (traj, i)


def test_train_windows_equal_the_publishers_first_m_minus_3(synced_dir, data_root):
    """Stride 1 on h: the publisher's loop makes windows k = 0 .. M-4; ours add the final one."""
    ned = np.load(data_root / "dataset" / "syncdata" / "rtk" / "ned_h.npy")
    m = ned.shape[0]
    synced = read_synced(synced_dir / "mcap" / "synced" / "published" / "h.mcap")
    w = recording_windows(synced, "train", WIN, CLEAN)
    assert w.start_epoch.size == m - 2
    pub_k = np.arange(m - 3)
    assert np.array_equal(w.start_epoch[: m - 3], pub_k)
    d = ned[pub_k + 2, :2] - ned[pub_k, :2]
    assert np.array_equal(w.dist_m[: m - 3], np.hypot(d[:, 0], d[:, 1]))
    assert np.array_equal(w.heading_rad[: m - 3], np.mod(np.arctan2(d[:, 0], d[:, 1]), 2 * np.pi))


def test_cleaning_flags_follow_the_protocol(synced_dir):
    synced = read_synced(synced_dir / "mcap" / "synced" / "published" / "h.mcap")
    w = recording_windows(synced, "train", WIN, CLEAN)
    assert w.flags[0] & FLAG_FIRST
    jump = np.nan_to_num(np.abs(w.dheading_rad)) > 0.5
    assert np.array_equal((w.flags & FLAG_HEADING) > 0, jump)
    for i in np.flatnonzero(jump):
        for j in (i - 1, i + 1):
            if 0 <= j < w.flags.size and not jump[j]:
                assert w.flags[j] & FLAG_NEIGHBOUR
    assert np.array_equal((w.flags & FLAG_DISTANCE) > 0, w.dist_m > 0.5)
    assert np.isnan(w.dheading_rad[0])
    d = np.diff(w.heading_rad)
    assert np.allclose(w.dheading_rad[1:], np.mod(d + np.pi, 2 * np.pi) - np.pi)


def test_train_statistics_start_after_the_last_training_table(tmp_path, synced_dir, data_root):
    """The card's training statistics start once every training recording has come,
    in whatever order, and are those of the tables in the pipeline's order."""
    recs = [{"name": n, "source": "published", "split": "train"} for n in ("d", "g", "h")]
    recs.append({"name": "e", "source": "published", "split": "test"})
    pipe = load_pipeline(_pipeline(tmp_path, recs), data_root)
    card = build_dataset(pipe, synced_dir, tmp_path / "ds", jobs=2)
    cols = {
        n: window_columns(pq.read_table(tmp_path / "ds" / "windows" / f"{n}.parquet"), s)
        for n, s in (("d", "train"), ("g", "train"), ("h", "train"), ("e", "test"))
    }
    early = _TrainStatistics(["d", "g", "h"], WIN.samples)
    try:
        for n in ("h", "e", "g"):  # the largest first, as the workers finish them
            early.add({"name": n, "_columns": cols[n]})
            assert early.future is None, n
        early.add({"name": "d", "_columns": cols["d"]})
        assert early.future is not None
        got = early.result()
    finally:
        early.pool.shutdown()
    assert got == train_statistics([cols["d"], cols["g"], cols["h"]], WIN.samples)
    assert got["channels"] == card.stats["channels"] and got["dist_m"] == card.stats["dist_m"]
    assert got["dist_m"]["count"] == card.splits["train"].rows_after  # clean rows of d, g, h


def test_dataset_build_card_loader_and_determinism(tmp_path, synced_dir, data_root):
    recs = [
        {"name": "h", "source": "published", "split": "train"},
        {"name": "g", "source": "published", "split": "test"},
        {"name": "b", "source": "published", "split": "ins"},
        {"name": "a", "source": "published", "split": "train", "optional": True},
    ]
    pipe = load_pipeline(_pipeline(tmp_path, recs), data_root)
    out1, out2 = tmp_path / "ds1", tmp_path / "ds2"
    card = build_dataset(pipe, synced_dir, out1)
    build_dataset(pipe, synced_dir, out2, jobs=2)
    for f in ("dataset.json", "windows/h.parquet", "windows/g.parquet", "windows/b.parquet"):
        assert (out1 / f).read_bytes() == (out2 / f).read_bytes(), f
    assert card.missing[0]["name"] == "a"
    assert card.splits["train"].windows_before == 2468 - 2
    assert card.splits["train"].windows_after < card.splits["train"].windows_before
    assert card.splits["test"].windows_after == (429 - 3) // 2 + 1
    assert card.pipeline["definition_sha256"] == pipe.dataset_sha256
    assert all(len(r["mcap_sha256"]) == 64 for r in card.recordings)
    norm = card.normalization
    assert len(norm["mean"]) == 6 and norm["mean"][2] == pytest.approx(-9.7, abs=0.2)
    # Plain pyarrow reads the folder as one dataset with the declared schema.
    table = pads.dataset(out1 / "windows", format="parquet").to_table()
    assert table.schema.remove_metadata() == WINDOW_SCHEMA.remove_metadata()
    assert table.num_rows == sum(r["rows_before"] for r in card.recordings)
    assert (
        pq.ParquetFile(out1 / "windows" / "h.parquet").metadata.row_group(0).column(0).compression
        == "ZSTD"
    )
    # The typed loader: float32 tensors (N, 6, 24), clean windows only.
    train = load_split(out1, "train")
    assert tuple(train.x.shape) == (card.splits["train"].rows_after, 6, 24)
    assert str(train.x.dtype) == "torch.float32" and train.dist_m.shape[0] == train.x.shape[0]
    test = load_split(out1, "test", clean=False)
    assert set(test.imu) == {"1", "2", "3", "4", "5"}


def test_missing_mcap_and_broken_contract_leave_nothing(tmp_path, synced_dir, data_root):
    pipe = load_pipeline(
        _pipeline(tmp_path, [{"name": "e", "source": "published", "split": "test"}]), data_root
    )
    empty_build = tmp_path / "b"
    with pytest.raises(Exception, match="synced MCAP of recording 'e' not found"):
        build_dataset(pipe, empty_build, tmp_path / "ds")
    # An MCAP whose IMU has 11 samples for one epoch breaks the 12-per-epoch contract.
    good = synced_mcap_path(pipe.available()[0], synced_dir)
    contents = read_mcap(good)
    from morpinet_data.mcap.reader import read_topic_frames

    frames = read_topic_frames(good, ["/imu/1", "/rtk/ned"])
    bad = empty_build / "mcap" / "synced" / "published" / "e.mcap"
    imu = frames["/imu/1"][:-1]
    write_mcap(
        bad,
        [
            ChannelStream(
                "/imu/1",
                "morpinet.SyncedImu",
                b"{}",
                imu["log_time_ns"].to_numpy(),
                [json.dumps(r).encode() for r in imu.drop("log_time_ns").to_dicts()],
            ),
            ChannelStream(
                "/rtk/ned",
                "morpinet.RtkNed",
                b"{}",
                frames["/rtk/ned"]["log_time_ns"].to_numpy(),
                [json.dumps(r).encode() for r in frames["/rtk/ned"].drop("log_time_ns").to_dicts()],
            ),
        ],
        [("recording", contents.metadata["recording"])],
    )
    with pytest.raises(InputFormatError, match="exactly 12 per epoch"):
        build_dataset(pipe, empty_build, tmp_path / "ds")
    assert not (tmp_path / "ds").exists()
    assert not list(tmp_path.glob(".ds*"))


def test_load_split_says_why_a_split_has_no_windows(tmp_path, synced_dir, data_root):
    """No recording in the split, none of the named ones, or every window flagged."""
    recs = [{"name": "h", "source": "published", "split": "train"}]
    p = _pipeline(tmp_path, recs)
    doc = yaml.safe_load(p.read_text())
    doc["cleaning"] = {"max_distance_m": 1e-6}  # no window of h moves less than 1 um
    p.write_text(yaml.safe_dump(doc))
    out = tmp_path / "ds"
    card = build_dataset(load_pipeline(p, data_root), synced_dir, out)
    assert card.splits["train"].windows_after == 0 < card.splits["train"].windows_before
    n = load_split(out, "train", clean=False).x.shape[0]  # a row per IMU and window
    assert n == 5 * card.splits["train"].windows_before
    with pytest.raises(InputFormatError, match=rf"no windows in split train: all {n} .* flagged"):
        load_split(out, "train")
    with pytest.raises(InputFormatError, match="split test: the pipeline needs recordings with"):
        load_split(out, "test")
    with pytest.raises(InputFormatError, match=r"recording\(s\) zz in split train: .* none of"):
        load_split(out, "train", recordings=["zz"])


def test_load_split_errors(tmp_path):
    with pytest.raises(InputFormatError, match="not a dataset directory"):
        load_split(tmp_path, "train")
