"""The RTK log readers' common records (from :mod:`.fixes`, re-exported) and format detection.

A parsed log is an :class:`RtkFixes`: one row per epoch with UTC time (int64 ns),
WGS84 geodetic position (degrees, metres above the ellipsoid where the log gives
the geoid separation, else above mean sea level, as the log states), one
:class:`FixQuality` per epoch and the source line for traceability.
"""

from __future__ import annotations

from pathlib import Path

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.dot_csv import read_text_bytes
from morpinet_data.ingest.rtk.fixes import FIXES_SCHEMA, FixQuality, RtkFixes, RtkIngestReport

__all__ = [
    "FIXES_SCHEMA",
    "FixQuality",
    "RtkFixes",
    "RtkIngestReport",
    "read_rtk_log",
]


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
