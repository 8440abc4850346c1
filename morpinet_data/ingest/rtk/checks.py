"""Rules shared by the RTK log readers: the height range of a fix and one fix per epoch."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import polars as pl

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.rtk.fixes import RtkIngestReport

__all__ = ["HEIGHT_RANGE_M", "FixPosition", "drop_repeated_epochs"]

HEIGHT_RANGE_M = (-1000.0, 10000.0)  # ellipsoidal / MSL height of a ground robot, m

# Where a fix is in its log: the ``line`` column (text logs) or the ``offset`` column
# (byte offset, binary logs).
FixPosition = Literal["line", "offset"]

_VALUES = ["utc_ns", "latitude_deg", "longitude_deg", "height_m", "quality_code", "satellites"]


def drop_repeated_epochs(
    path: Path,
    data: pl.DataFrame,
    report: RtkIngestReport,
    what: str,
    position: FixPosition = "line",
) -> pl.DataFrame:
    """Duplicates, handled as the DOT CSV reader does: an epoch written twice with
    identical values is dropped (counted in a warning); two different fixes for one
    epoch are an error naming both positions (lines, or byte offsets). ``data`` is
    sorted by ``utc_ns``."""
    same = data.select(pl.struct(_VALUES).is_first_distinct()).to_series().to_numpy()
    n = int((~same).sum())
    if n:
        data = data.filter(pl.Series(same))
        report.warnings.append(
            f"dropped {n} repeated {what}(s) (the same epoch written twice with identical values)"
        )
    dup = data["utc_ns"].is_duplicated().to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        j = int(np.flatnonzero(dup & (data["utc_ns"].to_numpy() == data["utc_ns"][i]))[1])
        a, b = int(data[position][i]), int(data[position][j])
        first, second = min(a, b), max(a, b)
        tail = "; expected one fix per epoch"
        if position == "line":
            msg = f"a second, different {what} for the epoch of line {first}{tail}"
            raise InputFormatError(path, second, msg)
        msg = f"byte {second}: a second, different {what} for the epoch of byte {first}{tail}"
        raise InputFormatError(path, None, msg)
    return data
