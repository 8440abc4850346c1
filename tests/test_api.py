"""The Python API on the embedded sample (data/sample: raw g, IMUs 4 and 5, rebuilt RTK log):
ingest -> sync -> windows -> evaluate -> export, into a layout under tmp_path, and every
JSON document written validates against its schema and parses back into its record."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from morpinet_data import api
from morpinet_data.core.schema_files import load_schema, schema_names
from morpinet_data.errors import MorpinetError
from morpinet_data.paths import BuildLayout
from morpinet_data.records import DatasetCard, Metrics, ModelCard, SyncReport, validate_document

RECORDS = {
    "record.sync_report": SyncReport,
    "record.dataset": DatasetCard,
    "record.model": ModelCard,
    "record.metrics": Metrics,
}


@pytest.fixture(scope="module")
def chain(tmp_path_factory, repo_root, sample_dir):
    build = tmp_path_factory.mktemp("api") / "build"
    lay = BuildLayout(build)
    raw = api.ingest(
        [sample_dir / "raw_imu_g_4.csv.gz", ("5", sample_dir / "raw_imu_g_5.csv.gz")],
        sample_dir / "rtk_g.nmea.gz",
        lay.raw_mcap("g"),
        recording="g",
    )
    steps: list[tuple[int, int, str]] = []
    synced = api.sync(
        raw.out,
        lay.synced_mcap("g", published=False),
        report=lay.sync_report("g"),
        plot=lay.sync_plot("g"),
        progress=lambda d, t, s: steps.append((d, t, s)),
    )
    # the pipeline names data/sample/... relative to the checkout
    pipe_file = build.parent / "sample.yaml"
    text = (repo_root / "pipelines" / "sample.yaml").read_text()
    pipe_file.write_text(text.replace("data/sample/", f"{sample_dir}/"))
    ds = api.windows(pipe_file, build=build)
    model = build.parent / "model"
    shutil.copytree(repo_root / "models" / "paper", model)
    ev = api.evaluate(pipe_file, model_dir=model, build=build)
    return lay, raw, synced, ds, ev, model, steps


def test_every_stage_writes_where_the_layout_says(chain):
    lay, raw, synced, ds, ev, _, steps = chain
    assert raw.out == lay.raw_mcap("g") and raw.out.exists()
    assert [e.imu_id for e in raw.exports] == ["4", "5"]
    assert synced.out.exists() and lay.sync_plot("g").exists()
    assert steps[0][:2] == (0, 4) and steps[-1][:2] == (4, 4)
    assert ds.out == lay.dataset_dir("sample") and ds.card_path == lay.dataset_card("sample")
    assert (ds.out / "README.md").exists()
    assert ev.out == lay.report_dir("sample") and lay.metrics("sample").exists()
    assert ev.report.exists() and [p.name for p in ev.plots] == ["g.png"]
    prmse = ev.metrics.prmse_m("MoRPINet")
    assert prmse is not None and 0 < prmse < 5  # m: README reports 1.54 on the sample
    assert ev.metrics.dataset is not None and ev.metrics.dataset["path"] == str(ds.card_path)


def test_every_json_document_validates_and_reads_back(chain, tmp_path):
    lay, _, synced, ds, ev, model, _ = chain
    written = {
        "record.sync_report": lay.sync_report("g"),
        "record.dataset": lay.dataset_card("sample"),
        "record.metrics": lay.metrics("sample"),
        "record.model": model / "model.json",  # the shipped model's card
    }
    for schema, path in written.items():
        doc = json.loads(path.read_text())
        assert validate_document(schema, doc) == [], (schema, path)
        rec = RECORDS[schema].read(path)
        assert rec.to_dict() == doc  # nothing lost or added on the way through
    assert SyncReport.read(lay.sync_report("g")) == synced.report
    assert DatasetCard.read(lay.dataset_card("sample")) == ds.card
    assert Metrics.read(lay.metrics("sample")) == ev.metrics
    # the sync report inside the synced MCAP is the same document
    assert set(synced.report.clocks) == {"4", "5"}
    assert synced.report.spans[0].kind in ("static", "motion")


def test_a_broken_document_is_a_domain_error(chain, tmp_path):
    lay = chain[0]
    doc = json.loads(lay.metrics("sample").read_text())
    del doc["overall"]["dnet"]
    bad = tmp_path / "metrics.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(MorpinetError, match=r"metrics.json: Metrics .*dnet"):
        Metrics.read(bad)
    bad.write_text("{not json")
    with pytest.raises(MorpinetError, match=r"metrics.json:1: not JSON"):
        Metrics.read(bad)


def test_every_shipped_schema_is_valid_and_every_record_has_one():
    import jsonschema

    names = schema_names()
    for n in names:
        jsonschema.Draft202012Validator.check_schema(load_schema(n))
    assert set(RECORDS) <= set(names) and "record.checkpoint" in names


def test_export_onnx_and_bad_inputs(chain, tmp_path):
    model = chain[5]
    pytest.importorskip("onnx")
    out = api.export_onnx(model_dir=model, out=tmp_path / "d.onnx")
    assert out.read_bytes()[:2] and out.stat().st_size > 100_000
    with pytest.raises(MorpinetError, match=r"output must end in \.onnx"):
        api.export_onnx(model_dir=model, out=tmp_path / "d.txt")
    with pytest.raises(MorpinetError, match="give exactly one of --model"):
        api.load_model()
    with pytest.raises(MorpinetError, match=r"nope\.yaml: pipeline file not found"):
        api.windows(Path("nope.yaml"))


def test_ingest_encodes_in_the_reader_threads_as_write_raw_mcap_does(sample_dir, tmp_path):
    """api.ingest encodes each input in the thread that parsed it; the file equals the
    one write_raw_mcap writes from the same parsed inputs (the sample's g IMUs + RTK)."""
    from morpinet_data.ingest.dot_csv import read_dot_csv
    from morpinet_data.ingest.rtk import read_rtk_log
    from morpinet_data.scale.raw_ingest import write_raw_mcap

    imus = [sample_dir / "raw_imu_g_4.csv.gz", sample_dir / "raw_imu_g_5.csv.gz"]
    rtk = sample_dir / "rtk_g.nmea.gz"
    res = api.ingest(imus, rtk, tmp_path / "a.mcap", recording="g")
    write_raw_mcap(tmp_path / "b.mcap", "g", [read_dot_csv(p) for p in imus], read_rtk_log(rtk))
    assert [e.imu_id for e in res.exports] == ["4", "5"]
    assert res.fixes.data.height > 0
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
