"""Reading a GREIS log: framing, epochs, one fix per epoch (see the package docstring)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import polars as pl
import pymap3d

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.rtk.checks import drop_repeated_epochs
from morpinet_data.ingest.rtk.fixes import FIXES_SCHEMA, RtkFixes
from morpinet_data.ingest.rtk.greis.epochs import decode, epochs, first_per_epoch
from morpinet_data.ingest.rtk.greis.framing import Framing, frame_messages
from morpinet_data.ingest.rtk.greis.messages import (
    DP,
    ET,
    GREIS_QUALITY,
    HEADER,
    MF,
    PG,
    PV,
    QUALITY_NAMES,
    RT,
    SEP_PER_SIGMA,
    SG,
    SI,
    Decoded,
    Records,
)
from morpinet_data.ingest.rtk.greis.report import GreisIngestReport
from morpinet_data.ingest.rtk.greis.timing import (
    epoch_times,
    note_discontinuities,
    note_headers,
)

__all__ = ["looks_like_greis", "read_greis"]

_FIX_SCHEMA = {
    **FIXES_SCHEMA,
    "offset": pl.Int64(),
    "sigma_east_m": pl.Float64(),
    "sigma_north_m": pl.Float64(),
    "sigma_up_m": pl.Float64(),
}


def looks_like_greis(raw: bytes) -> bool:
    """True when the start of ``raw`` is a GREIS stream: >= 3 confirmed messages that
    cover at least half of the first 16 KiB's non-separator bytes."""
    head = np.frombuffer(raw[:16384], dtype=np.uint8)
    if head.size < 2 * (HEADER + 1):
        return False
    fr = frame_messages(head, None)
    if fr.start.size < 3:
        return False
    covered = int((fr.length + HEADER).sum())
    body = int(((head != 10) & (head != 13)).sum())
    return covered >= 0.5 * body


def read_greis(path: Path, raw: bytes) -> RtkFixes:
    """Parse a GREIS log's bytes (already gunzipped) into epochs (see the package docstring).

    Raises:
        InputFormatError: no GREIS message, no time, no epoch with a position, or two
            different fixes for one epoch (the message names the byte offset).
    """
    path = Path(path)
    if not raw:
        raise InputFormatError(path, None, "empty file (0 bytes): no GREIS message")
    d = np.frombuffer(raw, dtype=np.uint8)
    report = GreisIngestReport(bytes_read=d.size)
    fr = frame_messages(d, report)
    report.lines_read = int(fr.start.size)
    if fr.start.size == 0:
        raise InputFormatError(
            path, None, "byte 0: no GREIS message (expected 'ID' + 3 hex length digits + body)"
        )
    epoch, n_epochs = epochs(fr, path, report)
    data, time_source = _fixes(d, fr, epoch, n_epochs, report, path)
    note_headers(d, fr, report)
    report.skipped_lines = report.skipped_bytes
    report.epochs = data.height
    return RtkFixes(
        path=path,
        format="greis",
        time_source=time_source,
        height_ref="ellipsoid",
        data=data,
        report=report,
    )


def _big_endian(d: npt.NDArray[np.uint8], fr: Framing) -> bool:
    """``[MF]`` byte-order character: ``'1'`` big-endian, else little-endian (default)."""
    mf = np.flatnonzero((fr.code == MF) & (fr.length >= 9))
    if mf.size == 0:
        return False
    return bool(d[fr.start[mf[0]] + HEADER + 6] == ord("1"))


@dataclass(frozen=True)
class _Rows:
    """The epochs with a position, one entry per fix (arrays of equal length).

    Attributes:
        epoch: epoch number.
        sol: GREIS solution type.
        msg: index of the position message.
        lat, lon, h: WGS84 degrees, degrees, metres above the ellipsoid.
        k_pv: index into the ``[PV]`` records (-1: none).
        use_pv: the position is ``[PV]``'s (else ``[PG]``'s).
    """

    epoch: npt.NDArray[np.int64]
    sol: npt.NDArray[np.int64]
    msg: npt.NDArray[np.int64]
    lat: npt.NDArray[np.float64]
    lon: npt.NDArray[np.float64]
    h: npt.NDArray[np.float64]
    k_pv: npt.NDArray[np.int64]
    use_pv: npt.NDArray[np.bool_]

    def take(self, keep: npt.NDArray[np.bool_] | npt.NDArray[np.int64]) -> _Rows:
        """The rows selected by a mask or an index array, in that order."""
        return _Rows(**{k: v[keep] for k, v in self.__dict__.items()})


