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
import io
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

__all__ = [
    "DotExport",
    "DotIngestReport",
    "PacketGap",
    "column_name",
    "imu_id_from_path",
    "read_dot_csv",
    "read_text_bytes",
    "unwrap_packet_counter",
    "write_dot_csv",
]

log = logging.getLogger(__name__)

REQUIRED = ("PacketCounter", "SampleTimeFine", "Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z")
ACC_GYR = ("Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z")
_INT_COLUMNS = {"PacketCounter", "SampleTimeFine", "Status", "ClipCountAcc", "ClipCountGyr"}
_HEADER_KEYS = {"PacketCounter", "SampleTimeFine"}

# DOT column family -> (our prefix, unit suffix). Axes X/Y/Z, E/N/U, W, or 1..3.
_FAMILIES: dict[str, tuple[str, str]] = {
    "Acc": ("accel", "_mps2"),
    "Gyr": ("gyro", "_dps"),
    "FreeAcc": ("free_accel", "_mps2"),
    "Euler": ("euler", "_deg"),
    "Quat": ("quat", ""),
    "Mag": ("mag", "_au"),
    "dq": ("dq", ""),
    "iq": ("iq", ""),
    "dv": ("dv", "_mps"),
    "iv": ("iv", "_mps"),
}
_SIMPLE = {
    "PacketCounter": "packet_counter",
    "SampleTimeFine": "sample_time_fine_us",
    "Status": "status",
    "ClipCountAcc": "clip_count_accel",
    "ClipCountGyr": "clip_count_gyro",
    "Label": "label",
}
_AXIS = {
    "X": "x",
    "Y": "y",
    "Z": "z",
    "W": "w",
    "E": "e",
    "N": "n",
    "U": "u",
    "1": "x",
    "2": "y",
    "3": "z",
}
_FAMILY_RE = re.compile(r"^(?P<fam>[A-Za-z]+)(?:_(?P<a>[A-Za-z0-9])|\[(?P<b>[0-9])\])$")


def column_name(dot_header: str) -> str:
    """The unit-suffixed message field name of one DOT CSV header.

    ``Acc_X`` -> ``accel_x_mps2``, ``Gyr_Z`` -> ``gyro_z_dps``, ``dv[2]`` -> ``dv_y_mps``,
    ``Quat_W`` -> ``quat_w`` (dimensionless); an unknown header is lower-cased with
    non-alphanumerics replaced by ``_`` (unit unknown, kept verbatim).
    """
    if dot_header in _SIMPLE:
        return _SIMPLE[dot_header]
    m = _FAMILY_RE.match(dot_header)
    if m and m["fam"] in _FAMILIES:
        axis = m["a"] or m["b"]
        if axis in _AXIS:
            prefix, unit = _FAMILIES[m["fam"]]
            return f"{prefix}_{_AXIS[axis]}{unit}"
    return re.sub(r"[^0-9a-z]+", "_", dot_header.lower()).strip("_") or "unnamed"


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


def _fields(line: str, sep: str = ",") -> list[str]:
    parts = [p.strip() for p in line.split(sep)]
    while parts and parts[-1] == "":
        parts.pop()
    return parts


def _split_preamble(text_head: str, path: Path) -> tuple[dict[str, str], list[str], int]:
    """Preamble pairs, header names, and the 0-based line index of the header."""
    preamble: dict[str, str] = {}
    for i, raw_line in enumerate(text_head.splitlines()):
        line = raw_line.strip().lstrip("\ufeff")
        if not line.replace(",", "").strip():
            continue
        if i == 0 and line.lower().startswith("sep="):
            continue
        parts = _fields(line)
        names = set(parts)
        if names & _HEADER_KEYS:
            return preamble, parts, i
        _refuse_other_separator(line, i + 1, path)
        key = parts[0]
        if key.endswith(":"):
            preamble[key[:-1].strip()] = ",".join(parts[1:]).strip()
        else:
            preamble.setdefault("Notes", "")
            preamble["Notes"] = (preamble["Notes"] + " " + line).strip()
    raise InputFormatError(
        path, None, "no header line found (expected a line with PacketCounter and SampleTimeFine)"
    )


