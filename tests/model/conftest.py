"""Fixtures of the model tests: a small real training set."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from morpinet_data.dataset.handoff import write_published_mcap
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.dataset.windows import build_dataset
from morpinet_data.ingest.published import load_published


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    """The ``tiny`` set of tests/test_train_evaluate.py: published recording e as the
    training split (about 1,800 windows), paper validation; its dataset folder."""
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
                "training": {"epochs": 2, "batch_size": 512, "validation": "paper"},
            }
        )
    )
    build_dataset(load_pipeline(p, data_root), build, build / "datasets" / "tiny")
    return build / "datasets" / "tiny"
