"""``evaluate``'s report folder: its paths checked before any work, then every output
(``metrics.json``, ``report.md``, one PNG per evaluated recording, one results MCAP per
test recording) written as one set, so none is left when a later one fails."""

from __future__ import annotations

from pathlib import Path

from morpinet_data.core.atomic import staged_outputs
from morpinet_data.core.paths_guard import check_distinct
from morpinet_data.dataset.pipeline import Pipeline
from morpinet_data.dataset.windows import synced_mcap_path
from morpinet_data.evaluation.report import plot_tracks, write_report
from morpinet_data.evaluation.results_mcap import write_results_mcap
from morpinet_data.evaluation.tracks import RecordingTracks
from morpinet_data.paths import REPORT_MD, BuildLayout, slug
from morpinet_data.records import Metrics

__all__ = ["check_report_paths", "write_report_folder"]


def check_report_paths(
    pipe: Pipeline, build: Path, target: Path, weights: str, model_card: Path | None
) -> None:
    """No output of the report folder ``target`` is an input: the pipeline, the weights,
    the model card, the dataset card or a synced MCAP evaluated (``check_distinct``'s
    error otherwise)."""
    evaluated = [*pipe.by_split("test"), *pipe.by_split("ins")]
    reads: list[tuple[str, str | Path | None]] = [
        ("the pipeline", pipe.path),
        ("the weights", weights),
        ("the model card", model_card),
        ("the dataset card", BuildLayout(build).dataset_card(pipe.name)),
    ]
    check_distinct(
        reads + [(f"the synced MCAP of {r.name!r}", synced_mcap_path(r, build)) for r in evaluated],
        [(f"the report's {n}", target / n) for n in ("metrics.json", REPORT_MD)]
        + [(f"the plot of {r.name!r}", target / f"{slug(r.name)}.png") for r in evaluated]
        + [
            (f"the results MCAP of {r.name!r}", target / f"{r.slug}.mcap")
            for r in pipe.by_split("test")
        ],
    )


def write_report_folder(
    target: Path,
    pipe: Pipeline,
    build: Path,
    metrics: Metrics,
    tracks: dict[str, RecordingTracks],
) -> list[Path]:
    """Write the report folder ``target``; the trajectory PNGs, one per entry of ``tracks``."""
    plots = [target / f"{slug(name)}.png" for name in tracks]
    # Every output of the report folder as one set: none is left when a later one fails.
    with staged_outputs(target, last=(REPORT_MD, "metrics.json")) as staging:
        for name, png in zip(tracks, plots, strict=True):
            plot_tracks(name, tracks[name], staging / png.name)
        for rec in pipe.by_split("test"):
            if rec.name in tracks:
                write_results_mcap(
                    staging / f"{rec.slug}.mcap",
                    rec.name,
                    tracks[rec.name],
                    synced_mcap_path(rec, build),
                    pipe.name,
                )
        metrics.write(staging / "metrics.json")
        write_report(metrics, staging / REPORT_MD, [p.name for p in plots])
    return plots
