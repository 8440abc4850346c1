"""Time of GREIS fixes: GPS time from ``[GT]`` (or ``[~~]`` on a dated day) to UTC with
``[UO]`` leap seconds, and the discontinuities of a log (time jumps, restarts, replies)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import numpy.typing as npt

from morpinet_data.core.timebase import (
    GPS_EPOCH_UTC_NS,
    NS_PER_S,
    gpst_ns_to_utc_ns,
    utc_ns_to_gpst_ns,
)
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.rtk.greis.framing import Framing
from morpinet_data.ingest.rtk.greis.messages import (
    DAY_NS,
    GT,
    HEADER,
    JP,
    RD,
    RE,
    RT,
    UO,
    WEEK_NS,
    Decoded,
)
from morpinet_data.ingest.rtk.greis.report import GreisIngestReport

__all__ = ["epoch_times", "note_discontinuities", "note_headers"]


def epoch_times(
    d: npt.NDArray[np.uint8],
    fr: Framing,
    recs: Decoded,
    first: dict[int, npt.NDArray[np.int64]],
    rows: npt.NDArray[np.int64],
    pos_msg: npt.NDArray[np.int64],
    report: GreisIngestReport,
    path: Path,
) -> tuple[npt.NDArray[np.int64], str]:
    """UTC ns of every fix row, and a sentence saying how it was obtained.

    An epoch's ``[GT]`` dates its fix only when it comes before the position message
    (``pos_msg``, message index per row): one after it belongs to a later epoch whose
    start was lost, and the fix is then dated by its own ``[~~]``.
    """
    n_epochs = first[RT].size
    gps_ns = np.full(n_epochs, -1, dtype=np.int64)
    how = []
    gt_i, gt = recs[GT]
    k = first[GT]
    has_gt = (k >= 0) if gt.size else np.zeros(n_epochs, bool)
    if gt.size:
        before = np.ones(n_epochs, dtype=bool)
        before[rows] = gt_i[np.maximum(k[rows], 0)] < pos_msg
        has_gt &= before
    ref_week = _reference_week(recs, first)
    if has_gt.any():
        tow = gt["tow"][k[has_gt]].astype(np.int64)
        wn = gt["wn"][k[has_gt]].astype(np.int64)
        week = _resolve_week(wn, ref_week[has_gt])
        gps_ns[has_gt] = GPS_EPOCH_UTC_NS + week * WEEK_NS + tow * 1_000_000
        how.append("[GT] GPS week/time of week")
        if bool((wn < 1024).any()):
            how.append("(week modulo 1024 resolved with [RD] or today's date)")
    rt = recs[RT][1]
    need = ~has_gt
    if need.any() and rt.size:
        filled = _from_receiver_time(recs, first, gps_ns, need)
        if (filled >= 0).any():
            report.warnings.append(
                f"{int((filled >= 0).sum())} epochs without [GT] timed by receiver time [~~]"
            )
            how.append("[~~] receiver time where [GT] is missing")
        gps_ns = np.where(need, filled, gps_ns)
    t = gps_ns[rows]
    untimed = t < 0
    if untimed.all():
        off = int(fr.start[0])
        raise InputFormatError(
            path,
            None,
            f"byte {off}: no epoch can be dated: expected [GT] GPS time, or [~~] receiver "
            "time with [RD] receiver date",
        )
    if untimed.any():
        report.warnings.append(f"{int(untimed.sum())} fixes without a time: dropped")
    utc, leap_text = _to_utc(t, recs, report)
    utc = np.where(untimed, -1, utc)
    return utc, f"{' '.join(how)}, GPS time - UTC {leap_text}"


def _reference_week(
    recs: Decoded,
    first: dict[int, npt.NDArray[np.int64]],
) -> npt.NDArray[np.int64]:
    """Full GPS week per epoch near which a 10-bit week is resolved ([RD] date, else today)."""
    n_epochs = first[RT].size
    today = dt.datetime.now(dt.UTC)
    week_now = int((int(today.timestamp()) * NS_PER_S - GPS_EPOCH_UTC_NS) // WEEK_NS)
    out = np.full(n_epochs, week_now, dtype=np.int64)
    rd = recs[RD][1]
    if rd.size:
        k = _ffill(first[RD])
        ok = k >= 0
        y, mo, da = (rd[c][k[ok]].astype(np.int64) for c in ("year", "month", "day"))
        days = ((y - 1970).astype("datetime64[Y]").astype("datetime64[M]") + (mo - 1)).astype(
            "datetime64[D]"
        ) + (da - 1)
        ns = days.astype("datetime64[ns]").astype(np.int64)
        out[ok] = (ns - GPS_EPOCH_UTC_NS) // WEEK_NS
    return out


def _resolve_week(wn: npt.NDArray[np.int64], ref: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Full weeks: ``wn`` as is when >= 1024, else the 1024-week era nearest ``ref``."""
    era = np.rint((ref - wn) / 1024.0).astype(np.int64)
    return np.where(wn >= 1024, wn, wn + 1024 * era)


