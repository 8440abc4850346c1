"""Shared fixtures.

Real data: the public MoRPINet dataset beside the checkout
(``../shared/datasets/morpinet-public``, or ``$MORPINET_DATA``) and the embedded
sample in ``data/sample``. Tests needing the former are skipped when it is absent
(CI always has it); small derived files are written into ``tmp_path`` with the
project's own writers, from real rows.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from morpinet_data.ingest.dot_csv import DotExport, column_name, read_dot_csv

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"


def _shared_root() -> Path:
    env = os.environ.get("MORPINET_DATA")
    return Path(env) if env else REPO.parent / "shared" / "datasets" / "morpinet-public"


def _file_stats(root: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="session", autouse=True)
def shared_dataset_untouched() -> Iterator[None]:
    """No test may change the shared dataset (it is read-only, but the tests run as root
    on CI, and a symlinked copy written through once emptied one of its files): every
    file's size and mtime are the same after the session as before it."""
    root = _shared_root()
    before = _file_stats(root) if root.is_dir() else {}
    yield
    if before:
        after = _file_stats(root)
        changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
        assert not changed, f"tests changed the shared dataset at {root}: {changed[:5]}"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The checkout (pipelines/, data/sample, Makefile)."""
    return REPO


@pytest.fixture(scope="session")
def sample_dir() -> Path:
    """The embedded sample (data/sample): raw g IMUs 4 and 5 and the rebuilt RTK log."""
    return SAMPLE


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = _shared_root()
    if not (root / "dataset" / "syncdata" / "rtk").is_dir():
        pytest.skip(f"public MoRPINet dataset not found at {root}")
    return root


@pytest.fixture(scope="session")
def raw_csv(data_root: Path) -> dict[str, Path]:
    d = data_root / "dataset" / "raw_data" / "imu_csv"
    return {"4": d / "raw_imu_g_4.csv", "5": d / "raw_imu_g_5.csv"}


@pytest.fixture(scope="session")
def export_g4() -> DotExport:
    """IMU 4 of trajectory g, parsed from the embedded sample (real data)."""
    return read_dot_csv(SAMPLE / "raw_imu_g_4.csv.gz")


@pytest.fixture(scope="session")
def dot_rows(export_g4: DotExport) -> pl.DataFrame:
    """The first 600 measurement rows of raw_imu_g_4 under their DOT header names."""
    return (
        export_g4.data.head(600)
        .rename({column_name(h): h for h in export_g4.headers})
        .select(export_g4.headers)
    )


@pytest.fixture(scope="session")
def ned_g(data_root: Path) -> np.ndarray:
    return np.load(data_root / "dataset" / "syncdata" / "rtk" / "ned_g.npy")


@pytest.fixture(scope="session")
def tiny(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> tuple[object, Path]:
    """One published recording (e) as the training split, paper validation: a few seconds
    an epoch. ``(pipeline, build)``; its dataset is ``build/datasets/tiny``."""
    import yaml

    from morpinet_data.dataset.handoff import write_published_mcap
    from morpinet_data.dataset.pipeline import load_pipeline
    from morpinet_data.dataset.windows import build_dataset
    from morpinet_data.ingest.published import load_published

    root = tmp_path_factory.mktemp("tiny")
    build = root / "build"
    write_published_mcap(
        build / "mcap" / "synced" / "published" / "e.mcap", load_published(data_root, "e")
    )
    p = root / "tiny.yaml"
    p.write_text(
        yaml.safe_dump(
            {
                "schema_version": 1,
                "name": "tiny",
                "recordings": [{"name": "e", "source": "published", "split": "train"}],
                "training": {"epochs": 4, "batch_size": 512, "validation": "paper"},
            }
        )
    )
    pipe = load_pipeline(p, data_root)
    build_dataset(pipe, build, build / "datasets" / "tiny")
    return pipe, build