def _fixes(
    d: npt.NDArray[np.uint8],
    fr: Framing,
    epoch: npt.NDArray[np.int64],
    n_epochs: int,
    report: GreisIngestReport,
    path: Path,
) -> tuple[pl.DataFrame, str]:
    """The fixes of the log in time order (one per epoch) and how they were dated."""
    recs = decode(d, fr, _big_endian(d, fr))
    first = {c: first_per_epoch(epoch, idx, n_epochs) for c, (idx, _) in recs.items()}
    _check_epoch_ends(recs, first, report)
    rows = _position_rows(fr, recs, first, report, path)
    t_ns, time_source = epoch_times(d, fr, recs, first, rows.epoch, rows.msg, report, path)
    dated = t_ns >= 0
    rows, t_ns = rows.take(dated), t_ns[dated]
    unknown_sol = sorted(set(np.unique(rows.sol).tolist()) - set(GREIS_QUALITY))
    if unknown_sol:
        report.warnings.append(f"solution type(s) {unknown_sol} unknown: quality 'none'")
    note_discontinuities(t_ns, fr.start[rows.msg], report)
    # Time order (stable: stream order within a time), then one fix per epoch.
    order = np.argsort(t_ns, kind="stable")
    data = _fix_table(fr, recs, first, epoch, n_epochs, rows.take(order), t_ns[order])
    kept = drop_repeated_epochs(path, data, report, "GREIS fix", position="offset")
    report.duplicate_epochs = data.height - kept.height
    return kept, time_source


def _position_rows(
    fr: Framing,
    recs: Decoded,
    first: dict[int, npt.NDArray[np.int64]],
    report: GreisIngestReport,
    path: Path,
) -> _Rows:
    """Per epoch with a solution near the Earth's surface: its position, [PV] ECEF, else
    [PG] geodetic (no-fix and off-Earth epochs counted in ``report``)."""
    pv_i, pv = recs[PV]
    pg_i, pg = recs[PG]
    has_pv, has_pg = first[PV] >= 0, first[PG] >= 0
    if not (has_pv | has_pg).any():
        raise InputFormatError(
            path,
            None,
            f"byte 0: no [PV] or [PG] position message in {fr.start.size} GREIS messages",
        )
    rows = np.flatnonzero(has_pv | has_pg)
    use_pv = has_pv[rows]
    k_pv, k_pg = first[PV][rows], first[PG][rows]
    sol = np.where(use_pv, pv["sol"][np.maximum(k_pv, 0)] if pv.size else 0, 0).astype(np.int64)
    if pg.size:
        sol = np.where(use_pv, sol, pg["sol"][np.maximum(k_pg, 0)])
    msg = np.where(use_pv, pv_i[np.maximum(k_pv, 0)] if pv.size else 0, 0)
    if pg.size:
        msg = np.where(use_pv, msg, pg_i[np.maximum(k_pg, 0)])
    lat, lon, h, radius = _positions(pv, pg, k_pv, k_pg, use_pv)
    finite = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
    nofix = (sol == 0) | ~finite
    bad_range = ~nofix & ((radius < 6.2e6) | (radius > 6.6e6))
    report.no_fix_epochs = int(nofix.sum())
    report.out_of_range = int(bad_range.sum())
    keep = ~nofix & ~bad_range
    if not keep.any():
        off = int(fr.start[msg[0]])
        raise InputFormatError(
            path,
            None,
            f"byte {off}: no position in the log: {rows.size} epochs with [PV]/[PG], "
            f"{int(nofix.sum())} without a solution (type 0 or NaN), {int(bad_range.sum())} "
            "off the Earth's surface; expected at least one solution",
        )
    return _Rows(rows, sol, msg, lat, lon, h, k_pv, use_pv).take(keep)


def _fix_table(
    fr: Framing,
    recs: Decoded,
    first: dict[int, npt.NDArray[np.int64]],
    epoch: npt.NDArray[np.int64],
    n_epochs: int,
    rows: _Rows,
    t_ns: npt.NDArray[np.int64],
) -> pl.DataFrame:
    """The fixes' frame: the common columns, the byte offset and the sigmas."""
    sig_e, sig_n, sig_u = _sigmas(recs, first, rows.epoch, rows.k_pv, rows.use_pv)
    hdop = np.full(rows.epoch.size, np.nan)
    k_dp = first[DP][rows.epoch]
    if recs[DP][1].size:
        hdop = np.where(k_dp >= 0, recs[DP][1]["hdop"][np.maximum(k_dp, 0)], np.nan)
    sol, msg = rows.sol, rows.msg
    return pl.DataFrame(
        {
            "utc_ns": t_ns,
            "latitude_deg": rows.lat,
            "longitude_deg": rows.lon,
            "height_m": rows.h,
            "quality": QUALITY_NAMES[np.clip(sol, 0, 255)],
            "quality_code": sol,
            "satellites": _satellites(fr, epoch, rows.epoch, n_epochs),
            "hdop": np.asarray(hdop, np.float64),
            "line": msg + 1,
            "text": _texts(fr, msg, sol),
            "offset": fr.start[msg],
            "sigma_east_m": sig_e,
            "sigma_north_m": sig_n,
            "sigma_up_m": sig_u,
        },
        schema=_FIX_SCHEMA,
    )


