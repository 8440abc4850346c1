"""bench/ helpers: the Parquet lower bound writes the project's windows; growth inputs
continue counters; the host's steal share is read from /proc/stat.

Real data: the public dataset's published arrays (g, f, h, morpi_train/j) and the
raw export raw_imu_g_4.csv with the sample's RTK log; the Ray bench's fleet is generated
from the public dataset (morpinet_data.synth.fleet: time-shifted, rotated, IMUs mixed).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from morpinet_data.dataset.handoff import import_published_job
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.dataset.windows import build_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import lower_bound
import run as bench_run


def test_lower_bound_writes_the_projects_windows(tmp_path, data_root):
    recs = [
        {"name": "h", "source": "published", "split": "train"},
        {"name": "g", "source": "published", "split": "test"},
        {"name": "b", "source": "published", "split": "ins"},
        {"name": "morpi_train/j", "source": "published", "split": "morpi_gain"},
    ]
    p = tmp_path / "lb.yaml"
    p.write_text(yaml.safe_dump({"schema_version": 1, "name": "lb", "recordings": recs}))
    pipe = load_pipeline(p, data_root)
    build = tmp_path / "build"
    for r in recs:
        out = build / "mcap" / "synced" / "published" / f"{r['name'].replace('/', '_')}.mcap"
        import_published_job((str(data_root), r["name"], str(out)))
        out.with_name(f"{out.stem}.arrays").unlink()  # the project's rows via the MCAP
    build_dataset(pipe, build, tmp_path / "project")
    rows = lower_bound.build(pipe, data_root, tmp_path / "bound")
    total = 0
    for r in pipe.available():
        ours = pq.read_table(tmp_path / "project" / "windows" / f"{r.slug}.parquet")
        bound = pq.read_table(tmp_path / "bound" / "windows" / f"{r.slug}.parquet")
        assert bound.equals(ours), r.name
        total += ours.num_rows
    assert rows == total > 0


def test_ray_bench_runs_the_windows_stage_on_a_small_fleet(tmp_path, data_root):
    """bench/ray_bench.py end to end on two generated recordings (it calls the windows
    worker directly, so a change of the worker's arguments shows here, not in make bench)."""
    pytest.importorskip("ray")
    out = tmp_path / "ray.json"
    bench = Path(__file__).resolve().parents[1] / "bench" / "ray_bench.py"
    cmd = [sys.executable, str(bench), "--data", str(data_root), "--out", str(out), "--fleet", "2"]
    r = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(out.read_text())
    assert doc["fleet_recordings"] == 2
    for n in (1, 2):
        assert doc["local"][f"jobs_{n}"]["recordings_per_s"] > 0
        assert doc["ray"][f"workers_{n}"]["recordings_per_s"] > 0


def test_the_steal_share_of_a_stretch_of_work_is_a_percentage():
    before = bench_run.cpu_ticks()
    if before is None:
        pytest.skip("no /proc/stat with a steal column on this system")
    sum(i * i for i in range(2_000_000))  # ~0.1 s of CPU, so that ticks pass
    after = bench_run.cpu_ticks()
    assert after is not None and after[1] > before[1] and after[0] >= before[0]
    share = bench_run.steal_pct(before, after)
    assert share is not None and 0.0 <= share <= 100.0
    assert bench_run.steal_pct(None, after) is None
    assert bench_run.steal_pct(after, after) is None  # no time between the readings
