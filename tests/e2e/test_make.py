"""The Makefile DAG on the embedded sample: builds, is idempotent, rebuilds only dependents."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest


def _make(repo: Path, *args: str, build: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MAKE")}
    return subprocess.run(
        ["make", "-C", str(repo), f"BUILD={build}", *args],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )


@pytest.fixture(scope="module")
def built(tmp_path_factory, repo_root) -> Path:
    build = tmp_path_factory.mktemp("build")
    r = _make(repo_root, "-j2", "dataset", build=build)
    assert r.returncode == 0, r.stdout + r.stderr
    return build


def test_make_dataset_builds_the_sample_from_raw(built):
    card = json.loads((built / "datasets" / "sample" / "dataset.json").read_text())
    assert card["splits"]["test"]["recordings"] == ["g"]
    assert card["splits"]["test"]["windows_after"] > 150
    assert (built / "mcap" / "raw" / "g.mcap").exists()
    assert (built / "reports" / "sync" / "g.png").exists()


def test_second_make_does_nothing(built, repo_root):
    r = _make(repo_root, "dataset", build=built)
    assert r.returncode == 0
    assert "Nothing to be done" in r.stdout, r.stdout


def test_touching_an_input_rebuilds_only_what_depends_on_it(built, repo_root):
    rtk = _make(repo_root, "-n", "-W", "data/sample/rtk_g.nmea.gz", "dataset", build=built).stdout
    assert (
        "morpinet-data ingest" in rtk
        and "morpinet-data sync" in rtk
        and "morpinet-data windows" in rtk
    )
    # A new dataset definition re-windows, without ingesting or syncing again...
    stamp = str(built / "pipelines" / "sample.dataset.sha256")
    definition = _make(repo_root, "-n", "-W", stamp, "dataset", build=built).stdout
    assert "morpinet-data windows" in definition
    assert "morpinet-data ingest" not in definition and "morpinet-data sync" not in definition
    # ...while touching the pipeline file without changing its dataset sections re-plans only.
    same = _make(repo_root, "-n", "-W", "pipelines/sample.yaml", "dataset", build=built).stdout
    assert "-m morpinet_data.dataset.plan" in same and "morpinet-data windows" not in same


def test_two_clean_builds_are_byte_identical(built, repo_root, tmp_path):
    files = [
        *sorted(built.rglob("*.mcap")),
        *sorted(built.rglob("*.parquet")),
        built / "datasets" / "sample" / "dataset.json",
    ]
    first = {p.relative_to(built): p.read_bytes() for p in files}
    assert len(first) >= 4
    import shutil

    shutil.rmtree(built)
    r = _make(repo_root, "dataset", build=built)
    assert r.returncode == 0, r.stderr
    for rel, data in first.items():
        assert (built / rel).read_bytes() == data, rel


def test_make_evaluate_on_the_embedded_sample(built, repo_root):
    """The main job: raw sample -> sync -> windows -> every method with the shipped model."""
    r = _make(repo_root, "evaluate", build=built)
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((built / "reports" / "sample" / "metrics.json").read_text())
    assert set(metrics["recordings"]) == {"g_4", "g_5"}
    ov = metrics["overall"]
    assert {"MoRPINet", "MoRPI-A", "MoRPI-G", "INS-2D", "INS-3D", "dnet"} <= set(ov)
    assert metrics["model"]["source"].endswith("models/paper/weights.pt")
    assert metrics["recordings"]["g_4"]["ins_bias"].startswith("static period")
    assert (built / "reports" / "sample" / "g.png").exists()
    assert "| MoRPINet |" in (built / "reports" / "sample" / "report.md").read_text()


# --- a pipeline of published recordings: import and windows in one process ---------------
_MINI = """\
# Three small published trajectories (d, e and the gain crop morpi_train/n of the public
# dataset), one per kind of split, for the DAG of published recordings.
schema_version: 1
name: pubmini
description: make dataset of published recordings (tests/e2e/test_make.py)
recordings:
  - {name: d, source: published, split: train}
  - {name: e, source: published, split: test}
  - {name: morpi_train/n, source: published, split: morpi_gain}
"""


def _outputs(build: Path) -> dict[Path, bytes]:
    files = [
        *build.glob("mcap/synced/published/*"),
        *build.glob("datasets/pubmini/**/*"),
    ]
    return {p.relative_to(build): p.read_bytes() for p in sorted(files) if p.is_file()}


@pytest.fixture(scope="module")
def published_build(tmp_path_factory, repo_root, data_root) -> tuple[Path, Path, str]:
    pipe = tmp_path_factory.mktemp("pipe") / "pubmini.yaml"
    pipe.write_text(_MINI)
    build = tmp_path_factory.mktemp("pubbuild")
    r = _make(repo_root, "-j2", "dataset", *_pubmini(pipe, data_root), build=build)
    assert r.returncode == 0, r.stdout + r.stderr
    return pipe, build, r.stdout


def _pubmini(pipe: Path, data_root: Path) -> tuple[str, ...]:
    # DATA as the tests name it: the MCAPs' provenance records the arrays' paths.
    return ("PIPELINE=pubmini", f"PIPELINE_FILE={pipe}", f"DATA={data_root}")


def test_make_dataset_of_published_recordings_is_one_process(published_build):
    """The windows rule imports what is due itself: no separate import-published process."""
    _, build, log = published_build
    assert "morpinet-data windows" in log and "--import-published" in log, log
    assert "morpinet-data import-published" not in log, log
    names = {p.name for p in (build / "mcap" / "synced" / "published").iterdir()}
    assert names == {f"{s}.{x}" for s in ("d", "e", "morpi_train_n") for x in ("mcap", "arrays")}
    card = json.loads((build / "datasets" / "pubmini" / "dataset.json").read_text())
    assert [r["name"] for r in card["recordings"]] == ["d", "e", "morpi_train/n"]


def test_one_process_build_equals_the_two_stage_build(published_build, data_root, tmp_path):
    """import-published, then windows from the files: the same bytes, file for file."""
    pipe, build, _ = published_build
    from morpinet_data import api

    two = tmp_path / "two"
    published = two / "mcap" / "synced" / "published"
    api.import_published(data_root, ["d", "e", "morpi_train/n"], out_dir=published, jobs=2)
    api.windows(pipe, data_root, two, two / "datasets" / "pubmini", jobs=2)
    ours, theirs = _outputs(build), _outputs(two)
    assert sorted(ours) == sorted(theirs) and len(ours) >= 9
    for rel, data in ours.items():
        assert theirs[rel] == data, rel


def test_a_missing_published_mcap_is_imported_again_alone(published_build, repo_root, data_root):
    pipe, build, _ = published_build
    args = ("dataset", *_pubmini(pipe, data_root))
    assert "Nothing to be done" in _make(repo_root, *args, build=build).stdout
    before = _outputs(build)
    folder = build / "mcap" / "synced" / "published"
    kept = {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if not p.name.startswith("e.")}
    (folder / "e.mcap").unlink()
    r = _make(repo_root, *args, build=build)
    assert r.returncode == 0 and "--import-published" in r.stdout, r.stdout + r.stderr
    assert {p: folder.joinpath(p).stat().st_mtime_ns for p in kept} == kept  # only e again
    assert _outputs(build) == before
    assert "Nothing to be done" in _make(repo_root, *args, build=build).stdout