def _check_epoch_ends(
    recs: Decoded,
    first: dict[int, npt.NDArray[np.int64]],
    report: GreisIngestReport,
) -> None:
    rt, et = first[RT], first[ET]
    both = (rt >= 0) & (et >= 0)
    if both.any() and recs[RT][1].size and recs[ET][1].size:
        a = recs[RT][1]["tod"][rt[both]]
        b = recs[ET][1]["tod"][et[both]]
        report.broken_epochs = int((a != b).sum())
        if report.broken_epochs:
            report.warnings.append(
                f"{report.broken_epochs} epochs end ([::]) at another time than they began ([~~])"
            )


def _positions(
    pv: Records,
    pg: Records,
    k_pv: npt.NDArray[np.int64],
    k_pg: npt.NDArray[np.int64],
    use_pv: npt.NDArray[np.bool_],
) -> tuple[npt.NDArray[np.float64], ...]:
    """WGS84 (lat deg, lon deg, h m) and ECEF radius (m) of each row."""
    m = k_pv.size
    lat, lon, h, radius = (np.full(m, np.nan) for _ in range(4))
    if pv.size and use_pv.any():
        sel = np.flatnonzero(use_pv)
        r = pv[k_pv[sel]]
        x, y, z = (r[c].astype(np.float64) for c in ("x", "y", "z"))
        with np.errstate(invalid="ignore"):
            la, lo, hh = pymap3d.ecef2geodetic(x, y, z, deg=True)
        lat[sel], lon[sel], h[sel] = la, lo, hh
        radius[sel] = np.sqrt(x * x + y * y + z * z)
    if pg.size and (~use_pv).any():
        sel = np.flatnonzero(~use_pv)
        r = pg[k_pg[sel]]
        la, lo, hh = (r[c].astype(np.float64) for c in ("lat", "lon", "alt"))
        with np.errstate(invalid="ignore"):
            degrees = bool(((np.abs(la) > np.pi / 2 + 1e-9) | (np.abs(lo) > np.pi + 1e-9)).any())
        if not degrees:  # the guide's unit; values beyond +-pi/2, +-pi can only be degrees
            la, lo = np.rad2deg(la), np.rad2deg(lo)
        lat[sel], lon[sel], h[sel] = la, lo, hh
        with np.errstate(invalid="ignore"):
            x, y, z = pymap3d.geodetic2ecef(la, lo, hh, deg=True)
        radius[sel] = np.sqrt(x * x + y * y + z * z)
    return lat, lon, h, radius


def _sigmas(
    recs: Decoded,
    first: dict[int, npt.NDArray[np.int64]],
    rows: npt.NDArray[np.int64],
    k_pv: npt.NDArray[np.int64],
    use_pv: npt.NDArray[np.bool_],
) -> tuple[npt.NDArray[np.float64], ...]:
    """1-sigma east, north, up (m): [SG] RMS, else [PV] SEP; NaN where neither is usable."""
    m = rows.size
    e, nn, u = (np.full(m, np.nan) for _ in range(3))
    pv = recs[PV][1]
    if pv.size and use_pv.any():
        s = pv["psigma"][np.maximum(k_pv, 0)].astype(np.float64) / SEP_PER_SIGMA
        s = np.where(use_pv, s, np.nan)
        e, nn, u = s.copy(), s.copy(), s.copy()
    sg = recs[SG][1]
    k = first[SG][rows]
    if sg.size and (k >= 0).any():
        hp = np.where(k >= 0, sg["hpos"][np.maximum(k, 0)].astype(np.float64), np.nan)
        vp = np.where(k >= 0, sg["vpos"][np.maximum(k, 0)].astype(np.float64), np.nan)
        good = np.isfinite(hp) & np.isfinite(vp) & (hp > 0) & (vp > 0)
        e = np.where(good, hp / np.sqrt(2.0), e)
        nn = np.where(good, hp / np.sqrt(2.0), nn)
        u = np.where(good, vp, u)
    bad = ~(np.isfinite(e) & (e > 0) & np.isfinite(u) & (u > 0))
    return (np.where(bad, np.nan, e), np.where(bad, np.nan, nn), np.where(bad, np.nan, u))


def _satellites(
    fr: Framing, epoch: npt.NDArray[np.int64], rows: npt.NDArray[np.int64], n_epochs: int
) -> npt.NDArray[np.int64]:
    """Satellites tracked per row ([SI] body length - 1), 0 without [SI]."""
    idx = np.flatnonzero(fr.code == SI)
    k = first_per_epoch(epoch, idx, n_epochs)[rows]
    count = np.where(k >= 0, fr.length[idx][np.maximum(k, 0)] - 1 if idx.size else 0, 0)
    return np.maximum(count, 0).astype(np.int64)


def _texts(fr: Framing, msg: npt.NDArray[np.int64], sol: npt.NDArray[np.int64]) -> pl.Series:
    """Where each fix came from: ``[PV] @offset len 46 solType 4`` (the message header)."""
    frame = pl.DataFrame(
        {"pv": fr.code[msg] == PV, "o": fr.start[msg], "n": fr.length[msg], "s": sol}
    )
    return frame.select(
        pl.format(
            "[{}] @{} len {} solType {}",
            pl.when("pv").then(pl.lit("PV")).otherwise(pl.lit("PG")),
            "o",
            "n",
            "s",
        ).alias("t")
    )["t"]