def _refuse_other_separator(line: str, line_no: int, path: Path) -> None:
    """A header written with another separator (a re-save in a spreadsheet with a
    semicolon locale, a tab export) is named as such, not as "no header"."""
    for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
        if set(_fields(line, sep)) & _HEADER_KEYS:
            raise InputFormatError(
                path,
                line_no,
                f"the header's fields are separated by {name}; expected the comma-separated "
                "Movella DOT export (PacketCounter,SampleTimeFine,...)",
            )


def _check_utf8(raw: bytes, path: Path) -> None:
    """Raise ``FILE:LINE`` at the first byte that is not UTF-8 (ASCII files: one C scan)."""
    if raw.isascii():
        return
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise InputFormatError(
            path,
            line,
            f"byte 0x{raw[exc.start]:02x} at column {col} is not UTF-8 (expected UTF-8 text)",
        ) from None


def _check_finite(
    df: pl.DataFrame, headers: list[str], body: bytes | memoryview, first_line_no: int, path: Path
) -> None:
    """Raise ``FILE:LINE`` at the first row with NaN or infinity (``nan``, ``inf`` in the text).

    ``body``: the text of the rows of ``df``, one line each.
    """
    floats = [h for h in headers if df.schema[h] == pl.Float64]
    if not floats:
        return
    bad = df.select(pl.any_horizontal([~pl.col(h).is_finite() for h in floats])).to_series()
    if not bad.any():
        return
    i = int(np.flatnonzero(bad.to_numpy())[0])
    starts, ends = _line_bounds(body)
    values = _fields(bytes(body[int(starts[i]) : int(ends[i])]).decode("utf-8", "replace"))
    problems = [
        f"{h}={values[headers.index(h)]!r}"
        for h in floats
        if not np.isfinite(df[h][i]) and headers.index(h) < len(values)
    ]
    raise InputFormatError(
        path,
        first_line_no + i,
        f"non-finite value(s) {', '.join(problems)} (expected a finite number)",
    )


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


def _line_bounds(body: bytes | memoryview) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    arr = np.frombuffer(body, dtype=np.uint8)
    nl = np.flatnonzero(arr == 10)
    starts = np.concatenate([[0], nl + 1]).astype(np.int64)
    ends = np.concatenate([nl, [len(body)]]).astype(np.int64)
    if starts[-1] == len(body):  # body ended with a newline: no final partial line
        starts, ends = starts[:-1], ends[:-1]
    return starts, ends


def _ends_with_comma(line: bytes) -> bool:
    """A DOT line's trailing separator: ``,`` or ``, `` (the export pads every line)."""
    return line.endswith(b",") or line.endswith(b", ")


def _row_schema(headers: list[str], trail: bool) -> dict[str, pl.DataType]:
    """Column types of the data rows (``_trail``: the empty field after a trailing comma)."""
    schema: dict[str, pl.DataType] = {}
    for h in [*headers, "_trail"] if trail else headers:
        if h in _INT_COLUMNS:
            schema[h] = pl.Int64()
        elif h in ("Label", "_trail"):
            schema[h] = pl.Utf8()
        else:
            schema[h] = pl.Float64()
    return schema


def _has_blank_line(raw: bytes, start: int, end: int, block: int = 1 << 18) -> bool:
    """Whether ``raw[start:end]`` holds two adjacent newlines (``b"\\n\\n" in`` it).

    Compared in blocks into two reused buffers: ~1 ms on a 4 MB export, where
    ``bytes.find(b"\\n\\n")`` takes ~4.6 ms and one whole-file comparison pays
    in page faults for its fresh 4 MB mask.
    """
    d = np.frombuffer(raw, np.uint8)
    newline = np.empty(block + 1, dtype=bool)
    both = np.empty(block, dtype=bool)
    for a in range(start, end - 1, block):  # pairs (i, i + 1), a <= i < b - 1
        b = min(a + block + 1, end)
        nl = np.equal(d[a:b], 10, out=newline[: b - a])
        if np.logical_and(nl[1:], nl[:-1], out=both[: b - a - 1]).any():
            return True
    return False


