"""RTKLIB ``.pos`` solution files (rnx2rtkp / RTKPOST output).

Header lines start with ``%``; the last one names the columns. Supported time
forms: calendar (``2024/05/01 10:00:00.000``) or GPS week and time of week
(``2310 123456.000``), in GPST or UTC (the first column title says which). GPST is
converted to UTC with the explicit leap-second table of :mod:`morpinet_data.core.timebase`.
Position must be geodetic in degrees (``latitude(deg) longitude(deg) height(m)``,
WGS84 ellipsoidal); ECEF or d/m/s output is refused with a clear message.
Q codes: 1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import polars as pl

from morpinet_data.core.timebase import (
    GPS_EPOCH_UTC_NS,
    NS_PER_S,
    gpst_ns_to_utc_ns,
)
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.rtk.checks import HEIGHT_RANGE_M, drop_repeated_epochs
from morpinet_data.ingest.rtk.fixes import FIXES_SCHEMA, FixQuality, RtkFixes, RtkIngestReport

__all__ = ["POS_QUALITY", "read_pos"]

POS_QUALITY: dict[int, FixQuality] = {
    1: FixQuality.FIXED,
    2: FixQuality.FLOAT,
    3: FixQuality.DGPS,  # SBAS
    4: FixQuality.DGPS,
    5: FixQuality.SINGLE,
    6: FixQuality.SINGLE,  # PPP: no RTK base
}
_WEEK_NS = 7 * 86400 * NS_PER_S

# The time scale of a file's first column.
PosTimeSystem = Literal["GPST", "UTC"]


def read_pos(path: Path, raw: bytes) -> RtkFixes:
    """Parse an RTKLIB ``.pos`` file's bytes (see the module docstring).

    Raises:
        InputFormatError: no column header, unsupported coordinates, or a
            malformed line (``FILE:LINE``).
    """
    path = Path(path)
    lines = raw.decode("ascii", errors="replace").replace("\r", "").split("\n")
    header_idx, titles, system = _column_header(path, lines)
    body_start = header_idx + 1
    series = pl.Series("text", lines[body_start:], dtype=pl.Utf8)
    df = pl.DataFrame(
        {"line": np.arange(body_start + 1, body_start + 1 + len(series)), "text": series}
    )
    df = df.filter(pl.col("text").str.strip_chars().str.len_chars() > 0)
    df = df.filter(~pl.col("text").str.starts_with("%"))
    report = RtkIngestReport(lines_read=len([x for x in lines if x.strip()]))
    if df.height == 0:
        raise InputFormatError(path, None, "no solution lines after the header")
    tok = df.with_columns(
        pl.col("text").str.strip_chars().str.replace_all(r"\s+", " ").str.split(" ").alias("t")
    )
    cols, tok, calendar = _solution_columns(path, tok, titles, raw, report)
    _check_ranges(path, cols, calendar)
    codes = cols["quality_code"].to_numpy()
    unknown = ~np.isin(codes, list(POS_QUALITY))
    if unknown.any():
        i = int(np.flatnonzero(unknown)[0])
        raise InputFormatError(path, int(cols["line"][i]), f"Q={codes[i]} (expected 1-6)")
    t_ns = cols["t_ns"].to_numpy()
    if system == "GPST":
        # Calendar GPST and week/TOW both denote GPS time on a Unix-epoch axis.
        utc = gpst_ns_to_utc_ns(t_ns)
        leap = (t_ns - utc)[0] // NS_PER_S
        time_source = f"RTKLIB GPST column converted to UTC (GPST - UTC = {leap} s)"
    else:
        utc = t_ns
        time_source = "RTKLIB UTC column"
    qmap = {c: POS_QUALITY[c].value for c in np.unique(codes).tolist()}
    data = pl.DataFrame(
        {
            "utc_ns": utc,
            "latitude_deg": cols["latitude_deg"],
            "longitude_deg": cols["longitude_deg"],
            "height_m": cols["height_m"],
            "quality": cols["quality_code"].replace_strict(qmap, return_dtype=pl.Utf8),
            "quality_code": cols["quality_code"],
            "satellites": cols["satellites"],
            "hdop": np.full(cols.height, np.nan),
            "line": cols["line"],
            "text": cols["text"],
        },
        schema=FIXES_SCHEMA,
    )
    data = data.with_columns(_sigmas(tok, titles)).sort("utc_ns", maintain_order=True)
    data = drop_repeated_epochs(path, data, report, "solution")
    report.epochs = data.height
    return RtkFixes(
        path=path,
        format="rtklib_pos",
        time_source=time_source,
        height_ref="ellipsoid",
        data=data,
        report=report,
    )


def _column_header(path: Path, lines: list[str]) -> tuple[int, list[str], PosTimeSystem]:
    """The 0-based index of the column header (the last ``%`` line naming the columns),
    its titles and the time system; raise for a missing header or unsupported columns."""
    header_idx = -1
    for i, line in enumerate(lines):
        if not line.startswith("%"):
            if line.strip():
                break
            continue
        if "(" in line and any(k in line for k in ("latitude", "x-ecef", "GPST", "UTC")):
            header_idx = i
    if header_idx < 0:
        raise InputFormatError(path, None, "no RTKLIB column header ('%  GPST  latitude(deg) ...')")
    titles = lines[header_idx].lstrip("%").split()
    if "latitude(deg)" not in titles:
        what = "ECEF x/y/z" if any(t.startswith("x-ecef") for t in titles) else "d/m/s or other"
        raise InputFormatError(
            path,
            header_idx + 1,
            f"position is {what}; expected latitude(deg) longitude(deg) height(m) (set RTKLIB "
            "solution format to lat/lon/height in degrees)",
        )
    system = titles[0]
    if system == "GPST":
        return header_idx, titles, "GPST"
    if system == "UTC":
        return header_idx, titles, "UTC"
    raise InputFormatError(path, header_idx + 1, f"time column {system!r}; expected GPST or UTC")


def _solution_columns(
    path: Path, tok: pl.DataFrame, titles: list[str], raw: bytes, report: RtkIngestReport
) -> tuple[pl.DataFrame, pl.DataFrame, bool]:
    """The solution lines' fields (``t_ns`` on the file's time scale, position, Q,
    satellites), the tokens they came from, and whether the time form is calendar;
    raise ``FILE:LINE`` at a short line or an unreadable field."""
    # The first data line tells the time form: "yyyy/mm/dd hh:mm:ss.sss" or "week tow".
    first = tok["t"][0].to_list()
    calendar = "/" in first[0]
    lat_col = titles.index("latitude(deg)") + 1  # the time title spans two tokens
    need = lat_col + 5  # lat lon h Q ns
    tok = _drop_cut_final_line(tok, need, raw, report)
    short = tok.filter(pl.col("t").list.len() < need)
    if short.height:
        raise InputFormatError(
            path, int(short["line"][0]), f"expected at least {need} columns ({' '.join(titles)})"
        )
    t = pl.col("t")
    cols = tok.select(
        "line",
        "text",
        t.list.get(0).alias("a"),
        t.list.get(1).alias("b"),
        t.list.get(lat_col).cast(pl.Float64, strict=False).alias("latitude_deg"),
        t.list.get(lat_col + 1).cast(pl.Float64, strict=False).alias("longitude_deg"),
        t.list.get(lat_col + 2).cast(pl.Float64, strict=False).alias("height_m"),
        t.list.get(lat_col + 3).cast(pl.Int64, strict=False).alias("quality_code"),
        t.list.get(lat_col + 4).cast(pl.Int64, strict=False).alias("satellites"),
    )
    cols = cols.with_columns(_time_ns(calendar).alias("t_ns"))
    bad = cols.filter(pl.any_horizontal(pl.all().is_null()))
    if bad.height:
        row = bad.row(0, named=True)
        names = {"t_ns": "date/time", "a": "date or week", "b": "time of day or of week"}
        missing = [names.get(k, k) for k, v in row.items() if v is None]
        raise InputFormatError(
            path,
            int(row["line"]),
            f"unreadable field(s) {', '.join(missing)} in {row['text'].strip()!r}",
        )
    return cols, tok, calendar


def _time_ns(calendar: bool) -> pl.Expr:
    """ns on the file's time scale from the two time tokens ``a`` and ``b``: calendar
    date and time, or GPS week and time of week."""
    if calendar:
        # Years outside 1980..2200 are no GNSS date (and beyond 2262 overflow ns, which
        # makes some polars versions panic): null here, reported by the range checks.
        year = pl.col("a").str.slice(0, 4).cast(pl.Int32, strict=False)
        date = pl.when(year.is_between(1980, 2200)).then(pl.col("a")).otherwise(None)
        stamp = pl.concat_str([date, pl.col("b")], separator=" ").str.strptime(
            pl.Datetime("ns"), "%Y/%m/%d %H:%M:%S%.f", strict=False
        )
        return stamp.dt.epoch("ns")
    return (
        pl.col("a").cast(pl.Int64, strict=False) * _WEEK_NS
        + (pl.col("b").cast(pl.Float64, strict=False) * 1e6).round().cast(pl.Int64) * 1000
        + GPS_EPOCH_UTC_NS
    )


def _drop_cut_final_line(
    tok: pl.DataFrame, need: int, raw: bytes, report: RtkIngestReport
) -> pl.DataFrame:
    """A file cut off inside its last solution line (no newline after it, fewer than
    ``need`` columns): that line is dropped with a warning, as the DOT CSV reader drops
    a cut-off final row; a short line anywhere else stays an error."""
    if raw.endswith(b"\n") or tok.height < 2 or tok["t"][-1].len() >= need:
        return tok
    report.skipped_lines += 1
    report.warnings.append(f"line {int(tok['line'][-1])}: truncated final line dropped")
    return tok.head(tok.height - 1)


SIGMA_COLUMNS = {"sigma_north_m": "sdn(m)", "sigma_east_m": "sde(m)", "sigma_up_m": "sdu(m)"}


def _sigmas(tok: pl.DataFrame, titles: list[str]) -> list[pl.Series]:
    """1-sigma north, east, up (m) from the sdn/sde/sdu columns; NaN where absent or unreadable."""
    out = []
    for name, title in SIGMA_COLUMNS.items():
        if title in titles:
            col = titles.index(title) + 1  # the time title spans two tokens
            s = tok.select(tok["t"].list.get(col, null_on_oob=True).cast(pl.Float64, strict=False))
            out.append(s.to_series().fill_null(float("nan")).alias(name))
        else:
            out.append(pl.Series(name, np.full(tok.height, np.nan)))
    return out


def _check_ranges(path: Path, cols: pl.DataFrame, calendar: bool) -> None:
    """Latitude, longitude, height and (week, time of week) within their ranges."""
    checks = [
        ("latitude", "latitude_deg", cols["latitude_deg"].abs() <= 90.0, "within -90..90 deg"),
        (
            "longitude",
            "longitude_deg",
            cols["longitude_deg"].abs() <= 180.0,
            "within -180..180 deg",
        ),
        (
            "height",
            "height_m",
            cols["height_m"].is_between(*HEIGHT_RANGE_M),
            f"within {HEIGHT_RANGE_M[0]:.0f}..{HEIGHT_RANGE_M[1]:.0f} m",
        ),
        ("satellites", "satellites", cols["satellites"].is_between(0, 255), "0..255"),
    ]
    if not calendar:
        tow = pl.col("b").cast(pl.Float64, strict=False)
        week = pl.col("a").cast(pl.Int64, strict=False)
        ok = cols.select(((tow >= 0) & (tow < 604800) & (week >= 0) & (week < 10000)).alias("ok"))
        checks.append(
            ("GPS week / time of week", "b", ok["ok"], "week 0..9999, 0 <= TOW < 604800 s")
        )
    worst: tuple[int, str] | None = None
    for what, col, ok_s, expected in checks:
        bad = np.flatnonzero(~ok_s.fill_null(False).to_numpy())
        if bad.size and (worst is None or int(cols["line"][int(bad[0])]) < worst[0]):
            i = int(bad[0])
            worst = (int(cols["line"][i]), f"{what} {cols[col][i]}, expected {expected}")
    if worst is not None:
        raise InputFormatError(path, worst[0], worst[1])
