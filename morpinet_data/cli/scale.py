"""The fleet verb: ``ingest-sync`` (a manifest's recordings, one task each)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from morpinet_data.cli.boundary import guard
from morpinet_data.cli.common import EngineOpt, Reporter, jobs_option, note, print_line

__all__ = ["ingest_sync"]


def ingest_sync(
    manifest: Annotated[
        Path,
        typer.Argument(help="A YAML/JSON manifest of raw recordings (imu: {ID: file}, rtk: file)."),
    ],
    out_dir: Annotated[
        str,
        typer.Option(
            "--out-dir",
            help="Folder or pyarrow.fs URI (file://, s3://...) for raw/, synced/ and sync/.",
        ),
    ],
    jobs: Annotated[int, jobs_option("Worker processes.")] = 1,
    engine: EngineOpt = "local",
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Redo every recording, also those whose outputs a previous run made from "
            "the same inputs (by content) and version (done/<name>.json).",
        ),
    ] = False,
) -> None:
    """Ingest and sync every raw recording of a manifest, one task per recording."""
    from morpinet_data import api

    with guard(), Reporter("ingest-sync") as progress:
        done = api.ingest_sync(manifest, out_dir, jobs, engine, progress=progress, force=force)
    for r in done:
        if r.get("skipped"):
            note(f"{r['name']}: up to date (the same inputs and version), skipped")
        for imu_id, c in r["clocks"].items():
            note(
                f"{r['name']} imu {imu_id}: offset {c['offset_s']:.6f} s, correlation "
                f"{c['correlation']:.3f}, confidence {c['confidence']:.2f} ({c['method']})"
            )
    print_line(out_dir)
