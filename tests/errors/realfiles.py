"""Real files for the bad-input catalog, the fuzzing and the kill tests.

Everything here is made at test time from real data: the embedded sample
(``data/sample``: raw DOT exports of trajectory g and its RTK log) and the
public dataset (``../shared``: the gain crops ``morpi_train/j`` and ``k``),
run through the tools themselves (ingest, sync, import-published, windows,
train) into a session folder. Cases then copy and mutate these files; nothing
is written by hand.
"""

from __future__ import annotations

import gzip
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from morpinet_data.cli.app import app
from morpinet_data.ingest.rtk import read_rtk_log
from morpinet_data.ingest.rtk.nmea import nmea_checksums
from morpinet_data.synth.pos import write_pos

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "data" / "sample"
# `ingest` of the embedded sample (both IMUs and the RTK log), without --out.
SAMPLE_INGEST: list[object] = [
    "--imu",
    SAMPLE / "raw_imu_g_4.csv.gz",
    "--imu",
    SAMPLE / "raw_imu_g_5.csv.gz",
    "--rtk",
    SAMPLE / "rtk_g.nmea.gz",
    "--recording",
    "g",
]
runner = CliRunner()


def run_cli(*args: object) -> object:
    """``morpinet-data ARGS`` in-process (typer's runner: stdout and stderr apart)."""
    return runner.invoke(app, [str(a) for a in args])


def sentence(body: str) -> str:
    """``$BODY*HH`` with the right checksum."""
    return f"${body}*{int(nmea_checksums([body.encode()])[0]):02X}"


def set_field(line: str, index: int, value: str) -> str:
    """An NMEA sentence with field ``index`` (0 = the address) replaced, checksum redone."""
    body = line[1 : line.index("*")].split(",")
    body[index] = value
    return sentence(",".join(body))


def files_under(root: Path) -> set[str]:
    """Every file under ``root`` (hidden ones too), relative."""
    out = set()
    for dirpath, _dirs, names in os.walk(root):
        for n in names:
            out.add(os.path.relpath(os.path.join(dirpath, n), root))
    return out


@dataclass(frozen=True)
class Real:
    """Session files: the sample, its tool outputs, a small published pipeline built."""

    base: Path
    nmea_lines: list[str]  # the sample RTK log, decompressed
    csv4: Path  # sample IMU 4 export (gz)
    csv5: Path
    small_csv: Path  # the first 3000 rows of IMU 4's export (for fast RTK-error cases)
    pos: Path  # the sample RTK track as an RTKLIB .pos (written by write_pos)
    raw_mcap: Path  # ingest of the sample
    synced_mcap: Path  # sync of raw_mcap
    data_root: Path | None  # the public dataset
    mini_pipeline: Path | None  # pipelines/mini.yaml: train morpi_train/j, test morpi_train/k
    mini_build: Path | None  # its build folder (synced MCAPs, dataset, model)


def _small_csv(src: Path, dst: Path, rows: int) -> Path:
    lines = gzip.decompress(src.read_bytes()).decode().splitlines(keepends=True)
    dst.write_text("".join(lines[: 2 + rows]))
    return dst


MINI = """schema_version: 1
name: mini
description: two MoRPI gain crops of the public dataset (small and fast)
recordings:
  - {name: morpi_train/j, source: published, split: train}
  - {name: morpi_train/k, source: published, split: test}
training: {epochs: 1, validation: paper, batch_size: 512}
evaluation: {morpi_gain: {A: 0.86, G: 2.42}}
"""


@pytest.fixture(scope="session")
def real(tmp_path_factory: pytest.TempPathFactory) -> Real:
    base = tmp_path_factory.mktemp("real")
    nmea = gzip.decompress((SAMPLE / "rtk_g.nmea.gz").read_bytes()).decode().splitlines()
    small = _small_csv(SAMPLE / "raw_imu_g_4.csv.gz", base / "raw_imu_g_4.csv", 3000)
    fixes = read_rtk_log(SAMPLE / "rtk_g.nmea.gz")
    d = fixes.data
    pos = base / "rtk_g.pos"
    write_pos(
        pos,
        d["utc_ns"].to_numpy(),
        d["latitude_deg"].to_numpy(),
        d["longitude_deg"].to_numpy(),
        d["height_m"].to_numpy(),
        d["quality_code"].to_numpy() * 0 + 1,
        d["satellites"].to_numpy(),
    )
    raw = base / "raw" / "g.mcap"
    r = run_cli("ingest", *SAMPLE_INGEST, "--out", raw)
    assert r.exit_code == 0, r.stderr
    synced = base / "synced" / "g.mcap"
    r = run_cli("sync", raw, "--out", synced)
    assert r.exit_code == 0, r.stderr
    root = REPO.parent / "shared" / "datasets" / "morpinet-public"
    root = Path(os.environ.get("MORPINET_DATA", root))
    mini = build = None
    if (root / "dataset" / "syncdata" / "morpi_train").is_dir():
        (base / "pipelines").mkdir()
        mini = base / "pipelines" / "mini.yaml"
        mini.write_text(MINI)
        build = base / "build"
        pub = build / "mcap" / "synced" / "published"
        for args in (
            (
                "import-published",
                "--root",
                root,
                "--recording",
                "morpi_train/j",
                "--recording",
                "morpi_train/k",
                "--out-dir",
                pub,
            ),
            ("windows", mini, "--data", root, "--build", build),
            ("train", mini, "--build", build),
        ):
            r = run_cli(*args)
            assert r.exit_code == 0, r.stderr
    return Real(
        base=base,
        nmea_lines=nmea,
        csv4=SAMPLE / "raw_imu_g_4.csv.gz",
        csv5=SAMPLE / "raw_imu_g_5.csv.gz",
        small_csv=small,
        pos=pos,
        raw_mcap=raw,
        synced_mcap=synced,
        data_root=root if mini else None,
        mini_pipeline=mini,
        mini_build=build,
    )


def copy_tree(src: Path, dst: Path) -> Path:
    """A copy of ``src`` (symlinks resolved) at ``dst``."""
    shutil.copytree(src, dst, symlinks=False)
    return dst
