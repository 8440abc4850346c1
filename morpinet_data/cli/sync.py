"""The ``sync`` verb: raw MCAP to synced MCAP, from the signals alone."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from morpinet_data.cli.boundary import guard
from morpinet_data.cli.common import Reporter, note, print_line, warn

__all__ = ["sync"]


def sync(
    raw: Annotated[Path, typer.Argument(help="A raw MCAP written by `ingest`.")],
    out_path: Annotated[Path, typer.Option("--out", help="The synced MCAP to write (.mcap).")],
    report: Annotated[
        Path | None,
        typer.Option(
            "--report",
            help="Also write the sync report (clock models, spans, grid policy) as JSON here.",
        ),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Also write a PNG: yaw rate vs RTK course rate after alignment, the "
            "correlation curves and the spans.",
        ),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force", help="Write the output even when the sync confidence is below the threshold."
        ),
    ] = False,
    per_sensor: Annotated[
        bool,
        typer.Option(
            "--per-sensor", help="Align each IMU on its own, even when they share SampleTimeFine."
        ),
    ] = False,
    min_confidence: Annotated[
        float,
        typer.Option(
            "--min-confidence",
            min=0.0,
            max=1.0,
            help="Least correlation of course rate and the fitted yaw-rate model to accept.",
        ),
    ] = 0.6,
) -> None:
    """Synchronize raw DOT IMUs and RTK from their signals into the synced contract (UTC, body, NED)."""
    from morpinet_data import api
    from morpinet_data.sync.align import SyncConfig

    cfg = SyncConfig(force=force, per_sensor=per_sensor, min_confidence=min_confidence)
    with guard(), Reporter("sync") as progress:
        res = api.sync(raw, out_path, report, plot, cfg, progress=progress)
    for w in res.report.warnings:
        warn(w)
    for imu_id, c in res.report.clocks.items():
        note(
            f"imu {imu_id}: offset {c.offset_ns / 1e9:.6f} s, lead l {c.lever_m:.3f} m, correlation "
            f"{c.correlation:.3f}, confidence {c.confidence:.2f} ({c.method})"
        )
    print_line(res.out)
