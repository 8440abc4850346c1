"""``sync``'s run once its paths are checked: the raw MCAP read, the clocks aligned, the
synced MCAP written, then the report JSON and the evidence plot where asked for."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from morpinet_data.mcap.raw import read_raw
from morpinet_data.records import SyncReport
from morpinet_data.sync.align import SyncConfig, synchronize, write_sync_result

__all__ = ["sync_recording"]


def sync_recording(
    raw: Path,
    out: Path,
    report: Path | None,
    plot: Path | None,
    config: SyncConfig | None,
    tick: Callable[[int, int, str], None],
) -> SyncReport:
    """Synchronize ``raw`` into ``out`` (and ``report``, ``plot``); the typed report.

    ``tick(done, total, text)`` after each of the four steps.
    """
    tick(0, 4, "reading")
    rec = read_raw(Path(raw))
    tick(1, 4, "aligning clocks")
    result = synchronize(rec, config)
    typed = SyncReport.from_dict(result.report, "sync report")
    tick(2, 4, f"writing {Path(out).name}")
    write_sync_result(Path(out), rec, result)
    tick(3, 4, "report")
    if report is not None:
        typed.write(Path(report))
    if plot is not None:
        from morpinet_data.sync.plots import plot_sync

        plot_sync(result, Path(plot))
    tick(4, 4, "done")
    return typed
