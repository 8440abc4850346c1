"""Helpers and fixtures of the scale tests: the embedded sample through the tools themselves."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from morpinet_data.cli.app import app

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "data" / "sample"
runner = CliRunner()


def run_cli(*args: object) -> object:
    """``morpinet-data ARGS`` in-process (typer's runner: stdout and stderr apart)."""
    return runner.invoke(app, [str(a) for a in args])


def sample_pipeline_build(root: Path, synced_g: Path) -> Path:
    """``root/pipelines/sample.yaml`` (the sample pipeline, its raw paths made absolute)
    and ``root/build`` holding the sample's synced MCAP ``synced_g``; the pipeline's path."""
    pipe = root / "pipelines" / "sample.yaml"
    pipe.parent.mkdir()
    text = (REPO / "pipelines" / "sample.yaml").read_text()
    pipe.write_text(text.replace("data/sample/", f"{SAMPLE}/"))
    synced_dir = root / "build" / "mcap" / "synced"
    synced_dir.mkdir(parents=True)
    shutil.copy(synced_g, synced_dir / "g.mcap")
    return pipe


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree(root: Path) -> dict[str, str]:
    """Every file under ``root`` (hidden ones too) -> its sha256."""
    out = {}
    for dirpath, _dirs, names in os.walk(root):
        for n in names:
            p = Path(dirpath) / n
            if not p.is_symlink():
                out[str(p.relative_to(root))] = sha256(p)
    return out


@pytest.fixture(scope="session")
def sample_mcaps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(raw, synced) MCAPs of the sample's trajectory g (IMUs 4 and 5)."""
    base = tmp_path_factory.mktemp("sample_mcaps")
    raw, synced = base / "g.raw.mcap", base / "g.mcap"
    r = run_cli(
        "ingest",
        "--imu",
        SAMPLE / "raw_imu_g_4.csv.gz",
        "--imu",
        SAMPLE / "raw_imu_g_5.csv.gz",
        "--rtk",
        SAMPLE / "rtk_g.nmea.gz",
        "--recording",
        "g",
        "--out",
        raw,
    )
    assert r.exit_code == 0, r.stderr
    r = run_cli("sync", raw, "--out", synced)
    assert r.exit_code == 0, r.stderr
    return raw, synced
