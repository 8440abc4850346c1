"""One bag GNSS topic -> the raw contract's RTK fixes (:class:`~morpinet_data.ingest.rtk.RtkFixes`).

``sensor_msgs/msg/NavSatFix`` (:func:`navsat_fixes`): the usable fixes (status >= 0,
finite, on the globe) onto the 10 Hz grid (:func:`~.resample.grid_fixes`), statuses
mapped to fix qualities, the ENU covariance carried over. ``nmea_msgs/msg/Sentence``
(:func:`sentence_fixes`): the sentences read by the project's NMEA reader.
"""

from __future__ import annotations

import datetime as dt

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.ros2.bag import (
    NAVSATFIX_TYPE,
    SENTENCE_TYPE,
    BagFixes,
    BagTopics,
    read_sentences,
)
from morpinet_data.ingest.ros2.checks import MAX_ALTITUDE_M, check_stamps
from morpinet_data.ingest.ros2.reports import SAMPLE_TIME, BagRtkReport, log_minus_header_ns
from morpinet_data.ingest.ros2.resample import MIN_GNSS_HZ, FixGrid, grid_fixes, median_rate_hz
from morpinet_data.ingest.rtk import FixQuality, RtkFixes

__all__ = ["navsat_fixes", "sentence_fixes"]

I64 = npt.NDArray[np.int64]
_STATUS_QUALITY = {0: FixQuality.SINGLE, 1: FixQuality.DGPS, 2: FixQuality.FIXED}
_RANK = {q: i for i, q in enumerate(["none", "single", "dgps", "float", "fixed"])}


def _usable_fixes(bag: BagTopics, fx: BagFixes) -> tuple[I64, int]:
    """(indices of the usable fixes, fixes dropped for a NaN position): status >= 0, finite.

    Raises:
        InputFormatError: a fix off the globe (a damaged message), or under 2 usable fixes.
    """
    keep = fx.status >= 0
    finite = (
        np.isfinite(fx.latitude_deg) & np.isfinite(fx.longitude_deg) & np.isfinite(fx.altitude_m)
    )
    dropped_nan = int((keep & ~finite).sum())
    keep &= finite
    off = keep & (
        (np.abs(fx.latitude_deg) > 90)
        | (np.abs(fx.longitude_deg) > 180)
        | (np.abs(fx.altitude_m) > MAX_ALTITUDE_M)
    )
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise InputFormatError(
            bag.path,
            None,
            f"{fx.topic} message {i}: latitude {fx.latitude_deg[i]:.9g}, longitude "
            f"{fx.longitude_deg[i]:.9g}, altitude {fx.altitude_m[i]:.6g} m, expected "
            f"|lat| <= 90, |lon| <= 180 and |alt| <= {MAX_ALTITUDE_M:g} m "
            f"(a damaged message; {int(off.sum())} message(s))",
        )
    idx = np.flatnonzero(keep)
    if idx.size < 2:
        raise InputFormatError(
            bag.path,
            None,
            f"{fx.topic}: {idx.size} usable fix(es) of {fx.status.size} (status -1/-2 or NaN "
            "position dropped); expected a GNSS track",
        )
    return idx, dropped_nan


def _gnss_rate_hz(bag: BagTopics, fx: BagFixes, idx: I64) -> float:
    """The usable fixes' median stamp rate (Hz), after their stamps' checks.

    Raises:
        InputFormatError: a bad stamp, or a rate under :data:`~.resample.MIN_GNSS_HZ`.
    """
    t = fx.header_ns[idx]
    check_stamps(bag, fx.topic, t, fx.log_ns[idx])
    rate = median_rate_hz(t)
    if rate < MIN_GNSS_HZ * 0.95:
        raise InputFormatError(
            bag.path,
            None,
            f"{fx.topic}: GNSS at {rate:.2f} Hz, expected at least {MIN_GNSS_HZ:g} Hz: below it "
            "the 10 Hz ground truth would be interpolated over more than a second",
        )
    return rate


def _grid_data(fx: BagFixes, idx: I64, grid: FixGrid) -> pl.DataFrame:
    """The raw contract's fix columns on the 10 Hz grid: an interpolated epoch takes the
    worse quality (and covariance type) of its two fixes."""
    status = fx.status[idx]
    ctype = fx.covariance_type[idx]
    src, par = grid.source, grid.partner
    q_src = np.array([_STATUS_QUALITY.get(int(s), FixQuality.SINGLE).value for s in status])
    worse = np.array([_RANK[str(q)] for q in q_src])
    pick = np.where(worse[src] <= worse[par], src, par)
    number = idx + 1  # 1-based message number in the topic
    text = [
        f"NavSatFix message {int(idx[s])} status {int(status[s])}"
        if m
        else f"interpolated between NavSatFix messages {int(idx[s])} and {int(idx[p])}"
        for s, p, m in zip(src.tolist(), par.tolist(), grid.measured.tolist(), strict=True)
    ]
    return pl.DataFrame(
        {
            "utc_ns": grid.t_ns,
            "latitude_deg": grid.values(fx.latitude_deg[idx]),
            "longitude_deg": grid.values(fx.longitude_deg[idx]),
            "height_m": grid.values(fx.altitude_m[idx]),
            "quality": q_src[pick].tolist(),
            "quality_code": status[pick].astype(np.int64),
            "satellites": np.zeros(grid.t_ns.size, np.int64),
            "hdop": np.full(grid.t_ns.size, np.nan),
            "line": number[src].astype(np.int64),
            "text": text,
            "position_covariance": grid.values(fx.covariance[idx]),
            "position_covariance_type": np.minimum(ctype[src], ctype[par]).astype(np.int64),
        },
        schema_overrides={"position_covariance": pl.Array(pl.Float64, 9)},
    )


