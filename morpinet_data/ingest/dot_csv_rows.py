"""The data rows of a Movella DOT CSV export: a strict parse of a regular export, and
the line-by-line checks that name the first malformed line.

Field counts per line come from numpy over the raw bytes, numbers from one polars
CSV pass. Layout: see :mod:`morpinet_data.ingest.dot_csv`.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.dot_csv_header import _INT_COLUMNS, _fields

__all__: list[str] = []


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


def _field_counts(
    body: bytes, path: Path, first_line_no: int
) -> tuple[
    npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.bool_]
]:
    """(starts, ends, fields, ends with a separator) of the body's lines up to its last
    non-blank one: fields counted from the commas, a trailing ``,`` or ``, `` no field."""
    starts, ends = _line_bounds(body)
    arr = np.frombuffer(body, dtype=np.uint8)
    # Commas per line in one pass: the sum from a line's start to the next line's start
    # (its newline is no comma; the starts strictly increase and lie inside the body).
    comma = (arr == 44).view(np.uint8)
    n_commas = (
        np.add.reduceat(comma, starts, dtype=np.int64) if starts.size else np.zeros(0, np.int64)
    )
    # Trailing blank lines at the end are harmless; strip them.
    nonblank = np.flatnonzero(ends > starts)
    if nonblank.size == 0:
        raise InputFormatError(path, first_line_no, "no data rows after the header")
    last = int(nonblank[-1])
    starts, ends, n_commas = starts[: last + 1], ends[: last + 1], n_commas[: last + 1]
    ends_with_comma = np.zeros(len(starts), dtype=bool)
    nz = ends > starts
    tail = arr[np.maximum(ends - 1, 0)]
    tail2 = arr[np.maximum(ends - 2, 0)]
    ends_with_comma[nz] = (tail[nz] == 44) | ((tail[nz] == 32) & (tail2[nz] == 44))
    fields_per_line = n_commas + 1 - ends_with_comma.astype(np.int64)
    return starts, ends, fields_per_line, ends_with_comma


def _check_field_counts(
    headers: list[str],
    path: Path,
    first_line_no: int,
    blank: npt.NDArray[np.bool_],
    fields_per_line: npt.NDArray[np.int64],
    ends_with_comma: npt.NDArray[np.bool_],
) -> bool:
    """Raise ``FILE:LINE`` at the first line without the header's field count; whether
    the final line is a cut-off one (fewer fields, or missing the trailing separator
    every other line has), which is dropped rather than refused."""
    n_fields = len(headers)
    bad = blank | (fields_per_line != n_fields)
    truncated_final = False
    lost_tail = len(ends_with_comma) > 1 and ends_with_comma[:-1].all() and not ends_with_comma[-1]
    if (bad[-1] or lost_tail) and fields_per_line[-1] <= n_fields:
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
    return truncated_final


def _parse_checked(
    body: bytes, headers: list[str], path: Path, first_line_no: int
) -> tuple[pl.DataFrame, bytes, int, int | None]:
    """The rows of any export, every line checked (field count, numbers); the first
    bad line is the error, naming it. A cut-off final line is dropped.

    Returns:
        (rows with ``headers`` columns, the body they came from, lines, the 1-based
        file line of the cut-off final line dropped or None).
    """
    starts, ends, fields_per_line, ends_with_comma = _field_counts(body, path, first_line_no)
    blank = ends == starts
    truncated_final = _check_field_counts(
        headers, path, first_line_no, blank, fields_per_line, ends_with_comma
    )
    n_lines = len(starts)
    cut: int | None = None
    if truncated_final:
        cut = first_line_no + n_lines - 1
        n_lines -= 1
        if n_lines == 0:
            raise InputFormatError(path, first_line_no, "no complete data rows after the header")
        body = body[: int(ends[n_lines - 1])]
    else:
        body = body[: int(ends[-1])]
    trail = bool(ends_with_comma[:n_lines].any())
    df = _read_checked_rows(body, headers, trail, path, first_line_no, starts, ends)
    return df, body, n_lines, cut


def _read_checked_rows(
    body: bytes,
    headers: list[str],
    trail: bool,
    path: Path,
    first_line_no: int,
    starts: npt.NDArray[np.int64],
    ends: npt.NDArray[np.int64],
) -> pl.DataFrame:
    """The rows of a body whose field counts are checked; raise ``FILE:LINE`` at the
    first row with a field that is no number (``starts``, ``ends``: its lines)."""
    schema = _row_schema(headers, trail)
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
    return df