def _ffill(k: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Carry the last non-negative value forward (first ones backward)."""
    pos = np.where(k >= 0, np.arange(k.size), -1)
    last = np.maximum.accumulate(pos)
    valid = np.flatnonzero(k >= 0)
    if valid.size == 0:
        return k
    last = np.where(last < 0, valid[0], last)
    return k[last]


def _from_receiver_time(
    recs: Decoded,
    first: dict[int, npt.NDArray[np.int64]],
    gps_ns: npt.NDArray[np.int64],
    need: npt.NDArray[np.bool_],
) -> npt.NDArray[np.int64]:
    """GPS ns of epochs without [GT] from [~~] tod on the nearest dated epoch's day."""
    n_epochs = gps_ns.size
    rt = recs[RT][1]
    k = first[RT]
    tod = np.where(k >= 0, rt["tod"][np.maximum(k, 0)].astype(np.int64), -1) * 1_000_000
    out = np.full(n_epochs, -1, dtype=np.int64)
    # Receiver day start (GPS ns) from epochs that have both: gps - tod.
    anchor = (gps_ns >= 0) & (tod >= 0)
    if anchor.any():
        base = np.where(anchor, gps_ns - tod, -1)
        idx = np.where(anchor, np.arange(n_epochs), -1)
        last = np.maximum.accumulate(idx)
        last = np.where(last < 0, np.flatnonzero(anchor)[0], last)
        t = base[last] + tod
        prev_tod = tod[last]
        t = t + np.where(tod < prev_tod - DAY_NS // 2, DAY_NS, 0)
        t = t - np.where(tod > prev_tod + DAY_NS // 2, DAY_NS, 0)
        out = np.where(need & (tod >= 0), t, -1)
    rd = recs[RD][1]
    if rd.size:
        kr = first[RD]
        here = need & (out < 0) & (kr >= 0) & (tod >= 0)
        if here.any():
            r = rd[kr[here]]
            y, mo, da = (r[c].astype(np.int64) for c in ("year", "month", "day"))
            days = ((y - 1970).astype("datetime64[Y]").astype("datetime64[M]") + (mo - 1)).astype(
                "datetime64[D]"
            ) + (da - 1)
            t = days.astype("datetime64[ns]").astype(np.int64) + tod[here]
            base = r["base"].astype(np.int64)
            # Receiver time scale -> GPS: UTC scales get the table's leap seconds back.
            utc_like = np.isin(base, [1, 2, 3])
            t = t - np.where(base == 2, 3 * 3600 * NS_PER_S, 0)
            t = np.where(utc_like, utc_ns_to_gpst_ns(t), t)
            out[np.flatnonzero(here)] = t
    return out


def _to_utc(
    gps_ns: npt.NDArray[np.int64],
    recs: Decoded,
    report: GreisIngestReport,
) -> tuple[npt.NDArray[np.int64], str]:
    """UTC ns from GPS ns with [UO] leap seconds, else the project's leap table."""
    uo = recs[UO][1]
    valid = (uo["dtls"] > 0) if uo.size else np.zeros(0, bool)
    table = gpst_ns_to_utc_ns(np.where(gps_ns >= 0, gps_ns, GPS_EPOCH_UTC_NS))
    table_leap = (np.where(gps_ns >= 0, gps_ns, GPS_EPOCH_UTC_NS) - table) // NS_PER_S
    if not valid.any():
        values = sorted(set(table_leap[gps_ns >= 0].tolist()))
        report.leap_seconds = {
            "source": "the project's leap-second table (no valid [UO] in the log)",
            "gps_minus_utc_s": values,
        }
        report.warnings.append("no [UO] GPS-UTC parameters: leap seconds from the project's table")
        return (
            table,
            f"{'/'.join(str(v) for v in values)} s from the project's leap table (no [UO])",
        )
    u = uo[valid][-1]  # the latest valid parameters apply to the whole log
    dtls, dtlsf = int(u["dtls"]), int(u["dtlsf"])
    leap = np.full(gps_ns.size, dtls, dtype=np.int64)
    if dtlsf != dtls:
        week_now = (gps_ns - GPS_EPOCH_UTC_NS) // WEEK_NS
        wnlsf = int(u["wnlsf"])
        week_lsf = np.where(wnlsf >= 256, wnlsf, week_now - ((week_now - wnlsf) % 256))
        week_lsf = np.where(week_now - week_lsf > 127, week_lsf + 256, week_lsf)
        t_eff = GPS_EPOCH_UTC_NS + (week_lsf * 7 + int(u["dn"])) * DAY_NS + dtls * NS_PER_S
        leap = np.where(gps_ns >= t_eff, dtlsf, dtls)
    used = sorted(set(leap[gps_ns >= 0].tolist()))
    report.leap_seconds = {"source": "[UO] GPS-UTC parameters", "gps_minus_utc_s": used}
    differ = (leap != table_leap) & (gps_ns >= 0)
    if differ.any():
        report.warnings.append(
            f"[UO] leap seconds {used} differ from the project's table "
            f"{sorted(set(table_leap[differ].tolist()))}: [UO] used"
        )
    return gps_ns - leap * NS_PER_S, f"{'/'.join(str(v) for v in used)} s from [UO]"


def note_discontinuities(
    t: npt.NDArray[np.int64], off: npt.NDArray[np.int64], report: GreisIngestReport
) -> None:
    """Time going backwards or jumping over 10 periods, in stream order."""
    if t.size < 3:
        return
    step = np.diff(t)
    period = float(np.median(step[step > 0])) if (step > 0).any() else 1e8
    jump = (step <= 0) | (step > 10 * period)
    for i in np.flatnonzero(jump)[:50].tolist():
        report.discontinuities.append(
            {
                "kind": "time backwards" if step[i] <= 0 else "time gap",
                "byte_offset": int(off[i + 1]),
                "from_utc": _iso(int(t[i])),
                "to_utc": _iso(int(t[i + 1])),
                "jump_s": float(step[i]) / NS_PER_S,
            }
        )
    if jump.any():
        report.warnings.append(
            f"{int(jump.sum())} time discontinuities (gaps over 10 periods or time going "
            "backwards: outage, receiver reset, restarted log): fixes on both sides kept"
        )


def note_headers(d: npt.NDArray[np.uint8], fr: Framing, report: GreisIngestReport) -> None:
    """[JP] headers after the start (a restarted log) and [RE] replies, as discontinuities."""
    jp = np.flatnonzero((fr.code == JP) & (fr.start > 0))
    re_ = np.flatnonzero(fr.code == RE)
    for i in jp[:20].tolist():
        report.discontinuities.append(
            {"kind": "restarted log ([JP])", "byte_offset": int(fr.start[i])}
        )
    for i in re_[:20].tolist():
        s = int(fr.start[i])
        body = bytes(d[s + HEADER : s + HEADER + int(fr.length[i])]).decode("latin-1").strip()
        report.discontinuities.append(
            {"kind": "receiver reply [RE]", "byte_offset": s, "text": body[:80]}
        )


def _iso(t_ns: int) -> str:
    return dt.datetime.fromtimestamp(t_ns / NS_PER_S, tz=dt.UTC).isoformat()
