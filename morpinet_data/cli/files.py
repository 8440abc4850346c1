"""Verbs on one MCAP file: ``inspect`` (channels, rates, gaps, metadata) and ``export-bag``
(a synced or results MCAP as a ROS 2 bag)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from morpinet_data.cli.boundary import guard
from morpinet_data.cli.common import note, out, print_line
from morpinet_data.errors import need_file

__all__ = ["export_bag", "inspect"]


def export_bag(
    source: Annotated[
        Path, typer.Argument(help="A synced MCAP (sync, import-published) or a results MCAP.")
    ],
    out_dir: Annotated[Path, typer.Option("--out", help="The rosbag2 folder to write.")],
    storage: Annotated[
        str, typer.Option("--storage", help="mcap (default) or sqlite3 (.db3).")
    ] = "mcap",
) -> None:
    """Write a synced or results MCAP as a ROS 2 bag of standard message types."""
    from morpinet_data import api
    from morpinet_data.export.bag import STORAGES

    if storage not in STORAGES:
        raise typer.BadParameter(
            f"{storage!r}: expected {' or '.join(STORAGES)}", param_hint="--storage"
        )
    with guard():
        res = api.export_bag(source, out_dir, storage)
    for topic, n in res.counts.items():
        note(f"{topic}: {n} {res.types[topic]}")
    print_line(res.out)


def inspect(
    file: Annotated[
        Path, typer.Argument(help="An MCAP file written by morpinet-data (or any MCAP).")
    ],
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON document instead of tables.")
    ] = False,
) -> None:
    """Channels, message counts, rates, time span, gaps and metadata of an MCAP file."""
    from morpinet_data.cli.inspect import inspect_mcap

    with guard():
        need_file(file, "MCAP file")
        info = inspect_mcap(file)
    if as_json:
        sys.stdout.write(json.dumps(info, indent=2) + "\n")
        return
    table = Table(
        title=f"{file} ({info['size_bytes'] / 1e6:.2f} MB, {info['message_count']} messages)"
    )
    for col in ("topic", "schema", "messages", "rate Hz", "span s", "gaps", "clock/frame"):
        table.add_column(col)
    for topic, c in info["channels"].items():
        rate = c.get("rate_hz")
        meta = c["metadata"]
        table.add_row(
            topic,
            c["schema"],
            str(c["messages"]),
            f"{rate:.2f}" if rate else "-",
            f"{c.get('duration_s', 0):.2f}",
            str(c.get("gap_count", 0)),
            meta.get("clock", meta.get("frame", "")),
        )
    out.print(table)
    for name, rec in info["metadata"].items():
        out.print(f"[bold]metadata {name}[/bold]")
        for k, v in rec.items():
            text = v if isinstance(v, str) else json.dumps(v)
            out.print(
                f"  {k}: {text[:300]}{'...' if len(text) > 300 else ''}",
                markup=False,
                highlight=False,
            )
