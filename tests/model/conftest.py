"""Fixtures of the model tests: a small real training set."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def tiny_dataset(tiny: tuple[object, Path]) -> Path:
    """The dataset folder of the ``tiny`` set (tests/conftest.py): published recording e as
    the training split (about 1,800 windows), paper validation."""
    return tiny[1] / "datasets" / "tiny"
