"""Type-checked only (``make lint``: mypy with ``disallow_any_expr`` on this module): a user
of the public API, so any ``Any`` leaking from its names is an error here."""

from __future__ import annotations

from pathlib import Path

from morpinet_data import api
from morpinet_data.ingest import (
    DotExport,
    PublishedTrajectory,
    RtkFixes,
    list_trajectories,
    load_published,
    read_dot_csv,
    read_rtk_log,
)
from morpinet_data.paths import BuildLayout
from morpinet_data.records import JSON, Checkpoint, DatasetCard, Metrics, ModelCard, SyncReport


def use_the_api(sample: Path, build: Path) -> list[object]:
    lay = BuildLayout(build)
    raw: api.IngestResult = api.ingest(
        [sample / "raw_imu_g_4.csv.gz"], sample / "rtk_g.nmea.gz", lay.raw_mcap("g")
    )
    exports: list[DotExport] = raw.exports
    fixes: RtkFixes = raw.fixes
    synced: api.SyncOutcome = api.sync(raw.out, lay.synced_mcap("g", published=False))
    report: SyncReport = synced.report
    offset_ns: int = report.clocks["4"].offset_ns
    imported: api.ImportResult = api.import_published(sample, ["g"], out_dir=lay.published_dir)
    ds: api.WindowsResult = api.windows(Path("pipelines/sample.yaml"), build=build)
    card: DatasetCard = ds.card
    rows: int = card.splits["test"].rows_before
    stats: JSON = card.stats
    fragment: str = api.plan(Path("pipelines/sample.yaml"))
    trained: api.TrainOutcome = api.train(Path("pipelines/sample.yaml"), resume=True)
    mcard: ModelCard = trained.card
    epoch: int = trained.result.best_epoch
    val: float = trained.result.val_metrics["val_l1_m"]
    ev: api.EvaluateResult = api.evaluate(Path("pipelines/sample.yaml"), model_dir=trained.out)
    metrics: Metrics = ev.metrics
    prmse: float | None = metrics.prmse_m("MoRPINet")
    onnx: Path = api.export_onnx(model_dir=trained.out)
    ck: Checkpoint = Checkpoint.read(trained.out / "checkpoint.json")
    traj: PublishedTrajectory = load_published(sample, "g")
    names: list[str] = list_trajectories(sample)
    dot: DotExport = read_dot_csv(sample / "raw_imu_g_4.csv.gz")
    rtk: RtkFixes = read_rtk_log(sample / "rtk_g.nmea.gz")
    return [
        exports,
        fixes,
        offset_ns,
        imported,
        rows,
        stats,
        fragment,
        mcard,
        epoch,
        val,
        prmse,
        onnx,
        ck,
        traj,
        names,
        dot,
        rtk,
        SyncReport.from_json("{}"),
    ]
