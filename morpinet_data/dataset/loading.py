"""Loading a dataset folder's windows as tensors (:func:`load_split`).

Reads ``windows/*.parquet`` of a folder :func:`morpinet_data.dataset.windows.build_dataset`
wrote, filtered by split, recording and the cleaning flags (``flags == 0``: the clean
set), into one :class:`SplitTensors` without a copy through Python lists.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from morpinet_data.dataset.window_format import WINDOW_SCHEMA
from morpinet_data.errors import InputFormatError

__all__ = ["SplitTensors", "load_split"]


@dataclass(frozen=True)
class SplitTensors:
    """One split's windows as tensors (no copy through Python lists).

    Attributes:
        x: float32 (N, 6, 24): accel m/s^2 then gyro rad/s, body frame.
        dist_m: float32 (N,) GT distance.
        heading_rad: float64 (N,) GT heading (from East toward North).
        recording, imu: (N,) numpy string arrays.
        window, start_epoch: (N,) int32.
    """

    x: Any
    dist_m: Any
    heading_rad: npt.NDArray[np.float64]
    recording: npt.NDArray[np.str_]
    imu: npt.NDArray[np.str_]
    window: npt.NDArray[np.int32]
    start_epoch: npt.NDArray[np.int32]


def _bad_window_file(root: Path, exc: BaseException) -> InputFormatError:
    """The window Parquet file of ``root`` that cannot be read (or the folder)."""
    detail = " ".join(str(exc).split())[:160]
    for f in sorted(root.glob("*.parquet")):
        try:
            schema = pq.read_schema(f)
            pq.read_metadata(f)
        except Exception as e:  # a parser's failure on a corrupt file
            what = " ".join(str(e).split())[:160]
            return InputFormatError(f, None, f"not a readable Parquet window file ({what})")
        if not schema.equals(WINDOW_SCHEMA, check_metadata=False):
            return InputFormatError(
                f, None, "Parquet columns differ from the window schema (not written by windows)"
            )
    return InputFormatError(root, None, f"window files cannot be read ({detail})")


def load_split(
    dataset_dir: Path,
    split: str | Sequence[str],
    recordings: Sequence[str] | None = None,
    clean: bool = True,
) -> SplitTensors:
    """Load windows of ``split`` from a dataset directory as torch tensors.

    Args:
        dataset_dir: ``build/datasets/<pipeline>`` (with ``windows/`` and ``dataset.json``).
        split: a split name or several.
        recordings: only these recordings (default: all of the split).
        clean: only windows with ``flags == 0``.

    Raises:
        InputFormatError: no such dataset or it has no windows for the request.
    """
    import pyarrow.dataset as pads  # imports pandas (0.3 s): only where windows are loaded
    import torch

    root = Path(dataset_dir) / "windows"
    if not root.is_dir():
        raise InputFormatError(dataset_dir, None, "no windows/ folder: not a dataset directory")
    splits = [split] if isinstance(split, str) else list(split)
    flt = pads.field("split").isin(splits)
    if recordings is not None:
        flt = flt & pads.field("recording").isin(list(recordings))
    flt_all = flt
    if clean:
        flt = flt & (pads.field("flags") == 0)
    try:
        table = pads.dataset(root, format="parquet", schema=WINDOW_SCHEMA).to_table(filter=flt)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise _bad_window_file(root, exc) from None
    if table.num_rows == 0:
        which = f" of recording(s) {', '.join(recordings)}" if recordings is not None else ""
        flagged = (
            pads.dataset(root, format="parquet", schema=WINDOW_SCHEMA).count_rows(filter=flt_all)
            if clean
            else 0
        )
        if flagged:
            why = f"all {flagged} (a row per IMU) are flagged by the cleaning (flags != 0)"
        elif recordings is not None:
            why = "the dataset has none of them in that split"
        else:
            why = f"the pipeline needs recordings with split: {splits[0]}"
        raise InputFormatError(
            dataset_dir, None, f"no windows{which} in split {' or '.join(splits)}: {why}"
        )
    samples = table.column("samples").combine_chunks()
    # One memcpy from the Arrow buffer (read-only) into a writable tensor.
    flat = np.array(samples.values.to_numpy(zero_copy_only=True))
    x = torch.from_numpy(flat.reshape(-1, 6, 24))
    return SplitTensors(
        x=x,
        dist_m=torch.from_numpy(table.column("dist_m").to_numpy().astype(np.float32)),
        heading_rad=table.column("heading_rad").to_numpy(),
        recording=table.column("recording").to_numpy(zero_copy_only=False).astype(str),
        imu=table.column("imu").to_numpy(zero_copy_only=False).astype(str),
        window=table.column("window").to_numpy(),
        start_epoch=table.column("start_epoch").to_numpy(),
    )
