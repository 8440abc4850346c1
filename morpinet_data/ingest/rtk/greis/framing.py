"""Framing of a GREIS stream: where each message starts, its length and id.

A message is accepted only when all of these hold: a known id with a length that
id can have (:func:`~morpinet_data.ingest.rtk.greis.messages.plausible_length`), a
header that does not start inside an interleaved NMEA sentence, its check (8-bit
checksum, ``@HH``, ``[MF]`` digits, or printable text for ``[JP]``/``[RE]``/``[ER]``),
and confirmation by a neighbour (see :func:`frame_messages`). Everything is
column-wise: checksums of every candidate header from four prefix-XOR tables;
Python runs only over the chain of message starts when the stream is damaged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from morpinet_data.ingest.rtk.greis.gaps import account_gaps
from morpinet_data.ingest.rtk.greis.messages import (
    CLASS,
    CRC16,
    ER,
    EXACT_LENGTH,
    EXACT_LENGTH_OLD,
    HEADER,
    HEXVAL,
    JP,
    MF,
    PRINTABLE,
    RE,
    ROT,
    plausible_length,
)
from morpinet_data.ingest.rtk.greis.report import GreisIngestReport
from morpinet_data.ingest.rtk.greis.text import Sentences, inside_sentences, nmea_sentences

__all__ = ["Framing", "frame_messages", "skip_separators"]

Offsets = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Framing:
    """Messages that passed their check, in stream order (arrays of equal length)."""

    start: Offsets  # byte offset of the first id character
    length: Offsets  # body length (checksum included)
    code: Offsets  # (id[0] << 8) | id[1]


def _xor_scan(a: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """Inclusive prefix xor of bytes, eight at a time (a word-parallel scan)."""
    n = a.size
    pad = np.zeros(-n % 8 + n, dtype=np.uint8)
    pad[:n] = a
    w = pad.view("<u8").copy()
    w ^= w << np.uint64(8)
    w ^= w << np.uint64(16)
    w ^= w << np.uint64(32)
    total = (w >> np.uint64(56)).astype(np.uint8)
    carry = np.concatenate([[0], np.bitwise_xor.accumulate(total)[:-1]]).astype(np.uint64)
    w ^= carry * np.uint64(0x0101010101010101)
    out: npt.NDArray[np.uint8] = w.view(np.uint8)[:n]
    return out


def _prefix_xor(d: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """``T[j]`` = xor over ``k < j`` of ``rot^(-k mod 4)(d[k])`` (length n + 1).

    Rotation distributes over xor, so the checksum of ``d[a:e]`` (byte ``k``
    rotated ``e - k`` times, then nothing more) is ``rot^(e mod 4)(T[e] ^ T[a])``.
    """
    rotated = d.copy()
    for k in (1, 2, 3):
        rotated[k::4] = ROT[(4 - k) % 4][d[k::4]]
    out = np.zeros(d.size + 1, dtype=np.uint8)
    out[1:] = _xor_scan(rotated)
    return out


def _cs(table: npt.NDArray[np.uint8], a: Offsets, e: Offsets) -> npt.NDArray[np.uint8]:
    out: npt.NDArray[np.uint8] = ROT[e % 4, table[e] ^ table[a]]
    return out


def _headers(d: npt.NDArray[np.uint8], sentences: Sentences) -> tuple[Offsets, Offsets]:
    """Offsets whose 5 bytes read as the header of a known id with a plausible length
    (outside NMEA sentences), and the body lengths."""
    if d.size < HEADER + 1:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    c = CLASS[d]  # bit 0: id character, bit 1: upper-case hex digit
    hexes = c[2:-2] & c[3:-1] & c[4:]
    ok = (c[:-4] & c[1:-3] & (hexes >> 1)).view(bool)
    pos = np.flatnonzero(ok).astype(np.int64)
    hv = HEXVAL.astype(np.int64)
    length = hv[d[pos + 2]] * 256 + hv[d[pos + 3]] * 16 + hv[d[pos + 4]]
    code = (d[pos].astype(np.int64) << 8) | d[pos + 1]
    keep = plausible_length(code, length) & ~inside_sentences(sentences, pos)
    return pos[keep], length[keep]


def _candidates(headers: tuple[Offsets, Offsets], n: int) -> tuple[Offsets, Offsets]:
    """The headers whose body ends inside the data."""
    pos, length = headers
    keep = pos + HEADER + length <= n
    return pos[keep], length[keep]


def _checked(d: npt.NDArray[np.uint8], pos: Offsets, length: Offsets) -> npt.NDArray[np.bool_]:
    """Which candidate messages pass their check (binary, ``@HH`` text, ``[MF]``, none)."""
    table = _prefix_xor(d)
    end = pos + HEADER + length
    code = (d[pos].astype(np.int64) << 8) | d[pos + 1]
    ok: npt.NDArray[np.bool_] = np.asarray(_cs(table, pos, end - 1) == d[end - 1], dtype=bool)
    hexpair = HEXVAL[d[end - 2]].astype(np.int64) * 16 + HEXVAL[d[end - 1]]
    has_pair = (length >= 2) & (HEXVAL[d[end - 2]] >= 0) & (HEXVAL[d[end - 1]] >= 0)
    text = has_pair & (length >= 3) & (d[end - 3] == ord("@"))
    ok |= text & (_cs(table, pos, end - 2) == hexpair)
    ok |= (code == MF) & has_pair & (_cs(table, pos, end - 2) == hexpair)
    free = np.flatnonzero((code == JP) | (code == RE) | (code == ER))
    for i in free.tolist():  # a few header and reply messages per log
        ok[i] = bool(PRINTABLE[d[pos[i] + HEADER : end[i]]].all())
    return ok


def frame_messages(d: npt.NDArray[np.uint8], report: GreisIngestReport | None) -> Framing:
    """Walk the message chain from the start, re-synchronising after damage.

    A message that passes its check is kept only when it is confirmed by its
    neighbours: the next message (or the end of the log) starts right after it, or
    it starts right after another one, or it is a decoded message of its exact
    layout length. A random header with a lucky checksum inside garbage (1 in 256)
    is thereby not taken for a message. The bytes between the messages are
    accounted in ``report``; ``None`` skips that (the format sniff).
    """
    n = d.size
    sentences = nmea_sentences(d)
    headers = _headers(d, sentences)
    pos, length = _candidates(headers, n)
    code = (d[pos].astype(np.int64) << 8) | d[pos + 1]
    ok = _checked(d, pos, length)
    sep = (d == 10) | (d == 13)
    after = skip_separators(sep, pos + HEADER + length)
    text_after = skip_separators(sep, sentences.end)
    keep = ok & _confirmed(pos, after, ok, code, length, (sentences.start, text_after), n)
    vpos, vlen = pos[keep], length[keep]
    vend = vpos + HEADER + vlen
    nxt = np.searchsorted(vpos, vend)  # index of the first kept message at or after the end
    if vpos.size and bool(np.all(nxt[:-1] == np.arange(1, vpos.size))):
        chain = np.arange(vpos.size)
    else:
        chain = _walk(nxt, vpos.size)
    start, blen = vpos[chain], vlen[chain]
    if report is not None:
        account_gaps(d, start, start + HEADER + blen, sep, headers, sentences, report)
    scode = (d[start].astype(np.int64) << 8) | d[start + 1]
    return Framing(start=start, length=blen, code=scode)


def _confirmed(
    pos: Offsets,
    after: Offsets,
    ok: npt.NDArray[np.bool_],
    code: Offsets,
    length: Offsets,
    text: tuple[Offsets, Offsets],
    n: int,
) -> npt.NDArray[np.bool_]:
    """Which candidates a neighbour confirms (``after``: the next non-separator offset).

    A neighbour is a checked message or an NMEA sentence (``text``: where the sentences
    start, and the first offset after each that is not a separator). A CRC-16 message,
    unchecked here, counts as checked where the chain confirms it.
    """
    text_start, text_after = text
    mark = np.zeros(n + 1, dtype=bool)
    mark[pos[ok]] = True
    mark[text_start] = True
    fwd = (after == n) | mark[after]
    mark[:] = False
    mark[after[ok]] = True
    mark[text_after] = True
    back = mark[pos]
    # A decoded message with its exact layout length needs no neighbour to confirm it.
    exact = np.zeros(pos.size, dtype=bool)
    for table in (EXACT_LENGTH, EXACT_LENGTH_OLD):
        for c, size in table.items():
            exact |= (code == c) & (length == size)
    keep: npt.NDArray[np.bool_] = ok & (fwd | back | exact)
    crc = (code == CRC16[0]) | (code == CRC16[1])
    if crc.any():
        mark[:] = False
        mark[pos[keep]] = True
        keep |= crc & ~ok & ((after == n) | mark[after])
    return keep


def skip_separators(sep: npt.NDArray[np.bool_], at: Offsets) -> Offsets:
    """The first offset at or after each ``at`` that is not CR/LF (``n`` past the end)."""
    n = sep.size
    padded = np.concatenate([sep, [False]])
    out = at.copy()
    for _ in range(2):  # CR, LF, CR LF: the usual separators
        out += padded[out]
    more = np.flatnonzero(padded[out])
    if more.size:
        nonsep = np.flatnonzero(~sep)
        k = np.searchsorted(nonsep, out[more])
        out[more] = np.where(k < nonsep.size, nonsep[np.minimum(k, nonsep.size - 1)], n)
    return out


def _walk(nxt: Offsets, count: int) -> Offsets:
    """Indices of the messages reached by following ends from the first checked message."""
    out: list[int] = []
    jumps = nxt.tolist()
    i = 0
    while i < count:
        out.append(i)
        i = jumps[i]
    return np.asarray(out, dtype=np.int64)