def _parse_regular(
    raw: bytes, start: int, headers: list[str]
) -> tuple[pl.DataFrame, int, bool] | None:
    """The rows of a regular export without the line-by-line checks, else ``None``;
    ``raw[start:]`` holds the rows (``start`` just after a newline).

    Regular: every field numeric (no ``Label``), the first and last lines alike in
    their trailing separator, no blank line inside, and a strict parse (every line's
    fields, every value a number) gives one row per line and nothing after the
    trailing separators. Then each line has the header's field count, as
    :func:`read_dot_csv`'s checks would find; the final line alone is examined (a
    cut-off one is dropped as they drop it). Anything else returns ``None``: the
    checks then run and name the line.

    Returns:
        (rows with ``headers`` columns, lines, whether the final line was dropped as
        cut off).
    """
    # Offsets into ``raw`` rather than copies of it: a fresh 4 MB buffer costs more
    # in page faults than the scans do.
    end = len(raw)
    while end > start and raw[end - 1] == 10:  # trailing blank lines are harmless
        end -= 1
    if end == start or "Label" in headers:
        return None
    if _has_blank_line(raw, start, end):  # a blank line inside: the checks name it
        return None
    first_nl, last_nl = raw.find(b"\n", start, end), raw.rfind(b"\n", start, end)
    # (rfind gives -1 or a newline at or after ``start``)
    first, last = (
        raw[start : first_nl if first_nl >= 0 else end],
        raw[max(last_nl + 1, start) : end],
    )
    trail = _ends_with_comma(first)
    if _ends_with_comma(last) != trail:
        return None
    last_fields = last.count(b",") + 1 - int(trail)
    truncated = last_fields < len(headers)
    if last_fields > len(headers) or (truncated and first_nl < 0):
        return None
    stop = last_nl if truncated else end
    # polars skips the lines before ``start`` itself (quote_char=None: plain lines),
    # but polars 1.3 counts blank or whitespace-only ones differently: such a
    # preamble, a cut-off final line or blank lines at the end are copied.
    if not all(line.strip() for line in raw[:start].split(b"\n")[:-1]):
        text, skip = raw[start:stop], 0
    else:
        text, skip = (raw if stop >= len(raw) - 1 else raw[:stop]), raw.count(b"\n", 0, start)
    schema = _row_schema(headers, trail)
    try:
        df = pl.read_csv(
            io.BytesIO(text),
            has_header=False,
            skip_rows=skip,
            new_columns=list(schema),
            schema=schema,
            truncate_ragged_lines=False,
            quote_char=None,
        )
    except pl.exceptions.PolarsError:
        return None
    n_lines = df.height  # without blank lines, one row per line
    numeric = [pl.col(c).is_null() for c in df.columns if c != "_trail"]
    if df.select(pl.any_horizontal(numeric).any()).item():  # a line with fewer fields
        return None
    if trail:  # a line with one more field and no trailing separator lands here
        # Only the export's own pad (", " or ","): a tab there makes the checks count
        # one field more, so they decide (and name the line).
        pad = pl.col("_trail")
        if not df.select(((pad == " ") | (pad == "")).fill_null(True).all()).item():
            return None
        df = df.drop("_trail")
    return df, n_lines, truncated


def _note_truncated_final(report: DotIngestReport, path: Path, line_no: int) -> None:
    report.dropped_truncated_final = 1
    msg = f"line {line_no}: truncated final line dropped"
    report.warnings.append(msg)
    log.warning("%s: %s", path, msg)


