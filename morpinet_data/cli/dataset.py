"""The dataset verbs: ``windows`` (a pipeline's Parquet dataset) and ``plan`` (its make rules)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from morpinet_data.cli.boundary import guard
from morpinet_data.cli.common import (
    BuildOpt,
    DataOpt,
    EngineOpt,
    PipelineArg,
    Reporter,
    jobs_option,
    note,
    print_line,
)

__all__ = ["plan", "windows"]


def windows(
    pipeline: PipelineArg,
    data: DataOpt = None,
    build: BuildOpt = Path("build"),
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Dataset folder to write (default: BUILD/datasets/<pipeline name>)."
        ),
    ] = None,
    jobs: Annotated[
        int,
        jobs_option(
            "Worker threads, a recording each (decoding, zstd and Parquet run without the GIL)."
        ),
    ] = 1,
    engine: EngineOpt = "local",
    import_published: Annotated[
        bool,
        typer.Option(
            "--import-published",
            help="First import each published recording whose synced MCAP is missing or "
            "older than its arrays (as import-published --out-dir does, MCAP and hand-off "
            "included), in the same worker, and window it from what was just written: one "
            "process for both stages (make dataset uses it).",
        ),
    ] = False,
) -> None:
    """Window every recording of a pipeline into Parquet (windows/<rec>.parquet), dataset.json
    and README.md (a dataset card that Hugging Face datasets reads)."""
    from morpinet_data import api

    with guard(), Reporter("windows") as progress:
        res = api.windows(
            pipeline,
            data,
            build,
            out_dir,
            jobs,
            progress=progress,
            engine=engine,
            import_published=import_published,
        )
    for split, sp in res.card.splits.items():
        note(
            f"{split}: {sp.windows_after} of {sp.windows_before} windows kept "
            f"({', '.join(sp.recordings)})"
        )
    for m in res.card.missing:
        note(f"missing: {m['name']} ({m['reason']})")
    print_line(res.card_path)


def plan(
    pipeline: PipelineArg,
    data: DataOpt = None,
    stamps: Annotated[
        Path | None,
        typer.Option(
            "--stamps",
            help="Also write <name>.dataset.sha256 and <name>.training.sha256 here "
            "(rewritten only when they change: the Makefile's prerequisites).",
        ),
    ] = None,
) -> None:
    """Print the Makefile rules that build a pipeline's dataset (the Makefile includes them)."""
    from morpinet_data import api

    with guard():
        text = api.plan(pipeline, data, stamps)
    sys.stdout.write(text)
