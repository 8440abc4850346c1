"""The bytes between framed GREIS messages, accounted: text, unframed messages, damage.

A gap holds, in this order of precedence: NMEA sentences (skipped text), a run of
checked messages that exactly fills what is left (an id that is no standard GREIS
message, or a standard id with a length it cannot have: counted, never framed),
else damage: messages that fail their check, a cut-off final message, and garbage.
Python steps only over the gaps, and inside them over the header-shaped offsets.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from morpinet_data.ingest.rtk.greis.messages import (
    CLASS,
    HEADER,
    HEXVAL,
    greis_checksum,
    id_text,
    is_known_id,
)
from morpinet_data.ingest.rtk.greis.report import GreisIngestReport
from morpinet_data.ingest.rtk.greis.text import Sentences

__all__ = ["account_gaps"]

Offsets = npt.NDArray[np.int64]


def account_gaps(
    d: npt.NDArray[np.uint8],
    start: Offsets,
    end: Offsets,
    sep: npt.NDArray[np.bool_],
    headers: tuple[Offsets, Offsets],
    sentences: Sentences,
    report: GreisIngestReport,
) -> None:
    """Count skipped bytes, text, checksum failures and a truncated last message between
    the messages ``[start, end)``; ``headers``: the plausible headers of the log."""
    n = d.size
    a = np.concatenate([[0], end])
    b = np.concatenate([start, [n]])
    width = b - a
    # Gaps of one or two separators (CR, LF, CR LF) are the normal case.
    clean = (width == 0) | ((width == 1) & sep[np.minimum(a, n - 1)])
    clean |= (width == 2) & sep[np.minimum(a, n - 1)] & sep[np.minimum(a + 1, n - 1)]
    hpos, hlen = headers
    hend = hpos + HEADER + hlen
    for g in np.flatnonzero(~clean).tolist():
        ga, gb = int(a[g]), int(b[g])
        if sep[ga:gb].all():
            continue
        for pa, pb in _without_text(d, ga, gb, sep, sentences, report):
            if not _unframed_messages(d, pa, pb, sep, report):
                _scan_gap(d, pa, pb, sep, hpos, hend, report)


def _without_text(
    d: npt.NDArray[np.uint8],
    a: int,
    b: int,
    sep: npt.NDArray[np.bool_],
    sentences: Sentences,
    report: GreisIngestReport,
) -> list[tuple[int, int]]:
    """The pieces of the gap ``[a, b)`` around its NMEA sentences (each counted as text),
    those that are not separators alone."""
    lo, hi = np.searchsorted(sentences.start, [a, b])
    pieces, p = [], a
    for i in range(int(lo), int(hi)):
        s, e = int(sentences.start[i]), int(sentences.end[i])
        if e > b:
            break
        address = sentences.address(d, i)
        report.text_sentences[address] = report.text_sentences.get(address, 0) + 1
        report.skipped_bytes += e - s
        pieces.append((p, s))
        p = e
    pieces.append((p, b))
    return [(x, y) for x, y in pieces if y > x and not sep[x:y].all()]


def header_shaped(d: npt.NDArray[np.uint8], p: int) -> tuple[int, int] | None:
    """(id, body length) when the 5 bytes at ``p`` read as a header of any id, else None."""
    if p + HEADER > d.size:
        return None
    c = CLASS[d[p : p + HEADER]]
    if not (c[0] & c[1] & 1) or not (c[2] & c[3] & c[4] & 2):
        return None
    length = int(HEXVAL[d[p + 2]]) * 256 + int(HEXVAL[d[p + 3]]) * 16 + int(HEXVAL[d[p + 4]])
    return (int(d[p]) << 8) | int(d[p + 1]), length


def _passes_check(message: bytes) -> bool:
    """A binary message's 8-bit checksum, or a text message's ``@HH``, holds."""
    if greis_checksum(message[:-1]) == message[-1]:
        return True
    tail = message[-3:]
    return (
        len(message) >= HEADER + 3
        and tail[:1] == b"@"
        and all(HEXVAL[x] >= 0 for x in tail[1:])
        and greis_checksum(message[:-2]) == int(tail[1:], 16)
    )


def _unframed_messages(
    d: npt.NDArray[np.uint8], a: int, b: int, sep: npt.NDArray[np.bool_], report: GreisIngestReport
) -> bool:
    """Whether ``[a, b)`` is exactly a run of checked messages (separators between them)
    that framing refused; counted as unknown ids or wrong lengths when it is."""
    found: list[tuple[int, int]] = []
    p = a
    while p < b and sep[p]:
        p += 1
    while p < b:
        shaped = header_shaped(d, p)
        if shaped is None or shaped[1] < 1 or p + HEADER + shaped[1] > b:
            return False
        e = p + HEADER + shaped[1]
        if not _passes_check(bytes(d[p:e])):
            return False
        found.append(shaped)
        p = e
        while p < b and sep[p]:
            p += 1
    for code, _ in found:
        table = report.wrong_length if is_known_id(code) else report.unknown_messages
        table[id_text(code)] = table.get(id_text(code), 0) + 1
    return bool(found)


def _scan_gap(
    d: npt.NDArray[np.uint8],
    a: int,
    b: int,
    sep: npt.NDArray[np.bool_],
    hpos: Offsets,
    hend: Offsets,
    report: GreisIngestReport,
) -> None:
    """Classify the bytes of one damaged gap: messages with a failed check, a cut-off end,
    garbage.

    Python steps only over the plausible header offsets inside the gap; the garbage
    between them is counted with one slice each.
    """
    n = d.size
    i = int(np.searchsorted(hpos, a))
    p, in_garbage = a, False
    while p < b:
        while i < hpos.size and hpos[i] < p:
            i += 1
        q = int(hpos[i]) if i < hpos.size and hpos[i] < b else b
        junk = np.flatnonzero(~sep[p:q])
        if junk.size:
            if not in_garbage:
                report.damaged(p + int(junk[0]))
            report.skipped_bytes += int(junk.size)
            in_garbage = True
        if q >= b:
            if b == n and junk.size:  # the log may end inside the 5 bytes of a header
                for t in range(max(p, n - HEADER + 1), n):
                    if not sep[t] and _header_prefix(d, t):
                        report.truncated_final_message = t
                        break
            return
        e = int(hend[i])
        if e <= b:  # a whole message that failed its check
            report.bad_checksum += 1
            if len(report.bad_checksum_offsets) < 20:
                report.bad_checksum_offsets.append(q)
            p, in_garbage = e, False
            continue
        if b == n and e > n:  # the log ends inside this message
            report.truncated_final_message = q
            report.skipped_bytes += int((~sep[q:n]).sum())
            return
        # A header whose length runs over the next message: its first byte is garbage.
        if not in_garbage:
            report.damaged(q)
        report.skipped_bytes += 1
        p, in_garbage = q + 1, True


def _header_prefix(d: npt.NDArray[np.uint8], p: int) -> bool:
    """The bytes from ``p`` to the end could begin a header of a known id (a cut inside
    the 5 header bytes)."""
    tail = d[p:]
    if tail.size >= HEADER or tail.size == 0:
        return False
    if not ((tail[:2] >= 0x30) & (tail[:2] <= 0x7E)).all():
        return False
    if tail.size >= 2 and not is_known_id((int(tail[0]) << 8) | int(tail[1])):
        return False
    return bool((HEXVAL[tail[2:]] >= 0).all())
