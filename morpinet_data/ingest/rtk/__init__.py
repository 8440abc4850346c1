"""Common types of the RTK log readers, and format detection.

A parsed log is an :class:`RtkFixes`: one row per epoch with UTC time (int64 ns),
WGS84 geodetic position (degrees, metres above the ellipsoid where the log gives
the geoid separation, else above mean sea level, as the log states), one
:class:`FixQuality` per epoch and the source line for traceability.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import polars as pl

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.dot_csv import read_text_bytes

__all__ = [
    "FIXES_SCHEMA",
    "FixQuality",
    "RtkFixes",
    "RtkIngestReport",
    "read_rtk_log",
]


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


def read_rtk_log(path: Path, date: str | None = None) -> RtkFixes:
    """Read an RTK log, detecting NMEA 0183, RTKLIB ``.pos`` or Javad GREIS from its content.

    Args:
        path: the log (plain or gzip).
        date: ``YYYY-MM-DD`` UTC date for NMEA logs with GGA but no RMC/ZDA.

    Raises:
        InputFormatError: neither format, or a malformed log.
    """
    from morpinet_data.ingest.rtk.greis import looks_like_greis, read_greis
    from morpinet_data.ingest.rtk.nmea import read_nmea
    from morpinet_data.ingest.rtk.pos import read_pos

    raw = read_text_bytes(Path(path))
    if not raw.strip():
        what = "0 bytes" if not raw else f"{len(raw)} bytes, blank lines only"
        gz = " once gunzipped" if Path(path).stat().st_size != len(raw) else ""
        raise InputFormatError(
            path,
            None,
            f"empty file ({what}{gz}): expected an RTK log (NMEA 0183, RTKLIB .pos or Javad GREIS)",
        )
    head = raw[:4096].lstrip()
    if head.startswith(b"%") or Path(path).name.endswith((".pos", ".pos.gz")):
        return read_pos(path, raw)
    if looks_like_greis(raw) or Path(path).name.lower().endswith((".jps", ".jps.gz")):
        return read_greis(path, raw)
    if b"$" in head and (b"GGA," in raw[:65536]):
        return read_nmea(path, raw, date=date)
    raise InputFormatError(
        path,
        None,
        "not an RTK log: expected NMEA 0183 ($..GGA sentences), RTKLIB .pos (% header) "
        "or Javad GREIS (.jps messages)",
    )
