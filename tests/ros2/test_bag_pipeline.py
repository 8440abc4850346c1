"""A pipeline naming a bag recording: validated, planned as an ``ingest --bag`` rule on the
bag's files, and built (the rule's command, sync, windows) into the CSV path's windows."""

from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from bagtools import PIPELINE, ROOT, Chain
from typer.testing import CliRunner

from morpinet_data import api
from morpinet_data.cli.app import app
from morpinet_data.dataset.pipeline import load_pipeline
from morpinet_data.dataset.plan import plan_text
from morpinet_data.errors import PipelineError


def _pipeline(folder: Path, recording: str) -> Path:
    """pipelines/sample.yaml with its recording replaced by ``recording`` (YAML text)."""
    text = PIPELINE.read_text()
    head, rest = text.split("recordings:\n", 1)
    tail = rest[rest.index("windows:") :]
    (folder / "pipelines").mkdir(parents=True, exist_ok=True)
    out = folder / "pipelines" / "bagged.yaml"
    out.write_text(
        head.replace("name: sample", "name: bagged") + "recordings:\n" + recording + tail
    )
    return out


def test_pipeline_with_a_bag_builds_the_csv_windows(
    tmp_path: Path, bag_factory, csv_chain: Chain
) -> None:  # type: ignore[no-untyped-def]
    bag = bag_factory(120.0, 10.0)
    pipe_file = _pipeline(
        tmp_path,
        f"  - name: g\n    source: bag\n    split: test\n    bag: {bag}\n"
        '    imu: {"4": /imu/4/data, "5": /imu/5/data}\n    gnss: /gnss/fix\n'
        '    mount: {"4": flu, "5": flu}\n',
    )
    pipe = load_pipeline(pipe_file)
    rec = pipe.recordings[0]
    assert rec.source == "bag" and rec.bag is not None and rec.bag.gnss == "/gnss/fix"
    plan = plan_text(pipe, None, None, ROOT)
    rule = next(ln for ln in plan.splitlines() if ln.startswith("$(BUILD)/mcap/raw/g.mcap:"))
    assert sorted(rule.split(":", 1)[1].split("|")[0].split()) == sorted(
        str(p) for p in [*bag.glob("*.mcap"), bag / "metadata.yaml"]
    )
    recipe = plan.splitlines()[plan.splitlines().index(rule) + 1]
    assert recipe.startswith("\t$(CLI) ingest --bag ")
    # The rule's command, run as make would (BUILD = tmp_path), then sync and windows.
    raw = tmp_path / "mcap" / "raw" / "g.mcap"
    args = [a.replace("$@", str(raw)) for a in shlex.split(recipe.strip())[1:]]
    assert args[:3] == ["ingest", "--bag", str(bag)] and "--mount" in args
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    api.sync(raw, tmp_path / "mcap" / "synced" / "g.mcap")
    w = api.windows(pipe_file, build=tmp_path)
    got = pq.read_table(w.out / "windows" / "g.parquet")
    want = pq.read_table(csv_chain.build / "datasets" / "sample" / "windows" / "g.parquet")
    assert got.num_rows == want.num_rows == 2 * csv_chain.windows  # one row per IMU
    for col in ("dist_m", "heading_rad", "flags"):
        assert np.array_equal(got.column(col).to_numpy(), want.column(col).to_numpy()), col


@pytest.mark.parametrize(
    ("recording", "problem"),
    [
        (
            "  - {name: g, source: bag, split: test, bag: nowhere}\n",
            "recording 'g': bag {root}/nowhere not found",
        ),
        (
            "  - {name: g, source: bag, split: test}\n",
            "recordings[0]: missing required key 'bag'",
        ),
        (
            "  - {name: g, source: bag, split: test, bag: b, rtk: x.nmea}\n",
            "recordings[0].rtk: for source raw only",
        ),
        (
            "  - {name: g, source: raw, split: test, imu: {'4': a.csv}, rtk: r.nmea, gnss: /fix}\n",
            "recordings[0]: gnss for source bag only (this one is raw)",
        ),
        (
            "  - {name: g, source: bag, split: test, bag: b, min_imu_rate: 0}\n",
            "recordings[0].min_imu_rate: found 0, expected a value > 0",
        ),
    ],
)
def test_bag_recording_problems(tmp_path: Path, recording: str, problem: str) -> None:
    pipe_file = _pipeline(tmp_path, recording)
    with pytest.raises(PipelineError) as exc:
        load_pipeline(pipe_file)
    assert problem.format(root=tmp_path) in str(exc.value)
