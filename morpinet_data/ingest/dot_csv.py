"""Reader for Movella DOT CSV exports (DOT app and SDK variants).

File layout handled:

* optional ``sep=,`` line;
* optional preamble of ``Key:,value`` lines (DeviceTag, FirmwareVersion,
  AppVersion, SyncStatus, OutputRate, FilterProfile, Measurement Mode, StartTime,
  a copyright line), possibly padded with trailing commas, and blank lines;
* one header line (optional leading ``Label``, then PacketCounter, SampleTimeFine,
  Euler_*, Quat_*, Acc_*, Gyr_*, FreeAcc_*, Mag_*, dq_*, ``dv[1..3]``, iq_*, iv_*,
  Status, ClipCountAcc, ClipCountGyr, in any subset and order), often with a
  trailing comma;
* data rows joined by ``,`` or ``, ``, often with a trailing comma.

Units as the DOT writes them: Acc and FreeAcc m/s^2, Gyr deg/s, Euler deg, Mag in
arbitrary units (a.u.), dv m/s, quaternions dimensionless, SampleTimeFine a uint32
microsecond device clock. Values stay in the **sensor frame** (z up).

Parsing is vectorized: field counts per line come from numpy over the raw bytes,
numbers from one polars CSV pass. A malformed line is reported as
``FILE:LINE: ...`` with the 1-based line number of the file as written.
"""

from __future__ import annotations

import gzip
import logging
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.core.timebase import unwrap_u32
from morpinet_data.errors import InputFormatError, MorpinetError
from morpinet_data.ingest.dot_csv_header import (
    ACC_GYR,
    REQUIRED,
    _check_utf8,
    _split_preamble,
    column_name,
)
from morpinet_data.ingest.dot_csv_rows import _check_finite, _parse_checked, _parse_regular

__all__ = [
    "DotExport",
    "DotIngestReport",
    "PacketGap",
    "column_name",
    "imu_id_from_path",
    "read_dot_csv",
    "read_text_bytes",
    "unwrap_packet_counter",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PacketGap:
    """Samples missing between two kept rows.

    Attributes:
        line: 1-based file line of the row after the gap.
        after_packet: PacketCounter before the gap.
        missing: number of packets missing (from the SampleTimeFine step).
        duration_us: time between the two rows, device clock, microseconds.
    """

    line: int
    after_packet: int
    missing: int
    duration_us: int


@dataclass
class DotIngestReport:
    """What happened to the rows of one export (all counts are rows)."""

    rows_read: int = 0
    rows_kept: int = 0
    dropped_startup_zero: int = 0
    dropped_truncated_final: int = 0
    dropped_duplicates: int = 0
    reordered: int = 0
    gaps: list[PacketGap] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, object]:
        """Plain-JSON form for the ``ingest_report`` metadata record."""
        return {
            "rows_read": self.rows_read,
            "rows_kept": self.rows_kept,
            "dropped": {
                "startup_zero": self.dropped_startup_zero,
                "truncated_final_line": self.dropped_truncated_final,
                "duplicate_packets": self.dropped_duplicates,
            },
            "reordered_packets": self.reordered,
            "gaps": [g.__dict__ for g in self.gaps],
            "missing_packets": sum(g.missing for g in self.gaps),
            "repairs": self.repairs,
            "warnings": self.warnings,
        }


@dataclass(frozen=True)
class DotExport:
    """One DOT sensor's export, parsed.

    Attributes:
        path: source file.
        imu_id: sensor id within the recording (e.g. ``"4"``).
        preamble: ``Key: value`` pairs of the preamble (keys without the colon).
        headers: the DOT header names, as written.
        data: one row per kept sample, sorted by device time: ``line`` (1-based
            file line), ``device_time_ns`` (unwrapped SampleTimeFine, int64 ns,
            device clock), then every column under its :func:`column_name`.
        nominal_period_us: sample period of the device clock (from OutputRate, else
            the median SampleTimeFine step), microseconds.
        report: row accounting.
    """

    path: Path
    imu_id: str
    preamble: dict[str, str]
    headers: list[str]
    data: pl.DataFrame
    nominal_period_us: float
    report: DotIngestReport

    @property
    def device_tag(self) -> str | None:
        """The DeviceTag preamble field, if present."""
        return self.preamble.get("DeviceTag")

    @property
    def sync_status(self) -> str | None:
        """The SyncStatus preamble field (e.g. ``Synced``), if present."""
        return self.preamble.get("SyncStatus")


