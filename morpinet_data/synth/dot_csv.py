"""Writer of Movella DOT CSV exports, the counterpart of :mod:`morpinet_data.ingest.dot_csv`."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from morpinet_data.core.atomic import atomic_output

__all__ = ["write_dot_csv"]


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
