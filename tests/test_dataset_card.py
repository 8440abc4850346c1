"""The dataset folder as other tools read it: Hugging Face ``datasets``, polars, pyarrow.

Synced MCAPs of the published h, o (train), g (test), b (ins) and the gain crop
morpi_train/j are imported into tmp_path from the public dataset; the pipeline has
five splits, so file-name split guessing (what ``datasets`` does without the card)
would drop most files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest
import yaml

from morpinet_data.core.digest import sha256_file
from morpinet_data.dataset.card import QUANTILE_LEVELS
from morpinet_data.dataset.handoff import write_published_mcap
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.dataset.windows import build_dataset
from morpinet_data.ingest.published import load_published
from morpinet_data.records import DatasetCard, validate_document


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, data_root) -> tuple[Path, DatasetCard]:
    root = tmp_path_factory.mktemp("card")
    build = root / "build"
    recs = [
        ("h", "train"),
        ("o", "val"),
        ("g", "test"),
        ("b", "ins"),
        ("morpi_train/j", "morpi_gain"),
    ]
    for name, _ in recs:
        out = build / "mcap" / "synced" / "published" / f"{name.replace('/', '_')}.mcap"
        write_published_mcap(out, load_published(data_root, name))
    p = root / "pipelines" / "card.yaml"
    p.parent.mkdir()
    p.write_text(
        yaml.safe_dump(
            {
                "schema_version": 1,
                "name": "card",
                "recordings": [{"name": n, "source": "published", "split": s} for n, s in recs],
            }
        )
    )
    out = build / "datasets" / "card"
    card = build_dataset(load_pipeline(p, data_root), build, out)
    return out, card


def test_card_validates_and_reads_back(dataset):
    out, card = dataset
    doc = json.loads((out / "dataset.json").read_text())
    assert validate_document("record.dataset", doc) == []
    assert DatasetCard.read(out / "dataset.json") == card
    # sha256 per Parquet file, and the row counts of the files themselves
    for rel, f in card.files.items():
        assert f["sha256"] == sha256_file(out / rel)
        assert f["rows"] == pq.ParquetFile(out / rel).metadata.num_rows
    assert card.rates == {"imu_hz": 120.0, "rtk_hz": 10.0}
    assert card.features["samples"]["shape"] == [6, 24]
    assert card.features["samples"]["units"] == ["m/s^2"] * 3 + ["rad/s"] * 3


def test_stats_match_an_independent_computation(dataset):
    out, card = dataset
    t = pq.read_table(out / "windows" / "h.parquet")
    clean = t.column("flags").to_numpy() == 0
    x = np.asarray(t.column("samples").to_pylist(), dtype=np.float32)[clean].reshape(-1, 6, 24)
    dist = t.column("dist_m").to_numpy()[clean]
    accel_z = x[:, 2, :].astype(np.float64).ravel()
    s = card.stats["channels"]["accel_z_mps2"]
    assert s["count"] == accel_z.size
    assert s["mean"] == pytest.approx(accel_z.mean(), abs=1e-6)
    assert s["std"] == pytest.approx(accel_z.std(), abs=1e-6)
    assert s["min"] == pytest.approx(accel_z.min()) and s["max"] == pytest.approx(accel_z.max())
    assert s["quantiles"] == pytest.approx(np.quantile(accel_z, QUANTILE_LEVELS), abs=1e-6)
    d = card.stats["dist_m"]
    assert d["count"] == dist.size and d["mean"] == pytest.approx(dist.mean(), abs=1e-9)
    # the same mean as the normalization block (computed the other way, from the MCAP)
    assert card.normalization["mean"][2] == pytest.approx(s["mean"], abs=1e-6)


def test_hugging_face_datasets_loads_every_split(dataset, tmp_path, monkeypatch):
    out, card = dataset
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    datasets = pytest.importorskip("datasets")
    ds = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "hf"))
    want = {s: c.rows_before for s, c in card.splits.items()}
    assert set(want) == {"train", "val", "test", "ins", "morpi_gain"}
    assert {s: ds[s].num_rows for s in ds} == want
    row = ds["test"][0]
    assert len(row["samples"]) == 144 and row["split"] == "test"
    # the card's front matter is what datasets read
    front = yaml.safe_load((out / "README.md").read_text().split("---\n")[1])
    assert front["license"] and front["citation"].endswith("(2024)")
    assert [c["split"] for c in front["configs"][0]["data_files"]] == list(want)


def test_polars_and_pyarrow_read_the_folder(dataset):
    out, card = dataset
    total = sum(c.rows_before for c in card.splits.values())
    df = pl.read_parquet(out / "windows" / "*.parquet")
    assert df.height == total
    assert df.filter(pl.col("split") == "train").height == card.splits["train"].rows_before
    assert pads.dataset(out / "windows", format="parquet").count_rows() == total
