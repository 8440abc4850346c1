"""Epochs of a GREIS log (``[~~]`` ... ``[::]``) and the decoded message bodies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.rtk.greis.framing import Framing
from morpinet_data.ingest.rtk.greis.messages import (
    ET,
    GT,
    HEADER,
    LAYOUT,
    PG,
    PV,
    RT,
    Decoded,
    Records,
    layout_dtype,
)
from morpinet_data.ingest.rtk.greis.report import GreisIngestReport

__all__ = ["decode", "epochs", "first_per_epoch"]


def epochs(fr: Framing, path: Path, report: GreisIngestReport) -> tuple[npt.NDArray[np.int64], int]:
    """Epoch index of every message (-1 before the first epoch) and the epoch count.

    An epoch starts at ``[~~]`` (or at ``[GT]`` in a log without ``[~~]``) and ends
    at its ``[::]``: messages after an epoch's end and before the next start (the
    start was lost) belong to no epoch (-1), so they never borrow another epoch's time.
    """
    starter = RT if bool((fr.code == RT).any()) else GT
    is_start = fr.code == starter
    if not is_start.any():
        raise InputFormatError(
            path, None, "byte 0: no receiver time [~~] nor GPS time [GT] message: cannot date fixes"
        )
    epoch, closed = _open_epochs(fr.code, is_start)
    split = _merged_epoch_starts(fr.code, epoch, closed)
    if split.size:
        # A second [GT]/[PV]/[PG] inside one epoch: the next epoch's start was lost.
        report.warnings.append(
            f"{split.size} epochs began without [~~] (lost): their fixes need their own [GT]"
        )
        is_start = is_start.copy()
        is_start[split] = True
        epoch, closed = _open_epochs(fr.code, is_start)
    epoch = np.where(closed | (epoch < 0), -1, epoch)
    return epoch, int(is_start.sum())


def _open_epochs(
    code: npt.NDArray[np.int64], is_start: npt.NDArray[np.bool_]
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """Epoch number of every message (from the starts) and whether its epoch has ended."""
    epoch = (np.cumsum(is_start) - 1).astype(np.int64)
    is_end = code == ET
    ends = np.cumsum(is_end)
    ends_at_start = ends[np.flatnonzero(is_start)]
    closed = (ends - is_end) - ends_at_start[np.maximum(epoch, 0)] > 0
    return epoch, np.asarray(closed | (epoch < 0), dtype=bool)


def _merged_epoch_starts(
    code: npt.NDArray[np.int64], epoch: npt.NDArray[np.int64], closed: npt.NDArray[np.bool_]
) -> npt.NDArray[np.int64]:
    """Messages that begin an epoch whose [~~] was lost: a repeated [GT]/[PV]/[PG].

    Only epochs holding a repeat are walked (damaged logs), message by message.
    """
    key = np.isin(code, [GT, PV, PG]) & ~closed
    repeats = []
    for c in (GT, PV, PG):
        e = epoch[np.flatnonzero((code == c) & ~closed)]
        repeats.append(e[1:][e[1:] == e[:-1]])
    bad = np.unique(np.concatenate(repeats))
    out: list[int] = []
    codes = code.tolist()
    for e in bad.tolist():
        lo, hi = np.searchsorted(epoch, [e, e + 1])
        seen: set[int] = set()
        for m in range(int(lo), int(hi)):
            if not key[m]:
                continue
            if codes[m] in seen:
                out.append(m)
                seen = set()
            seen.add(codes[m])
    return np.asarray(out, dtype=np.int64)


def decode(d: npt.NDArray[np.uint8], fr: Framing, big_endian: bool) -> Decoded:
    """Every decoded message kind of the log: (message indices, structured records).

    Framing accepts these ids at their layout's length only, so every body holds the
    layout (a longer ``[DP]`` of current firmware: its known prefix is read).
    """
    return {c: _bodies(d, fr, c, big_endian) for c in LAYOUT}


def _bodies(
    d: npt.NDArray[np.uint8], fr: Framing, code: int, big_endian: bool
) -> tuple[npt.NDArray[np.int64], Records]:
    """(message indices, structured records) of every message ``code``."""
    dtype = layout_dtype(LAYOUT[code], big_endian)
    idx = np.flatnonzero(fr.code == code)
    gathered = d[fr.start[idx, None] + HEADER + np.arange(dtype.itemsize)]
    return idx, np.ascontiguousarray(gathered).view(dtype).ravel()


def first_per_epoch(
    epoch: npt.NDArray[np.int64], idx: npt.NDArray[np.int64], n_epochs: int
) -> npt.NDArray[np.int64]:
    """Per epoch, the position in ``idx`` of its first message (-1 when none).

    Epoch numbers never decrease along the stream (-1 aside), so the first message
    of an epoch is where the number changes.
    """
    out = np.full(n_epochs, -1, dtype=np.int64)
    ep = epoch[idx]
    where = np.flatnonzero(ep >= 0)
    e = ep[where]
    first = np.concatenate([[True], e[1:] != e[:-1]]) if e.size else np.zeros(0, bool)
    out[e[first]] = where[first]
    return out
