"""NMEA 0183 RTK logs: GGA (position, quality, satellites) dated by RMC or ZDA.

Any talker (GP, GN, GL, GA, GB, ...) is accepted. Every sentence's checksum is
verified; a sentence with a bad or missing checksum is counted and skipped.
Time is UTC: GGA time of day (hundredths at 10 Hz) on the date of the RMC or
ZDA sentence nearest before it (or the same epoch's), with midnight roll-over.
A log with GGA but no date sentence needs the date from the caller.

Parsing is column-wise (polars string ops and a numpy XOR reduction for the
checksums), not a loop over lines. :func:`morpinet_data.synth.nmea.write_nmea` is the
matching writer (GGA + RMC per epoch).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.core.timebase import NS_PER_S
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.rtk.checks import HEIGHT_RANGE_M, drop_repeated_epochs
from morpinet_data.ingest.rtk.fixes import FIXES_SCHEMA, FixQuality, RtkFixes, RtkIngestReport

__all__ = ["GGA_QUALITY", "HEIGHT_RANGE_M", "drop_repeated_epochs", "nmea_checksums", "read_nmea"]

# GGA fix-quality field -> common enum.
GGA_QUALITY: dict[int, FixQuality] = {
    0: FixQuality.NONE,
    1: FixQuality.SINGLE,
    2: FixQuality.DGPS,
    3: FixQuality.SINGLE,  # PPS
    4: FixQuality.FIXED,
    5: FixQuality.FLOAT,
    6: FixQuality.NONE,  # estimated (dead reckoning)
    7: FixQuality.NONE,  # manual input
    8: FixQuality.NONE,  # simulation
    9: FixQuality.DGPS,  # SBAS/WAAS
}
_KINDS_USED = ("GGA", "RMC", "ZDA", "GST")  # position, dates, position sigmas
_SENTENCE_RE = (
    r"\$(?P<body>(?P<talker>[A-Z]{2})(?P<kind>[A-Z]{3}),[^*$]*)\*(?P<cs>[0-9A-Fa-f]{2})\s*$"
)


def nmea_checksums(bodies: pl.Series | Sequence[str] | Sequence[bytes]) -> npt.NDArray[np.uint8]:
    """XOR of the bytes of each sentence body (between ``$`` and ``*``), vectorized.

    Lengths and the joined bytes come from polars string kernels; the XOR is one
    ``reduceat`` over the concatenation, so no Python loop runs per sentence.
    """
    series = bodies if isinstance(bodies, pl.Series) else pl.Series(list(bodies))
    if series.dtype == pl.Binary:
        series = series.cast(pl.Utf8)
    if series.len() == 0:
        return np.zeros(0, dtype=np.uint8)
    lengths = series.str.len_bytes().to_numpy().astype(np.int64)
    arr = np.frombuffer(series.str.join("").item().encode(), dtype=np.uint8)
    starts = np.cumsum(lengths) - lengths
    out = np.bitwise_xor.reduceat(arr, starts) if arr.size else np.zeros(len(bodies), np.uint8)
    out = np.where(lengths > 0, out, 0).astype(np.uint8)
    return out


def _tod_s(col: pl.Expr) -> pl.Expr:
    """hhmmss.ss -> seconds of day (float), null when malformed."""
    s = col.str.strip_chars()
    return (
        s.str.slice(0, 2).cast(pl.Float64, strict=False) * 3600
        + s.str.slice(2, 2).cast(pl.Float64, strict=False) * 60
        + s.str.slice(4).cast(pl.Float64, strict=False)
    )


def _coord(value: pl.Expr, hemi: pl.Expr, deg_digits: int, neg: str) -> pl.Expr:
    v = value.str.strip_chars()
    deg = v.str.slice(0, deg_digits).cast(pl.Float64, strict=False)
    minutes = v.str.slice(deg_digits).cast(pl.Float64, strict=False)
    sign = pl.when(hemi.str.strip_chars() == neg).then(-1.0).otherwise(1.0)
    return sign * (deg + minutes / 60.0)


def read_nmea(path: Path, raw: bytes, date: str | None = None) -> RtkFixes:
    """Parse NMEA bytes into epochs (see the module docstring).

    Args:
        path: the file name, for messages.
        raw: the file's bytes (already gunzipped).
        date: ``YYYY-MM-DD`` for logs without RMC/ZDA.

    Raises:
        InputFormatError: no valid GGA, malformed GGA fields, or no date available.
    """
    path = Path(path)
    if date is not None:
        _check_date(path, date)
    fields, report = _checked_sentences(path, raw)
    gga = _gga_fixes(path, fields["GGA"], report)
    dated = _date_sentences(fields, path)
    if dated is None:
        if date is None:
            raise InputFormatError(
                path,
                None,
                "GGA alone has no date and the log has no RMC or ZDA sentence: pass --date YYYY-MM-DD",
            )
        day0 = dt.date.fromisoformat(date)
        midnight = int(dt.datetime(day0.year, day0.month, day0.day, tzinfo=dt.UTC).timestamp())
        tod = gga["tod_s"].to_numpy()
        rollover = np.concatenate([[0], np.cumsum(np.diff(tod) < -43200)])
        day_s = midnight + rollover * 86400
        time_source = f"GGA time of day on the given date {date} (UTC)"
    else:
        day_s = _days_for(gga, dated)
        time_source = "GGA time of day + RMC/ZDA date (UTC)"
    tod_us = np.rint(gga["tod_s"].to_numpy() * 1e6).astype(np.int64)
    utc = np.asarray(day_s, dtype=np.int64) * NS_PER_S + tod_us * 1000
    has_sep = bool(gga["sep_m"].is_not_null().all())
    data = _fix_table(path, gga, utc, has_sep)
    data = data.with_columns(_gst_sigmas(fields.get("GST"), tod_us)).sort(
        "utc_ns", maintain_order=True
    )
    data = drop_repeated_epochs(path, data, report, "GGA fix")
    report.epochs = data.height
    return RtkFixes(
        path=path,
        format="nmea",
        time_source=time_source,
        height_ref="ellipsoid" if has_sep else "msl",
        data=data,
        report=report,
    )


def _checked_sentences(path: Path, raw: bytes) -> tuple[dict[str, pl.DataFrame], RtkIngestReport]:
    """The sentences of the kinds used whose checksum holds, by kind, with their fields
    split (``f``), and the line accounting; raise when no valid GGA is left."""
    text = raw.decode("ascii", errors="replace")
    lines = pl.Series("text", text.split("\n")).str.strip_chars_end("\r")
    report = RtkIngestReport(lines_read=int((lines.str.len_chars() > 0).sum()))
    df = pl.DataFrame({"line": np.arange(1, len(lines) + 1), "text": lines})
    parts = df.with_columns(pl.col("text").str.extract_groups(_SENTENCE_RE).alias("m")).unnest("m")
    found = parts["body"].is_not_null()
    sentences = parts.filter(found)
    report.skipped_lines = report.lines_read - sentences.height
    # A line that looks like a sentence but lacks "*hh" counts as a bad checksum (a
    # line that matched has its "*hh", so only the others are looked at).
    nochk = (
        df.filter(~found)
        .filter(
            pl.col("text").str.contains(r"\$[A-Z]{5},")
            & ~pl.col("text").str.contains(r"\*[0-9A-Fa-f]{2}\s*$")
        )
        .height
    )
    computed = nmea_checksums(sentences["body"])
    stated = sentences["cs"].str.to_integer(base=16).to_numpy().astype(np.int64)
    ok = computed.astype(np.int64) == stated
    report.bad_checksum = int((~ok).sum()) + nochk
    report.skipped_lines -= nochk
    checked = sentences  # every sentence, for the error of a log without a valid GGA
    sentences = checked.filter(pl.Series(ok)).select("line", "text", "kind", "body")
    # The fields of the sentences read, kind by kind: only the kinds used, and only
    # those the log has, are split (each query costs ~0.5 ms, even on no rows).
    fields = {
        str(kind): frame.with_columns(pl.col("body").str.split(",").alias("f"))
        for (kind,), frame in sentences.partition_by("kind", as_dict=True).items()
        if kind in _KINDS_USED
    }
    if "GGA" not in fields:
        raise InputFormatError(path, None, _no_gga_reason(checked.filter(pl.Series(~ok))))
    return fields, report


def _gga_fixes(path: Path, gga: pl.DataFrame, report: RtkIngestReport) -> pl.DataFrame:
    """The GGA epochs with a position: their fields parsed and checked (time, quality,
    ranges); epochs without a position counted in ``report``."""
    f = pl.col("f")
    time_field = f.list.get(1)
    gga = gga.filter(f.list.len() >= 10).select(
        "line",
        "text",
        _tod_s(time_field).alias("tod_s"),
        f.list.get(2).alias("_lat"),
        f.list.get(3).alias("_ns"),
        f.list.get(4).alias("_lon"),
        f.list.get(5).alias("_ew"),
        _coord(f.list.get(2), f.list.get(3), 2, "S").alias("latitude_deg"),
        _coord(f.list.get(4), f.list.get(5), 3, "W").alias("longitude_deg"),
        f.list.get(6).cast(pl.Int64, strict=False).alias("quality_code"),
        f.list.get(7).cast(pl.Int64, strict=False).alias("satellites"),
        f.list.get(8).cast(pl.Float64, strict=False).alias("hdop"),
        f.list.get(9).cast(pl.Float64, strict=False).alias("alt_msl_m"),
        f.list.get(11, null_on_oob=True).cast(pl.Float64, strict=False).alias("sep_m"),
        _tod_valid(time_field).alias("_time_ok"),
    )
    if gga.height == 0:
        raise InputFormatError(path, None, "GGA sentences have too few fields (expected >= 14)")
    # What the checks below need, in one query with the fields' values.
    gga = gga.with_columns(
        (pl.col("tod_s").is_null() | pl.col("quality_code").is_null() | ~pl.col("_time_ok")).alias(
            "_bad_time"
        ),
        (
            pl.col("latitude_deg").is_null()
            | pl.col("longitude_deg").is_null()
            | pl.col("alt_msl_m").is_null()
        ).alias("_nofix"),
        *_range_flags(),
    )
    # Epochs without a position (quality 0, empty fields) are "none" fixes: keep
    # the epoch so outages are visible, but only if time and quality parse.
    bad_time = np.flatnonzero(gga["_bad_time"].to_numpy())
    if bad_time.size:
        raise InputFormatError(
            path,
            int(gga["line"][int(bad_time[0])]),
            "GGA with unreadable time or fix quality (expected hhmmss.ss and 0-9)",
        )
    nofix = gga["_nofix"]
    report.no_fix_epochs = int(nofix.sum())
    if report.no_fix_epochs:
        gga = gga.filter(~nofix)
    if gga.height == 0:
        raise InputFormatError(path, None, "no GGA sentence with a position in the log")
    _check_ranges(path, gga)
    return gga


def _fix_table(
    path: Path, gga: pl.DataFrame, utc: npt.NDArray[np.int64], has_sep: bool
) -> pl.DataFrame:
    """The fixes' frame (:data:`FIXES_SCHEMA`) of the checked GGA epochs at UTC ``utc``;
    heights above the ellipsoid when every GGA gives the geoid separation."""
    sep = gga["sep_m"]
    height = gga["alt_msl_m"] + (sep if has_sep else 0.0)
    codes = gga["quality_code"].to_numpy()
    unknown = ~np.isin(codes, list(GGA_QUALITY))
    if unknown.any():
        i = int(np.flatnonzero(unknown)[0])
        raise InputFormatError(
            path, int(gga["line"][i]), f"GGA fix quality {codes[i]} (expected 0-9)"
        )
    quality = [GGA_QUALITY[int(c)].value for c in np.unique(codes)]
    qmap = dict(zip(np.unique(codes).tolist(), quality, strict=True))
    return pl.DataFrame(
        {
            "utc_ns": utc,
            "latitude_deg": gga["latitude_deg"],
            "longitude_deg": gga["longitude_deg"],
            "height_m": height,
            "quality": gga["quality_code"].replace_strict(qmap, return_dtype=pl.Utf8),
            "quality_code": gga["quality_code"],
            "satellites": gga["satellites"].fill_null(0),
            "hdop": gga["hdop"].fill_null(float("nan")),
            "line": gga["line"],
            "text": gga["text"],
        },
        schema=FIXES_SCHEMA,
    )


def _no_gga_reason(failed: pl.DataFrame) -> str:
    """The error of a log without a valid GGA: how many GGA sentences of ``failed``
    (the sentences whose checksum failed) there are and where the first one is, when
    that is why (a log edited by hand, a talker id changed without its checksum)."""
    msg = "no valid GGA sentence (position) in the log"
    bad = failed.filter(pl.col("kind") == "GGA")["line"]
    if bad.len() == 0:
        return msg
    return f"{msg}: {bad.len()} GGA sentence(s) fail their *hh checksum, the first on line {bad[0]}"


def _gst_sigmas(gst: pl.DataFrame | None, gga_tod_us: npt.NDArray[np.int64]) -> list[pl.Series]:
    """1-sigma north, east, up (m) of each GGA epoch from the GST sentence of the same time.

    GST fields 6, 7, 8: standard deviation of latitude, longitude and altitude error (m).
    NaN where the log has no GST for that epoch (or its fields are empty).
    """
    names = ("sigma_north_m", "sigma_east_m", "sigma_up_m")
    n = gga_tod_us.size
    if gst is None:
        return [pl.Series(k, np.full(n, np.nan)) for k in names]
    f = pl.col("f")
    tab = (
        gst.select(
            (_tod_s(f.list.get(1, null_on_oob=True)) * 1e6).round().cast(pl.Int64).alias("tod_us"),
            *(
                f.list.get(i, null_on_oob=True).cast(pl.Float64, strict=False).alias(k)
                for i, k in zip((6, 7, 8), names, strict=True)
            ),
        )
        .drop_nulls("tod_us")
        .unique("tod_us", keep="first", maintain_order=True)
    )
    joined = pl.DataFrame({"tod_us": gga_tod_us}).join(tab, on="tod_us", how="left")
    return [joined[k].fill_null(float("nan")).alias(k) for k in names]


def _check_date(path: Path, date: str) -> None:
    """``--date`` must be a real calendar date written ``YYYY-MM-DD``."""
    try:
        ok = len(date) == 10 and dt.date.fromisoformat(date).isoformat() == date
    except ValueError:
        ok = False
    if not ok:
        raise InputFormatError(
            path, None, f"--date {date!r} is not a real date, expected YYYY-MM-DD (e.g. 2024-05-01)"
        )


def _tod_valid(col: pl.Expr) -> pl.Expr:
    """hhmmss[.ss] with hh < 24, mm < 60, ss < 61 (a leap second)."""
    s = col.str.strip_chars()
    hh = s.str.slice(0, 2).cast(pl.Float64, strict=False)
    mm = s.str.slice(2, 2).cast(pl.Float64, strict=False)
    ss = s.str.slice(4).cast(pl.Float64, strict=False)
    return (
        s.str.contains(r"^\d{6}(\.\d*)?$").fill_null(False) & (hh < 24) & (mm < 60) & (ss < 61)
    ).fill_null(False)


def _range_checks() -> list[tuple[str, pl.Expr, str]]:
    """(what, true when good, expected) of a GGA fix: latitude/longitude fields
    (degrees, minutes < 60, hemisphere) and the height."""
    lat_min = pl.col("_lat").str.strip_chars().str.slice(2).cast(pl.Float64, strict=False)
    lon_min = pl.col("_lon").str.strip_chars().str.slice(3).cast(pl.Float64, strict=False)
    alt = pl.col("alt_msl_m")
    return [
        ("latitude", pl.col("latitude_deg").abs() <= 90.0, "within -90..90 degrees"),
        ("latitude minutes", (lat_min >= 0) & (lat_min < 60), "ddmm.mmmm with minutes < 60"),
        ("latitude hemisphere", pl.col("_ns").str.strip_chars().is_in(["N", "S"]), "N or S"),
        ("longitude", pl.col("longitude_deg").abs() <= 180.0, "within -180..180 degrees"),
        ("longitude minutes", (lon_min >= 0) & (lon_min < 60), "dddmm.mmmm with minutes < 60"),
        ("longitude hemisphere", pl.col("_ew").str.strip_chars().is_in(["E", "W"]), "E or W"),
        (
            "altitude",
            alt.is_between(*HEIGHT_RANGE_M) & alt.is_finite(),
            f"within {HEIGHT_RANGE_M[0]:.0f}..{HEIGHT_RANGE_M[1]:.0f} m",
        ),
    ]


# Built once: the same expressions for every log.
_RANGE_CHECKS = _range_checks()


def _range_flags() -> list[pl.Expr]:
    """:data:`_RANGE_CHECKS`' results as columns ``_ok<k>`` (null as a failure), for
    :func:`_check_ranges`: computed in the query that parses the GGA fields."""
    return [ok.fill_null(False).alias(f"_ok{k}") for k, (_, ok, _) in enumerate(_RANGE_CHECKS)]


def _check_ranges(path: Path, gga: pl.DataFrame) -> None:
    """The first GGA fix (by line) failing one of :data:`_RANGE_CHECKS`, as an error;
    ``gga`` carries their :func:`_range_flags`."""
    oks = np.column_stack([gga[f"_ok{k}"].to_numpy() for k in range(len(_RANGE_CHECKS))])
    if oks.all():
        return
    first: tuple[int, str] | None = None
    for k, (what, _, expected) in enumerate(_RANGE_CHECKS):
        bad = np.flatnonzero(~oks[:, k])
        if bad.size and (first is None or int(gga["line"][int(bad[0])]) < first[0]):
            i = int(bad[0])
            field = {"latitude": "_lat", "longitude": "_lon", "altitude": "alt_msl_m"}
            col = next((c for k, c in field.items() if what.startswith(k)), "_lat")
            col = {"latitude hemisphere": "_ns", "longitude hemisphere": "_ew"}.get(what, col)
            value = gga[col][i]
            if what in ("latitude", "longitude"):
                value = f"{gga[f'{what}_deg'][i]:.6f} deg"
            first = (int(gga["line"][i]), f"GGA {what} {value!s}, expected {expected}")
    if first is not None:
        raise InputFormatError(path, first[0], first[1])


def _rmc_dates(rmc: pl.DataFrame) -> pl.DataFrame:
    """(line, kind, tod_s, raw, date) of the RMC sentences with a date field."""
    f = pl.col("f")
    day = f.list.get(9)
    return rmc.filter(f.list.len() >= 10).select(
        "line",
        pl.col("kind"),
        _tod_s(f.list.get(1)).alias("tod_s"),
        day.str.strip_chars().alias("raw"),
        pl.concat_str([day.str.slice(4, 2), day.str.slice(2, 2), day.str.slice(0, 2)])
        .str.strptime(pl.Date, "%y%m%d", strict=False)
        .alias("date"),
    )


def _zda_dates(zda: pl.DataFrame) -> pl.DataFrame:
    """(line, kind, tod_s, raw, date) of the ZDA sentences with day, month and year."""
    f = pl.col("f")
    return zda.filter(f.list.len() >= 5).select(
        "line",
        pl.col("kind"),
        _tod_s(f.list.get(1)).alias("tod_s"),
        pl.concat_str(
            [f.list.get(2).str.strip_chars(), f.list.get(3).str.strip_chars(), f.list.get(4)],
            separator="",
        )
        .str.strip_chars()
        .alias("raw"),
        pl.concat_str([f.list.get(4), f.list.get(3), f.list.get(2)], separator="-")
        .str.strptime(pl.Date, "%Y-%m-%d", strict=False)
        .alias("date"),
    )


def _date_sentences(fields: dict[str, pl.DataFrame], path: Path) -> pl.DataFrame | None:
    """(line, tod_s, midnight_s) of every RMC and ZDA sentence with a date, in line
    order; None when there is none. ``fields``: the log's sentences by kind, split.

    Raises:
        InputFormatError: a date field that is given but is no real date.
    """
    found = [
        dates(fields[kind])
        for kind, dates in (("RMC", _rmc_dates), ("ZDA", _zda_dates))
        if kind in fields
    ]
    if not found:
        return None
    # Each kind's frame is in line order already.
    both = found[0] if len(found) == 1 else pl.concat(found).sort("line")
    bad = np.flatnonzero((both["date"].is_null() & (both["raw"].str.len_chars() > 0)).to_numpy())
    if bad.size:
        row = both.row(int(bad[0]), named=True)
        form = "ddmmyy" if row["kind"] == "RMC" else "dd,mm,yyyy"
        raise InputFormatError(
            path,
            int(row["line"]),
            f"{row['kind']} date {row['raw']!r}, expected a real date {form}",
        )
    dated = both.select(
        "line", "tod_s", pl.col("date").cast(pl.Datetime("ms")).dt.epoch("s").alias("midnight_s")
    ).drop_nulls()
    return dated if dated.height else None


def _days_for(gga: pl.DataFrame, dated: pl.DataFrame) -> npt.NDArray[np.int64]:
    """Unix seconds of the UTC midnight of each GGA epoch.

    Uses the date sentence nearest in the log (before or after, so GGA-then-RMC
    ordering works), corrected by one day when the times of day straddle midnight.
    """
    joined = gga.select("line", "tod_s").join_asof(
        dated.rename({"tod_s": "d_tod"}), on="line", strategy="nearest"
    )
    midnight = joined["midnight_s"].to_numpy().astype(np.int64)
    dtod = joined["d_tod"].to_numpy() - joined["tod_s"].to_numpy()
    shift: npt.NDArray[np.int64] = np.where(dtod > 43200, 86400, 0) - np.where(
        dtod < -43200, 86400, 0
    )
    return midnight + shift
