"""``ingest --bag`` and ``export-bag`` through the CLI: discovery, named topics and
mountings, one-line errors (exit 1 for bad input, 2 for bad usage), nothing left behind."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from morpinet_data.cli.app import app
from morpinet_data.mcap.raw import read_raw

runner = CliRunner()


def _cli(*args: object):  # type: ignore[no-untyped-def]
    return runner.invoke(app, [str(a) for a in args])


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_ingest_bag_discovers_topics(tmp_path: Path, short_bag) -> None:  # type: ignore[no-untyped-def]
    r = _cli("ingest", "--bag", short_bag["mcap"], "--out", tmp_path / "g.mcap")
    assert r.exit_code == 0, r.output
    raw = read_raw(tmp_path / "g.mcap")
    assert sorted(raw.imus) == ["4", "5"] and raw.rtk_utc_ns.size == 200  # 20 s at 10 Hz
    assert "imu 4: /imu/4/data" in r.stderr and "gnss: /gnss/fix" in r.stderr


def test_ingest_bag_named_topics_and_mount(tmp_path: Path, short_bag) -> None:  # type: ignore[no-untyped-def]
    """--imu 4=/imu/4/data --gnss /gnss/fix --mount 4=frd: only IMU 4, its y and z axes
    flipped against the default flu (FRD = diag(1, -1, -1) FLU)."""
    bag = short_bag["sqlite3"]
    flu = tmp_path / "flu.mcap"
    frd = tmp_path / "frd.mcap"
    assert _cli("ingest", "--bag", bag, "--out", flu).exit_code == 0
    r = _cli(
        "ingest",
        "--bag",
        bag,
        "--imu",
        "4=/imu/4/data",
        "--gnss",
        "/gnss/fix",
        "--mount",
        "4=frd",
        "--out",
        frd,
    )
    assert r.exit_code == 0, r.output
    a, b = read_raw(flu), read_raw(frd)
    assert sorted(b.imus) == ["4"]
    acc_flu, acc_frd = a.imus["4"].accel_mps2, b.imus["4"].accel_mps2
    assert np.array_equal(acc_frd, acc_flu * np.array([1.0, -1.0, -1.0]))


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["--imu", "4"], 2, "'4': expected ID=VALUE"),
        (["--imu", "4=raw_imu_g_4.csv.gz"], 2, "with --bag, --imu names a topic"),
        (["--rtk", "rtk_g.nmea.gz"], 2, "--rtk is for DOT exports"),
        (["--imu", "4=/imu/9/data"], 1, "--imu 4=/imu/9/data: no such topic"),
        (["--gnss", "/fix"], 1, "--gnss /fix: no such topic (GNSS topics: /gnss/fix)"),
        (["--mount", "4=sideways"], 1, "sideways"),
        (["--mount", "7=frd"], 1, "--mount for IMU id(s) 7"),
    ],
)
def test_ingest_bag_errors(tmp_path: Path, short_bag, args, code, message) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    out.mkdir()
    r = _cli("ingest", "--bag", short_bag["mcap"], *args, "--out", out / "g.mcap")
    assert r.exit_code == code, r.output
    assert message in r.stderr
    if code == 1:
        lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
        assert len(lines) == 1 and "Traceback" not in r.stderr
    assert _files(out) == []


def test_ingest_missing_bag(tmp_path: Path) -> None:
    r = _cli("ingest", "--bag", tmp_path / "nope", "--out", tmp_path / "g.mcap")
    assert r.exit_code == 1 and "bag not found" in r.stderr
    assert _files(tmp_path) == []


def test_export_bag_errors(tmp_path: Path, bag_chain) -> None:  # type: ignore[no-untyped-def]
    synced = bag_chain(120.0, 10.0).build / "mcap" / "synced" / "g.mcap"
    r = _cli("export-bag", synced, "--out", tmp_path / "bag", "--storage", "zip")
    assert r.exit_code == 2 and "'zip': expected mcap or sqlite3" in r.stderr
    r = _cli("export-bag", tmp_path / "none.mcap", "--out", tmp_path / "bag")
    assert r.exit_code == 1 and "none.mcap" in r.stderr
    assert _files(tmp_path) == []
