"""NMEA 0183 sentences interleaved with GREIS messages (a receiver logging both on one port).

Their bytes are text, never a message: no header starting inside one is framed, and
the report counts them as skipped text.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["Sentences", "inside_sentences", "nmea_sentences"]

# $, an address, fields of printable text without $ or *, then *hh.
_SENTENCE = re.compile(
    rb"\$[A-Z][A-Z0-9]{1,5},[\x20-\x23\x25-\x29\x2b-\x7e]{0,250}\*[0-9A-Fa-f]{2}"
)


@dataclass(frozen=True)
class Sentences:
    """NMEA sentences of a log: ``[start, end)`` byte spans, in stream order."""

    start: npt.NDArray[np.int64]
    end: npt.NDArray[np.int64]

    def address(self, d: npt.NDArray[np.uint8], i: int) -> str:
        """The address field of sentence ``i`` (talker and kind, e.g. ``GNGGA``)."""
        s = int(self.start[i]) + 1
        comma = bytes(d[s : s + 7]).find(b",")
        return bytes(d[s : s + comma]).decode("ascii")


def nmea_sentences(d: npt.NDArray[np.uint8]) -> Sentences:
    """The NMEA sentences (``$ADDR,...*hh`` ending a line or the log) in ``d``."""
    spans = np.asarray([m.span() for m in _SENTENCE.finditer(d.data)], dtype=np.int64)
    if spans.size == 0:
        return Sentences(np.zeros(0, np.int64), np.zeros(0, np.int64))
    start, end = spans[:, 0], spans[:, 1]
    at_end = end == d.size
    follow = d[np.minimum(end, d.size - 1)]
    line_end = at_end | (follow == 10) | (follow == 13)
    return Sentences(start[line_end], end[line_end])


def inside_sentences(sentences: Sentences, pos: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
    """Which offsets lie inside an NMEA sentence (after its ``$``)."""
    if sentences.start.size == 0:
        return np.zeros(pos.size, dtype=bool)
    k = np.searchsorted(sentences.start, pos, side="right") - 1
    inside: npt.NDArray[np.bool_] = (k >= 0) & (pos < sentences.end[np.maximum(k, 0)])
    return inside
