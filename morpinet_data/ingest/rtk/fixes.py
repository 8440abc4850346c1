"""The records every RTK log reader returns: fix quality, the fixes frame and its accounting.

A leaf of :mod:`morpinet_data.ingest.rtk`: the readers (NMEA, RTKLIB ``.pos``, GREIS)
import these, and the package re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import polars as pl

__all__ = ["FIXES_SCHEMA", "FixQuality", "RtkFixes", "RtkIngestReport"]


class FixQuality(StrEnum):
    """Fix quality of one RTK epoch, common to every log format."""

    FIXED = "fixed"  # RTK fixed integer ambiguities: ground-truth grade (~cm)
    FLOAT = "float"  # RTK float: decimetres to metres
    DGPS = "dgps"  # code differential, SBAS
    SINGLE = "single"  # stand-alone (also PPP and PPS: no RTK base)
    NONE = "none"  # no fix, estimated, manual or simulated


FIXES_SCHEMA: dict[str, pl.DataType] = {
    "utc_ns": pl.Int64(),
    "latitude_deg": pl.Float64(),
    "longitude_deg": pl.Float64(),
    "height_m": pl.Float64(),
    "quality": pl.Utf8(),
    "quality_code": pl.Int64(),
    "satellites": pl.Int64(),
    "hdop": pl.Float64(),
    "line": pl.Int64(),
    "text": pl.Utf8(),
}


@dataclass
class RtkIngestReport:
    """Line accounting of one RTK log."""

    lines_read: int = 0
    epochs: int = 0
    bad_checksum: int = 0
    skipped_lines: int = 0
    no_fix_epochs: int = 0
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, object]:
        """Plain-JSON form for the ``ingest_report`` metadata record."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class RtkFixes:
    """Epochs of one RTK log.

    Attributes:
        path: source file.
        format: ``"nmea"``, ``"rtklib_pos"`` or ``"greis"``.
        time_source: how absolute time was obtained, e.g. ``"GGA time of day + RMC
            date, UTC"`` or ``"GPST column - 18 s leap seconds"``.
        height_ref: ``"ellipsoid"`` or ``"msl"``.
        data: frame with the columns of :data:`FIXES_SCHEMA`, sorted by ``utc_ns``.
        report: line accounting.
    """

    path: Path
    format: str
    time_source: str
    height_ref: str
    data: pl.DataFrame
    report: RtkIngestReport