def _parse_checked(
    body: bytes, headers: list[str], path: Path, first_line_no: int, report: DotIngestReport
) -> tuple[pl.DataFrame, bytes, int]:
    """The rows of any export, every line checked (field count, numbers); the first
    bad line is the error, naming it. A cut-off final line is dropped and noted in
    ``report``.

    Returns:
        (rows with ``headers`` columns, the body they came from, lines).
    """
    starts, ends = _line_bounds(body)
    lengths = ends - starts
    arr = np.frombuffer(body, dtype=np.uint8)
    # Commas per line in one pass: the sum from a line's start to the next line's start
    # (its newline is no comma; the starts strictly increase and lie inside the body).
    comma = (arr == 44).view(np.uint8)
    n_commas = (
        np.add.reduceat(comma, starts, dtype=np.int64) if starts.size else np.zeros(0, np.int64)
    )
    # Content length without trailing ", " padding decides the field count.
    blank = lengths == 0
    # Trailing blank lines at the end are harmless; strip them.
    nonblank = np.flatnonzero(~blank)
    if nonblank.size == 0:
        raise InputFormatError(path, first_line_no, "no data rows after the header")
    last = int(nonblank[-1])
    starts, ends, n_commas, blank = (
        starts[: last + 1],
        ends[: last + 1],
        n_commas[: last + 1],
        blank[: last + 1],
    )

    n_fields = len(headers)
    ends_with_comma = np.zeros(len(starts), dtype=bool)
    nz = ends > starts
    tail = arr[np.maximum(ends - 1, 0)]
    tail2 = arr[np.maximum(ends - 2, 0)]
    ends_with_comma[nz] = (tail[nz] == 44) | ((tail[nz] == 32) & (tail2[nz] == 44))
    fields_per_line = n_commas + 1 - ends_with_comma.astype(np.int64)
    bad = blank | (fields_per_line != n_fields)
    truncated_final = False
    lost_tail = len(ends_with_comma) > 1 and ends_with_comma[:-1].all() and not ends_with_comma[-1]
    if (bad[-1] or lost_tail) and fields_per_line[-1] <= n_fields:
        # A cut-off final line: fewer fields, or missing the trailing separator
        # every other line has. Dropped with a warning, counted.
        truncated_final = True
        bad[-1] = False
    bad_idx = np.flatnonzero(bad)
    if bad_idx.size:
        i = int(bad_idx[0])
        got = 0 if blank[i] else int(fields_per_line[i])
        raise InputFormatError(
            path,
            first_line_no + i,
            f"expected {n_fields} fields ({', '.join(headers)}), found {got}",
        )
    n_lines = len(starts)
    if truncated_final:
        _note_truncated_final(report, path, first_line_no + n_lines - 1)
        n_lines -= 1
        if n_lines == 0:
            raise InputFormatError(path, first_line_no, "no complete data rows after the header")
        body = body[: int(ends[n_lines - 1])]
    else:
        body = body[: int(ends[-1])]

    schema = _row_schema(headers, bool(ends_with_comma[:n_lines].any()))
    names = list(schema)
    try:
        df = pl.read_csv(
            io.BytesIO(body),
            has_header=False,
            new_columns=names,
            schema=schema,
            ignore_errors=True,
            truncate_ragged_lines=True,
            quote_char=None,
        )
    except pl.exceptions.PolarsError as exc:
        raise InputFormatError(path, None, f"cannot parse rows ({exc})") from None
    if "_trail" in df.columns:
        df = df.drop("_trail")
    if "Label" in df.columns:
        df = df.with_columns(pl.col("Label").str.strip_chars())
    numeric = [h for h in headers if h != "Label"]
    nulls = df.select(pl.any_horizontal([pl.col(h).is_null() for h in numeric])).to_series()
    if nulls.any():
        i = int(np.flatnonzero(nulls.to_numpy())[0])
        line_text = body[int(starts[i]) : int(ends[i])].decode("utf-8", "replace")
        values = _fields(line_text)
        problems = [
            f"{h}={values[k]!r}"
            for k, h in enumerate(headers)
            if h in numeric and df[h][i] is None and k < len(values)
        ]
        kind = (
            "integer" if any(h in _INT_COLUMNS for h in headers if df[h][i] is None) else "number"
        )
        raise InputFormatError(
            path,
            first_line_no + i,
            f"non-numeric field(s) {', '.join(problems)} (expected a {kind})",
        )
    return df, body, n_lines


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

    # Byte offset of the first data line.
    offset = 0
    for _ in range(header_idx + 1):
        nl = raw.find(b"\n", offset)
        offset = len(raw) if nl < 0 else nl + 1  # a header without its newline: no rows
    if raw.find(b"\r", offset) >= 0:
        raw, offset = raw[offset:].replace(b"\r", b""), 0
    first_line_no = header_idx + 2  # 1-based file line of body line 0

    report = DotIngestReport()
    regular = _parse_regular(raw, offset, headers)
    body: bytes | memoryview
    if regular is not None:  # the common case: no line-by-line scan of the text
        df, n_lines, truncated_final = regular
        body = memoryview(raw)[offset:]
        if truncated_final:
            _note_truncated_final(report, path, first_line_no + n_lines)
    else:
        df, body, n_lines = _parse_checked(raw[offset:], headers, path, first_line_no, report)
    report.rows_read = n_lines + report.dropped_truncated_final
    _check_finite(df, headers, body, first_line_no, path)
    stf = df["SampleTimeFine"].to_numpy()
    if (stf < 0).any() or (stf >= 1 << 32).any():
        i = int(np.flatnonzero((stf < 0) | (stf >= 1 << 32))[0])
        raise InputFormatError(
            path, first_line_no + i, f"SampleTimeFine {stf[i]} outside the uint32 range"
        )

    df = df.with_columns(pl.Series("line", np.arange(first_line_no, first_line_no + n_lines)))
    zero = df.select(pl.all_horizontal([pl.col(c) == 0 for c in ACC_GYR])).to_series()
    report.dropped_startup_zero = int(zero.sum())
    df = df.filter(~zero)
    if df.height == 0:
        raise InputFormatError(path, first_line_no, "every row is an all-zero start-up row")

    df = _repair_order(df, path, report)
    t_us = unwrap_u32(df["SampleTimeFine"].to_numpy())
    period_us = _nominal_period_us(preamble, t_us)
    step = np.diff(t_us)
    gap_idx = np.flatnonzero(step > 1.5 * period_us)
    lines = df["line"].to_numpy()
    pcs = df["PacketCounter"].to_numpy()
    report.gaps = [
        PacketGap(
            line=int(lines[i + 1]),
            after_packet=int(pcs[i]),
            missing=round(step[i] / period_us) - 1,
            duration_us=int(step[i]),
        )
        for i in gap_idx.tolist()
    ]
    for g in report.gaps:
        log.warning(
            "%s:%d: %d packet(s) missing after packet %d", path, g.line, g.missing, g.after_packet
        )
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