def _navsat_report(fx: BagFixes, grid: FixGrid, rate_hz: float, dropped_nan: int) -> BagRtkReport:
    """The topic's accounting: statuses, drops, rate, grid and the measured epochs."""
    statuses = {str(s): int((fx.status == s).sum()) for s in sorted(set(fx.status.tolist()))}
    interpolated = ~grid.measured
    return BagRtkReport(
        lines_read=fx.status.size,
        epochs=int(grid.t_ns.size),
        no_fix_epochs=int((fx.status < 0).sum()),
        ros={
            "topic": fx.topic,
            "type": NAVSATFIX_TYPE,
            "frame_ids": fx.frame_ids,
            "messages": fx.status.size,
            "sample_time": SAMPLE_TIME,
            "log_minus_header_ns": log_minus_header_ns(fx.log_ns, fx.header_ns),
            "status_counts": statuses,
            "dropped_no_fix": int((fx.status == -1).sum()),
            "dropped_unknown_status": int((fx.status < -1).sum()),
            "dropped_nan_position": dropped_nan,
            "rate_hz": rate_hz,
            "quality_map": "status 0 -> single, 1 (SBAS) -> dgps, 2 (GBAS) -> fixed",
            "grid": "passed through (on the 10 Hz grid)"
            if grid.passed_through
            else "10 Hz grid from the first fix: the fix within 5 ms, else linear "
            "interpolation of the two around it (at most 1.5 periods apart), else an outage",
            "interpolated_epochs": int(interpolated.sum()),
        },
        gnss_interpolated=bool(interpolated.any()),
        gnss_measured_utc_ns=grid.t_ns[grid.measured].tolist() if interpolated.any() else [],
    )


def navsat_fixes(bag: BagTopics, fx: BagFixes) -> RtkFixes:
    """A decoded NavSatFix topic as the raw contract's fixes on the 10 Hz grid.

    Raises:
        InputFormatError: a damaged fix, a bad stamp, too few fixes or too low a rate.
    """
    idx, dropped_nan = _usable_fixes(bag, fx)
    rate = _gnss_rate_hz(bag, fx, idx)
    grid = grid_fixes(fx.header_ns[idx], 1e9 / rate)
    return RtkFixes(
        path=bag.files[0],  # the first storage file (the provenance lists them all)
        format="rosbag2 sensor_msgs/msg/NavSatFix",
        time_source=f"{SAMPLE_TIME} of {fx.topic} (ROS time, UTC)",
        height_ref="ellipsoid",
        data=_grid_data(fx, idx, grid),
        report=_navsat_report(fx, grid, rate, dropped_nan),
    )


def sentence_fixes(bag: BagTopics, topic: str, date: str | None) -> RtkFixes:
    """A Sentence topic read as an NMEA log (line ``i + 1``: message ``i``); ``date``:
    ``YYYY-MM-DD`` for GGA-only sentences (default: the first header stamp's)."""
    from morpinet_data.ingest.rtk.nmea import read_nmea

    s = read_sentences(bag, topic)
    if date is None:
        date = dt.datetime.fromtimestamp(int(s.header_ns[0]) / 1e9, tz=dt.UTC).strftime("%Y-%m-%d")
    # Line i + 1 of the text is message i: errors and source lines name the message.
    text = ("\n".join(s.sentences) + "\n").encode("ascii", errors="replace")
    fixes = read_nmea(bag.path, text, date=date)
    report = BagRtkReport(**fixes.report.to_json())  # type: ignore[arg-type]
    report.ros = {
        "topic": topic,
        "type": SENTENCE_TYPE,
        "messages": len(s.sentences),
        "sample_time": "the sentences' own UTC (GGA time of day on the RMC/ZDA date)",
        "log_minus_header_ns": log_minus_header_ns(s.log_ns, s.header_ns),
        "source_line": "message index + 1",
        "date_for_gga_only": date,
    }
    return RtkFixes(
        path=bag.files[0],  # the first storage file (the provenance lists them all)
        format="rosbag2 nmea_msgs/msg/Sentence",
        time_source=fixes.time_source,
        height_ref=fixes.height_ref,
        data=fixes.data,
        report=report,
    )