def read_text_bytes(path: Path) -> bytes:
    """The bytes of ``path``, gunzipped when it is gzip (by magic number).

    Raises:
        MorpinetError: the file cannot be read or is a broken gzip stream.
    """
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise MorpinetError(f"cannot read ({exc.strerror})", path=path) from None
    if raw[:2] == b"\x1f\x8b":
        try:
            return gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as exc:  # zlib.error: damaged deflate data
            raise InputFormatError(path, None, f"broken gzip stream ({exc})") from None
    return raw


def imu_id_from_path(path: Path) -> str:
    """IMU id from a file stem's trailing ``_<n>``: ``raw_imu_g_4.csv.gz`` -> ``"4"``.

    Raises:
        MorpinetError: the name has no trailing ``_<n>``.
    """
    name = Path(path).name
    stem = re.sub(r"(\.csv)?(\.gz)?$", "", name, flags=re.IGNORECASE)
    m = re.search(r"_(\d+)$", stem)
    if not m:
        raise MorpinetError(
            f"{path}: cannot tell the IMU id from the name (expected a trailing _<n>, "
            "e.g. raw_imu_g_4.csv); pass it as ID=PATH"
        )
    return m.group(1)


def unwrap_packet_counter(
    counter: npt.NDArray[np.int64], device_time_us: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """PacketCounter made monotonic across its wraps, for ordering checks.

    The Xsens DOT user manual (XD0502P, section "Timestamp and packet counter")
    documents the counter as wrapping at 0xFFFFFFFF, like SampleTimeFine; SDK
    exports carry the 16-bit MT packet counter (wraps at 0xFFFF, i.e. after
    65,536 samples: 9.1 min at 120 Hz). The width is taken from the data: 16
    bits when every value fits in 16 bits and a step, read modulo 2**16, agrees
    with the step of the (unwrapped) device time ``device_time_us``; else 32 bits.
    Rows are in file order; a reordered row gives a small backward step, never a
    wrap.
    """
    pc = np.asarray(counter, np.int64)
    if pc.size < 2:
        return pc.copy()
    step = np.diff(pc)
    wide = 1 << 32
    if pc.max() < 1 << 16 and pc.min() >= 0:
        dt = np.diff(np.asarray(device_time_us, np.int64)).astype(np.int64, copy=False)
        period = float(np.median(dt[dt > 0])) if (dt > 0).any() else 1.0
        expect = np.rint(dt / period)
        wraps = (step < -(1 << 15)) & (np.abs(step % (1 << 16) - expect) <= 1)
        if wraps.any():
            wide = 1 << 16
    back = step < -(wide >> 1)  # a wrap: far backwards
    out: npt.NDArray[np.int64] = pc + np.concatenate([[0], np.cumsum(back) * wide])
    return out


def _note_truncated_final(report: DotIngestReport, path: Path, line_no: int) -> None:
    report.dropped_truncated_final = 1
    msg = f"line {line_no}: truncated final line dropped"
    report.warnings.append(msg)
    log.warning("%s: %s", path, msg)


def read_dot_csv(path: Path, imu_id: str | None = None) -> DotExport:
    """Parse one Movella DOT CSV export (plain or gzip).

    Rows kept: every measurement row. Dropped and counted: start-up rows whose
    Acc and Gyr are all exactly zero; a truncated final line (recording cut off,
    with a warning); exact duplicate rows (documented repair). Out-of-order rows
    are put back in PacketCounter order when that order agrees with
    SampleTimeFine (documented repair). Gaps (a SampleTimeFine step of more than
    1.5 nominal periods) are reported, never filled.

    Args:
        path: the export, ``.csv`` or ``.csv.gz``.
        imu_id: sensor id; default from the file name (:func:`imu_id_from_path`).

    Raises:
        InputFormatError: ``FILE:LINE: ...`` for a malformed line, missing columns,
            conflicting duplicate packets, or no data at all.
    """
    path = Path(path)
    if imu_id is None:
        imu_id = imu_id_from_path(path)
    raw = read_text_bytes(path)
    _check_utf8(raw, path)
    preamble, headers, header_idx = _read_head(raw, path)
    # Byte offset of the first data line.
    offset = 0
    for _ in range(header_idx + 1):
        nl = raw.find(b"\n", offset)
        offset = len(raw) if nl < 0 else nl + 1  # a header without its newline: no rows
    if raw.find(b"\r", offset) >= 0:
        raw, offset = raw[offset:].replace(b"\r", b""), 0
    first_line_no = header_idx + 2  # 1-based file line of body line 0
    report = DotIngestReport()
    df = _read_rows(raw, offset, headers, path, first_line_no, report)
    df = _drop_startup_rows(df, path, first_line_no, report)
    df = _repair_order(df, path, report)
    t_us = unwrap_u32(df["SampleTimeFine"].to_numpy())
    period_us = _nominal_period_us(preamble, t_us)
    report.gaps = _gaps(df, t_us, period_us, path)
    report.rows_kept = df.height
    renamed = df.rename({h: column_name(h) for h in headers})
    data = renamed.select(
        "line",
        pl.Series("device_time_ns", t_us * 1000, dtype=pl.Int64),
        *[column_name(h) for h in headers],
    )
    return DotExport(
        path=path,
        imu_id=str(imu_id),
        preamble=preamble,
        headers=headers,
        data=data,
        nominal_period_us=period_us,
        report=report,
    )


def _read_head(raw: bytes, path: Path) -> tuple[dict[str, str], list[str], int]:
    """Preamble pairs, header names (the required ones present, none twice), and the
    0-based line index of the header."""
    head_end = 0
    # The preamble is short: look for the header within the first 64 lines.
    for _ in range(64):
        nxt = raw.find(b"\n", head_end)
        if nxt < 0:
            head_end = len(raw)
            break
        head_end = nxt + 1
    try:
        head_text = raw[:head_end].decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputFormatError(path, None, "not a text file (UTF-8 expected)") from None
    preamble, headers, header_idx = _split_preamble(head_text, path)
    missing = [c for c in REQUIRED if c not in headers]
    if missing:
        raise InputFormatError(
            path,
            header_idx + 1,
            f"missing required column(s) {', '.join(missing)}; found: {', '.join(headers)}",
        )
    if len(set(headers)) != len(headers):
        dup = sorted({h for h in headers if headers.count(h) > 1})
        raise InputFormatError(path, header_idx + 1, f"duplicated column(s) {', '.join(dup)}")
    return preamble, headers, header_idx


def _read_rows(
    raw: bytes,
    offset: int,
    headers: list[str],
    path: Path,
    first_line_no: int,
    report: DotIngestReport,
) -> pl.DataFrame:
    """The data rows (``raw[offset:]``) with their 1-based file ``line``, every value finite
    and SampleTimeFine a uint32; the rows read and a cut-off final line noted in ``report``."""
    regular = _parse_regular(raw, offset, headers)
    body: bytes | memoryview
    if regular is not None:  # the common case: no line-by-line scan of the text
        df, n_lines, truncated_final = regular
        body = memoryview(raw)[offset:]
        if truncated_final:
            _note_truncated_final(report, path, first_line_no + n_lines)
    else:
        df, body, n_lines, cut = _parse_checked(raw[offset:], headers, path, first_line_no)
        if cut is not None:
            _note_truncated_final(report, path, cut)
    report.rows_read = n_lines + report.dropped_truncated_final
    _check_finite(df, headers, body, first_line_no, path)
    stf = df["SampleTimeFine"].to_numpy()
    if (stf < 0).any() or (stf >= 1 << 32).any():
        i = int(np.flatnonzero((stf < 0) | (stf >= 1 << 32))[0])
        raise InputFormatError(
            path, first_line_no + i, f"SampleTimeFine {stf[i]} outside the uint32 range"
        )
    return df.with_columns(pl.Series("line", np.arange(first_line_no, first_line_no + n_lines)))


def _drop_startup_rows(
    df: pl.DataFrame, path: Path, first_line_no: int, report: DotIngestReport
) -> pl.DataFrame:
    """The rows without the start-up ones (Acc and Gyr all exactly zero), counted."""
    zero = df.select(pl.all_horizontal([pl.col(c) == 0 for c in ACC_GYR])).to_series()
    report.dropped_startup_zero = int(zero.sum())
    df = df.filter(~zero)
    if df.height == 0:
        raise InputFormatError(path, first_line_no, "every row is an all-zero start-up row")
    return df


def _gaps(
    df: pl.DataFrame, t_us: npt.NDArray[np.int64], period_us: float, path: Path
) -> list[PacketGap]:
    """Steps of the device time over 1.5 nominal periods (each logged as a warning)."""
    step = np.diff(t_us)
    gap_idx = np.flatnonzero(step > 1.5 * period_us)
    lines = df["line"].to_numpy()
    pcs = df["PacketCounter"].to_numpy()
    gaps = [
        PacketGap(
            line=int(lines[i + 1]),
            after_packet=int(pcs[i]),
            missing=round(step[i] / period_us) - 1,
            duration_us=int(step[i]),
        )
        for i in gap_idx.tolist()
    ]
    for g in gaps:
        log.warning(
            "%s:%d: %d packet(s) missing after packet %d", path, g.line, g.missing, g.after_packet
        )
    return gaps


def _nominal_period_us(preamble: dict[str, str], t_us: npt.NDArray[np.int64]) -> float:
    rate = preamble.get("OutputRate", "")
    m = re.search(r"([0-9]+(?:\.[0-9]+)?)", rate)
    if m and float(m.group(1)) > 0:
        return 1e6 / float(m.group(1))
    if t_us.size < 2:
        return 1e6 / 120.0
    return float(np.median(np.diff(t_us)))


def _repair_order(df: pl.DataFrame, path: Path, report: DotIngestReport) -> pl.DataFrame:
    """Drop exact duplicate packets and restore packet order where it is unambiguous."""
    stf_u = unwrap_u32(df["SampleTimeFine"].to_numpy())
    if stf_u.size < 2 or (np.diff(stf_u) > 0).all():
        return df
    value_cols = [c for c in df.columns if c != "line"]
    # Exact duplicates: the same packet written twice (identical in every value).
    first = df.select(pl.struct(value_cols).is_first_distinct()).to_series()
    if not first.all():
        n = int((~first).sum())
        df = df.filter(first)
        report.dropped_duplicates = n
        report.repairs.append(f"dropped {n} exact duplicate row(s) (same packet written twice)")
    # The same packet (PacketCounter and SampleTimeFine) with other values: a conflict.
    conflict = df.select(pl.struct("PacketCounter", "SampleTimeFine").is_duplicated()).to_series()
    if conflict.any():
        i = int(np.flatnonzero(conflict.to_numpy())[-1])
        raise InputFormatError(
            path,
            int(df["line"][i]),
            f"packet {df['PacketCounter'][i]} appears twice with different values",
        )
    stf_u = unwrap_u32(df["SampleTimeFine"].to_numpy())
    step = np.diff(stf_u)
    if (step > 0).all():
        return df
    # Out of order: accept a reorder only if sorting by SampleTimeFine also
    # sorts PacketCounter (two independent counters agree on the true order).
    pc = unwrap_packet_counter(df["PacketCounter"].to_numpy(), stf_u)
    order = np.argsort(stf_u, kind="stable")
    if np.unique(stf_u).size != stf_u.size or (np.diff(pc[order]) <= 0).any():
        i = int(np.flatnonzero(step <= 0)[0]) + 1
        raise InputFormatError(
            path,
            int(df["line"][i]),
            f"packet {df['PacketCounter'][i]} (SampleTimeFine {df['SampleTimeFine'][i]}) is out of order "
            "and no unambiguous repair applies",
        )
    moved = int((order != np.arange(order.size)).sum())
    report.reordered = moved
    report.repairs.append(
        f"restored time order of {moved} out-of-order row(s) (PacketCounter and SampleTimeFine agree)"
    )
    return df[order]
