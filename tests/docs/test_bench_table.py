"""scripts/bench_table.py: the performance page's tables come from a real bench.json.

The bench document is made by bench/run.py's own sync bench on the embedded sample
(the cheapest of ``make bench``), with the header fields ``main()`` writes.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[2]


def _load(name: str, path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_tables_of_a_real_sync_bench(tmp_path: Path, sample_dir: Path) -> None:
    sys.path.insert(0, str(REPO / "bench"))
    try:
        bench_run = _load("bench_run_for_docs", REPO / "bench" / "run.py")
    finally:
        sys.path.remove(str(REPO / "bench"))
    before = bench_run.cpu_ticks()
    figures = bench_run.bench_sync(sample_dir, tmp_path)
    doc = {
        "tool_version": "0.1.0",
        "machine": {"cpus": 2, "python": "3.11.7", "platform": "Linux"},
        "targets": {"sync_sample_s": "<= 2", "evaluate_all_s": "<= 1.5"},
        "host_steal_pct": {"sync": bench_run.steal_pct(before, bench_run.cpu_ticks())},
        **figures,
    }
    path = tmp_path / "bench.json"
    path.write_text(json.dumps(doc))
    table = _load("bench_table", REPO / "scripts" / "bench_table.py")
    text = table.render(table.load(path))
    seconds = figures["sync_sample_s"]
    verdict = "yes" if seconds <= 2 else "no"
    assert f"| `sync_sample_s` | {seconds:.4g} | <= 2 | {verdict} |" in text
    assert "| `evaluate_all_s` | not run | <= 1.5 | — |" in text  # no data bench in this run
    assert "on 2 CPUs, Python 3.11.7" in text
    out = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "bench_table.py"), str(path)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert out == text


def test_no_bench_run_and_the_docs_hook(tmp_path: Path, monkeypatch) -> None:
    table = _load("bench_table", REPO / "scripts" / "bench_table.py")
    assert table.render(table.load(tmp_path / "missing.json")).startswith("No bench run yet")
    monkeypatch.setenv("MORPINET_BENCH_JSON", str(tmp_path / "missing.json"))
    page = (REPO / "docs" / "performance.md").read_text(encoding="utf-8")
    assert table.MARKER in page
    built = table.on_page_markdown(page)
    assert table.MARKER not in built and "No bench run yet" in built
    assert table.met({"p50_us": 100.0, "p99_us": 250.0}, "p99 < 200000") == "yes"
    assert table.met({"median": 0.55, "range": [0.4, 0.6]}, "<= 0.5") == "no"
