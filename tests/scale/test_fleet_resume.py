"""Resumable fleet runs: a run started again does only what is left.

A recording is skipped when its stamp (``done/<name>.json``) holds the sha256 of its
inputs' content and the tool version that made the outputs there; not by the
outputs' existence or times. A changed input (same name, other bytes) is redone;
``--force`` redoes every recording. Before, every run redid every recording.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
from pathlib import Path

from scalefiles import SAMPLE, run_cli, tree


def _fleet(d: Path, rtk_b: str = "rtk_g.nmea.gz") -> tuple[Path, Path]:
    """A manifest of two recordings (IMU 4, and IMU 5) on the sample; inputs copied."""
    for n in ("raw_imu_g_4.csv.gz", "raw_imu_g_5.csv.gz", "rtk_g.nmea.gz"):
        shutil.copy(SAMPLE / n, d / n)
    m = d / "m.yaml"
    m.write_text(
        "recordings:\n"
        f"  - {{name: a, imu: {{4: {d / 'raw_imu_g_4.csv.gz'}}}, rtk: {d / 'rtk_g.nmea.gz'}}}\n"
        f"  - {{name: b, imu: {{5: {d / 'raw_imu_g_5.csv.gz'}}}, rtk: {d / rtk_b}}}\n"
    )
    return m, d / "out"


def _mtimes(out: Path) -> dict[str, int]:
    return {
        str(p.relative_to(out)): p.stat().st_mtime_ns for p in sorted(out.rglob("*")) if p.is_file()
    }


def test_a_fleet_run_started_again_skips_what_is_done(tmp_path: Path) -> None:
    m, out = _fleet(tmp_path)
    r = run_cli("ingest-sync", m, "--out-dir", out)
    assert r.exit_code == 0, r.stderr
    first, times = tree(out), _mtimes(out)
    stamp = json.loads((out / "done" / "a.json").read_text())
    assert set(stamp) == {"key", "summary"} and stamp["summary"]["name"] == "a"

    r = run_cli("ingest-sync", m, "--out-dir", out)  # nothing changed: both skipped
    assert r.exit_code == 0, r.stderr
    assert "a: up to date (the same inputs and version), skipped" in r.stderr
    assert "b: up to date (the same inputs and version), skipped" in r.stderr
    assert _mtimes(out) == times  # not one file rewritten

    # b's export gets other bytes under the same name (a row less), and a newer time
    # is given to a's export with the same bytes: b is redone, a is not.
    lines = gzip.decompress((tmp_path / "raw_imu_g_5.csv.gz").read_bytes()).splitlines(True)
    (tmp_path / "raw_imu_g_5.csv.gz").write_bytes(gzip.compress(b"".join(lines[:-1])))
    os.utime(tmp_path / "raw_imu_g_4.csv.gz")
    r = run_cli("ingest-sync", m, "--out-dir", out)
    assert r.exit_code == 0, r.stderr
    assert "a: up to date" in r.stderr and "b: up to date" not in r.stderr
    after = _mtimes(out)
    assert {k for k in after if after[k] != times[k]} == {
        "done/b.json",
        "raw/b.mcap",
        "sync/b.json",
        "synced/b.mcap",
    }
    assert tree(out)["raw/a.mcap"] == first["raw/a.mcap"]

    r = run_cli("ingest-sync", m, "--out-dir", out, "--force")  # everything again
    assert r.exit_code == 0, r.stderr
    assert "up to date" not in r.stderr
    forced = _mtimes(out)
    assert all(forced[k] != after[k] for k in after)


def test_a_fleet_run_that_failed_halfway_does_the_rest(tmp_path: Path) -> None:
    """Recording b fails (its RTK log is cut to nothing); after the log is back, a
    second run skips a (done by the first) and makes b."""
    (tmp_path / "b.nmea.gz").write_bytes(gzip.compress(b""))
    m, out = _fleet(tmp_path, "b.nmea.gz")
    r = run_cli("ingest-sync", m, "--out-dir", out)
    assert r.exit_code == 1 and "b.nmea.gz" in r.stderr, r.stderr
    assert sorted(tree(out)) == ["done/a.json", "raw/a.mcap", "sync/a.json", "synced/a.mcap"]
    times = _mtimes(out)
    shutil.copy(SAMPLE / "rtk_g.nmea.gz", tmp_path / "b.nmea.gz")
    r = run_cli("ingest-sync", m, "--out-dir", out)
    assert r.exit_code == 0, r.stderr
    assert "a: up to date" in r.stderr and "b: up to date" not in r.stderr
    after = _mtimes(out)
    assert {k: after[k] for k in times} == times
    assert sorted(after) == sorted(
        [*times, "done/b.json", "raw/b.mcap", "sync/b.json", "synced/b.mcap"]
    )
