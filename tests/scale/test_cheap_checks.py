"""Cheap things first: names, flags and YAML values are checked before any parsing.

* An IMU export whose name gives no id, or two exports with one id, are reported
  before the RTK log is opened (before, the log was parsed first: 10 s and 2.6 GB for
  a 200 MB log). What the process opens is watched with an audit hook (``open``
  events, every thread).
* ``-v -q`` together is a usage error (exit 2), as every other bad flag combination.
* A date that is no real day in a manifest or a pipeline is named with its line,
  column and value (before: ``not valid YAML: ValueError: month must be in 1..12``).
* Ray's start-up notices stay off stderr unless ``-v``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from scalefiles import REPO, SAMPLE, run_cli

_opened: list[str] | None = None


def _audit(event: str, args: tuple[object, ...]) -> None:
    if event == "open" and _opened is not None and args and isinstance(args[0], str | Path):
        _opened.append(os.fspath(args[0]))  # type: ignore[arg-type]


sys.addaudithook(_audit)  # audit hooks cannot be removed: idle outside `opened`


@contextmanager
def watching_opens() -> Iterator[list[str]]:
    """The files this process opens inside the block (any thread)."""
    global _opened
    _opened = []
    try:
        yield _opened
    finally:
        _opened = None


def test_a_duplicate_imu_id_is_reported_before_the_rtk_log_is_read(tmp_path: Path) -> None:
    rtk = shutil.copy(SAMPLE / "rtk_g.nmea.gz", tmp_path / "rtk.nmea.gz")
    args = [
        "ingest",
        "--imu",
        SAMPLE / "raw_imu_g_4.csv.gz",
        "--imu",
        f"4={SAMPLE / 'raw_imu_g_5.csv.gz'}",
    ]
    with watching_opens() as opened:
        r = run_cli(*args, "--rtk", rtk, "--out", tmp_path / "out.mcap")
    assert r.exit_code == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: {SAMPLE / 'raw_imu_g_5.csv.gz'}: two exports have the same IMU id '4' "
        f"({SAMPLE / 'raw_imu_g_4.csv.gz'} and {SAMPLE / 'raw_imu_g_5.csv.gz'}); name them as ID=PATH"
    ]
    assert str(rtk) not in opened
    assert not any(p.endswith(".csv.gz") for p in opened)  # nor any export
    assert sorted(os.listdir(tmp_path)) == ["rtk.nmea.gz"]


def test_an_imu_name_without_an_id_is_reported_before_the_rtk_log_is_read(tmp_path: Path) -> None:
    rtk = shutil.copy(SAMPLE / "rtk_g.nmea.gz", tmp_path / "rtk.nmea.gz")
    imu = shutil.copy(SAMPLE / "raw_imu_g_4.csv.gz", tmp_path / "front.csv.gz")
    with watching_opens() as opened:
        r = run_cli("ingest", "--imu", imu, "--rtk", rtk, "--out", tmp_path / "out.mcap")
    assert r.exit_code == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {imu}: cannot tell the IMU id")
    assert str(rtk) not in opened and str(imu) not in opened


def test_verbose_and_quiet_together_are_a_usage_error(sample_mcaps: tuple[Path, Path]) -> None:
    r = run_cli("-v", "inspect", sample_mcaps[0], "-q")
    assert r.exit_code == 2, r.stderr
    assert "give at most one of them" in r.stderr and "-v/--verbose, -q/--quiet" in r.stderr


def _manifest(d: Path, extra: str) -> Path:
    imu, rtk = SAMPLE / "raw_imu_g_4.csv.gz", SAMPLE / "rtk_g.nmea.gz"
    (d / "m.yaml").write_text(
        f"recordings:\n  - name: g\n    imu: {{4: {imu}}}\n    rtk: {rtk}\n{extra}"
    )
    return d / "m.yaml"


def test_a_manifest_date_that_is_no_day_names_its_line_column_and_value(tmp_path: Path) -> None:
    m = _manifest(tmp_path, "    date: 2024-13-01\n")
    r = run_cli("ingest-sync", m, "--out-dir", tmp_path / "out")
    assert r.exit_code == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: {m}:5:11: recordings[0].date: found '2024-13-01', expected a real date "
        "YYYY-MM-DD (month must be in 1..12)"
    ]
    assert not (tmp_path / "out").exists()


def test_a_pipeline_date_that_is_no_day_names_its_line_column_and_value(tmp_path: Path) -> None:
    (tmp_path / "pipelines").mkdir()
    text = (REPO / "pipelines" / "sample.yaml").read_text().replace("data/sample/", f"{SAMPLE}/")
    text = text.replace("    split: test\n", "    split: test\n    date: 2024-02-30\n", 1)
    pipe = tmp_path / "pipelines" / "p.yaml"
    pipe.write_text(text)
    line = text.splitlines().index("    date: 2024-02-30") + 1
    r = run_cli("windows", pipe, "--build", tmp_path / "build")
    assert r.exit_code == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: {pipe}:{line}:11: recordings[0].date: found '2024-02-30', expected a real "
        "date YYYY-MM-DD"
    ]


def test_ray_start_up_notices_stay_off_stderr_unless_verbose(tmp_path: Path) -> None:
    """``ingest-sync --engine ray`` of one sample recording, without -v: every stderr
    line is the verb's own summary (before: Ray's "Token authentication is enabled for
    this Ray cluster ..." came first)."""
    pytest.importorskip("ray")
    m = _manifest(tmp_path, "")
    cli = [sys.executable, "-m", "morpinet_data.cli.app", "ingest-sync", str(m), "--engine", "ray"]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    r = subprocess.run(
        [*cli, "--out-dir", str(tmp_path / "a")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines and all(ln.startswith("g imu 4: offset ") for ln in lines), r.stderr
    assert (tmp_path / "a" / "synced" / "g.mcap").is_file()