def write_dot_csv(
    path: Path,
    frame: pl.DataFrame,
    preamble: dict[str, str] | None = None,
    sep_line: bool = True,
    row_separator: str = ", ",
    trailing_comma: bool = True,
    pad_preamble: int = 0,
) -> None:
    """Write ``frame`` (columns named as DOT headers) as a DOT-style CSV export.

    Mirrors what the DOT app and SDK write: optional ``sep=,`` line, optional
    ``Key:,value`` preamble padded with ``pad_preamble`` trailing commas and a
    blank line, the header, rows joined by ``row_separator`` with an optional
    trailing comma. Floats are printed shortest-round-trip. Atomic.
    """
    from morpinet_data.core.atomic import atomic_output

    lines: list[str] = []
    if sep_line:
        lines.append("sep=,")
    if preamble:
        lines.extend(f"{k}:,{v}" + "," * pad_preamble for k, v in preamble.items())
        lines.append("")
    tail = row_separator if trailing_comma else ""
    lines.append(",".join(frame.columns) + ("," if trailing_comma else ""))
    rows = frame.select(
        pl.concat_str(
            [
                pl.concat_str(
                    [pl.col(c).cast(pl.Utf8) for c in frame.columns], separator=row_separator
                ),
                pl.lit(tail + "\n"),
            ]
        )
    ).to_series()
    body = "\n".join(lines) + "\n" + "".join(rows.to_list())
    with atomic_output(Path(path)) as f:
        f.write(body.encode("utf-8"))
