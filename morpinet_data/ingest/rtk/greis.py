"""Javad GREIS receiver logs (``.jps``): the RTK receiver's native message stream.

Framing (public GREIS Reference Guide, "Standard Message Stream"; checked against
gpsd ``drivers/driver_greis.c`` + ``gpsd/packet.c`` and RTKLIB ``src/rcv/javad.c``):

* a standard message is ``I I H H H body``: a two-character id (``0x30``-``0x7E``),
  the body length as three upper-case hexadecimal digits, then the body;
  carriage returns and line feeds between messages are separators;
* binary messages end in the 8-bit GREIS checksum: over the id, the length
  digits and the body but its last byte, ``cs = rotl2(cs) ^ byte`` from 0, then one
  more ``rotl2`` (rotate left by two bits). ``[MF]`` (``MF009JP010109F``) carries
  the same checksum as two hex digits, text messages (``[PM]`` ...) as ``@HH``;
  the replies ``[RE]``/``[ER]`` and the file id ``[JP]`` have none (accepted when
  their body is printable text);
* a message that fails its check, and bytes that belong to no message, are skipped;
  reading re-synchronises on the next message that passes (counted in the report).

Decoded messages (little-endian by default; ``[MF]`` order ``1`` = big-endian;
layouts as in the guide, a longer body is accepted, its known prefix read):

=========  ===========================================================================
``[~~]``   receiver time: u4 tod (ms of day, receiver time scale); starts an epoch
``[::]``   epoch time: u4 tod (ms), ends the epoch (must equal the epoch's ``[~~]``)
``[RD]``   receiver date: u2 year, u1 month, u1 day, u1 base (0 GPS, 1 UTC(USNO),
           2 GLONASS, 3 UTC(SU), 4 Galileo)
``[GT]``   GPS time: u4 tow (ms), u2 week (modulo 1024 in old firmware: resolved
           with ``[RD]``, else with today's date)
``[UO]``   GPS-UTC: f8 a0, f4 a1, u4 tot, u2 wnt, i1 dtls, u1 dn, u2 wnlsf, i1 dtlsf
``[PV]``   f8 x, y, z (ECEF m), f4 pSigma (SEP m), f4 vx, vy, vz, vSigma, u1 solType
``[PG]``   f8 lat, lon (rad; values beyond pi/2, pi are read as degrees), alt (m, ellipsoid),
           f4 pSigma, u1 solType
``[SG]``   f4 hpos, vpos (RMS m), hvel, vvel, u1 solType
``[DP]``   f4 hdop, vdop, tdop, u1 solType (f4 edop in current firmware)
``[SI]``   satellite indices (one byte each): the number of satellites tracked
=========  ===========================================================================

A fix is an epoch (``[~~]`` ... ``[::]``) with a ``[PV]`` (else ``[PG]``) whose
solution type is not 0. Time: the epoch's ``[GT]`` (GPS time) minus the leap
seconds of ``[UO]`` (the project's leap table when the log has none, said in the
time source); epochs without ``[GT]`` are timed by ``[~~]`` on the nearest ``[GT]``'s
day (or the ``[RD]`` date). Position: ``[PV]`` ECEF to WGS84 with pymap3d (``[PG]``
only when there is no ``[PV]``). Solution types: 0 none, 1 stand-alone (single),
2 code differential (dgps), 3 RTK float, 4 RTK fixed, 5 SBAS differential (dgps);
the raw code is kept. Sigmas (1-sigma, m): ``[SG]`` (east = north = hpos/sqrt 2,
up = vpos), else ``[PV]`` pSigma/1.5382 on each axis (SEP of an isotropic normal).
Time jumps (backwards, or gaps over 10 periods), ``[JP]`` headers inside the log
(restarted logging) and ``[RE]`` replies are reported as discontinuities; fixes on
both sides are kept.

Everything is column-wise: checksums of every candidate header from four prefix-XOR
tables, fields gathered with structured dtypes; Python runs only over the chain of
message starts when the stream is damaged, and over the damaged gaps.
:func:`write_greis` is the matching writer (used to rebuild logs and in tests).
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import polars as pl
import pymap3d

from morpinet_data.core.atomic import atomic_output
from morpinet_data.core.timebase import (
    GPS_EPOCH_UTC_NS,
    NS_PER_S,
    gpst_ns_to_utc_ns,
    utc_ns_to_gpst_ns,
)
from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.rtk import FIXES_SCHEMA, FixQuality, RtkFixes, RtkIngestReport

__all__ = [
    "GREIS_QUALITY",
    "GreisIngestReport",
    "greis_checksum",
    "looks_like_greis",
    "read_greis",
    "write_greis",
]

GREIS_QUALITY: dict[int, FixQuality] = {
    0: FixQuality.NONE,
    1: FixQuality.SINGLE,
    2: FixQuality.DGPS,
    3: FixQuality.FLOAT,
    4: FixQuality.FIXED,
    5: FixQuality.DGPS,
}
_QUALITY_NAMES = np.array(
    [GREIS_QUALITY.get(c, FixQuality.NONE).value for c in range(256)], dtype=object
)
_WEEK_NS = 7 * 86400 * NS_PER_S
_DAY_NS = 86400 * NS_PER_S
_SEP_PER_SIGMA = 1.5382  # spherical error probable of an isotropic 3D normal, in sigmas
_HEADER = 5

# rotl2 applied r times (r = 0..3) to every byte value.
_B = np.arange(256, dtype=np.uint16)
_ROT = np.stack(
    [(((_B << (2 * r)) | (_B >> (8 - 2 * r))) & 0xFF).astype(np.uint8) for r in range(4)]
)
_HEXVAL = np.full(256, -1, dtype=np.int16)
_HEXVAL[np.frombuffer(b"0123456789", np.uint8)] = np.arange(10)
_HEXVAL[np.frombuffer(b"ABCDEF", np.uint8)] = np.arange(10, 16)
_CLASS = np.zeros(256, dtype=np.uint8)
_CLASS[0x30:0x7F] = 1
_CLASS[_HEXVAL >= 0] |= 2
_PRINTABLE = np.zeros(256, dtype=bool)
_PRINTABLE[0x20:0x7F] = True
_PRINTABLE[[9, 10, 13]] = True


def _code(ident: bytes) -> int:
    return (ident[0] << 8) | ident[1]


RT, ET, RD, GT, UO = (_code(x) for x in (b"~~", b"::", b"RD", b"GT", b"UO"))
PV, PG, SG, DP, SI = (_code(x) for x in (b"PV", b"PG", b"SG", b"DP", b"SI"))
JP, MF, RE, ER = (_code(x) for x in (b"JP", b"MF", b"RE", b"ER"))
_CRC16 = (_code(b"rD"), _code(b"rP"))  # CRC-16 messages: accepted when the chain confirms

# Body lengths (checksum included) of the decoded messages as the guide defines them.
_EXACT_LENGTH = {RT: 5, ET: 5, GT: 7, RD: 6, UO: 24, PV: 46, PG: 30, SG: 18, DP: 18}
_EXACT_LENGTH_OLD = {DP: 14}  # [DP] before the edop field was appended

# Standard GREIS ids (Reference Guide message list) that this reader skips on purpose;
# anything else is counted as unknown.
_STANDARD_IDS = (
    "JP MF ~~ :: RD TO DO BP GT GO NT NO EO WO QO CO Io UO WU EU NU QU CU IU ST PO VE PV "
    "PG VG SG DP SP SV BL PS PT SI AN NN EL AZ TC SS ID GA NA EA WA QA CA IA GE NE EN "
    "WE QE CN IE GD QD gd qd ED cd id LD lD WD IO RE ER PM LH BI SE SM TT OO mp mr MP "
    "HR AR ba bi rD rP rE rM rT rV rG rC rp rr XA XE XS XP mx ms BS RT RM ET MR ma PA "
    "LT DL TR ff ad SF SC SN SB SR IM"
)
_STANDARD = {_code(x.encode()) for x in _STANDARD_IDS.split()}
# Measurement families: R* r* *R *r C* c* P* p* *P *p D* *d E* *E F* (one letter + one of
# the signal codes); checked by pattern.
_SIGNALS = set(b"cC12345l")


def _is_standard(code: int) -> bool:
    if code in _STANDARD:
        return True
    a, b = code >> 8, code & 0xFF
    if a in b"RrCcPpDEF" and b in _SIGNALS:
        return True
    return b in b"RrPpdE" and a in _SIGNALS


def greis_checksum(message: bytes) -> int:
    """The GREIS 8-bit checksum of ``message`` (rotate left 2, xor; one more rotate).

    For a binary message this is computed over everything but its last byte,
    which must equal the result.
    """
    cs = 0
    for b in message:
        cs = (((cs << 2) | (cs >> 6)) & 0xFF) ^ b
    return ((cs << 2) | (cs >> 6)) & 0xFF


@dataclass
class GreisIngestReport(RtkIngestReport):
    """Message accounting of one GREIS log (``lines_read`` counts messages).

    Attributes:
        bytes_read: size of the (decompressed) log.
        skipped_bytes: bytes in no message that passed its check (separators excluded).
        resync_gaps: places where reading re-synchronised.
        first_gap_offset: byte offset of the first skipped byte, or None.
        bad_checksum_offsets: byte offsets of the first checksum failures (max 20).
        truncated_final_message: the log ends inside a message (offset), or None.
        unknown_messages: id -> count of ids that are not standard GREIS messages.
        short_messages: id -> count of decoded ids with a body too short for their layout.
        broken_epochs: ``[::]`` whose time differs from its epoch's ``[~~]``.
        duplicate_epochs: fixes dropped because an earlier one has the same time.
        out_of_range: ``[PV]``/``[PG]`` positions not near the Earth's surface, dropped.
        leap_seconds: GPS - UTC used, and where it came from.
        discontinuities: time jumps, restarted headers and replies, with byte offsets.
    """

    bytes_read: int = 0
    skipped_bytes: int = 0
    resync_gaps: int = 0
    first_gap_offset: int | None = None
    bad_checksum_offsets: list[int] = field(default_factory=list)
    truncated_final_message: int | None = None
    unknown_messages: dict[str, int] = field(default_factory=dict)
    short_messages: dict[str, int] = field(default_factory=dict)
    broken_epochs: int = 0
    duplicate_epochs: int = 0
    out_of_range: int = 0
    leap_seconds: dict[str, Any] = field(default_factory=dict)
    discontinuities: list[dict[str, Any]] = field(default_factory=list)


# ---------------------------------------------------------------------------
# Framing


@dataclass(frozen=True)
class _Framing:
    """Messages that passed their check, in stream order (arrays of equal length)."""

    start: npt.NDArray[np.int64]  # byte offset of the first id character
    length: npt.NDArray[np.int64]  # body length (checksum included)
    code: npt.NDArray[np.int64]  # (id[0] << 8) | id[1]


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
    return w.view(np.uint8)[:n]


def _prefix_xor(d: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """``T[j]`` = xor over ``k < j`` of ``rot^(-k mod 4)(d[k])`` (length n + 1).

    Rotation distributes over xor, so the checksum of ``d[a:e]`` (byte ``k``
    rotated ``e - k`` times, then nothing more) is ``rot^(e mod 4)(T[e] ^ T[a])``.
    """
    rotated = d.copy()
    for k in (1, 2, 3):
        rotated[k::4] = _ROT[(4 - k) % 4][d[k::4]]
    out = np.zeros(d.size + 1, dtype=np.uint8)
    out[1:] = _xor_scan(rotated)
    return out


def _cs(table: npt.NDArray[np.uint8], a: npt.NDArray[np.int64], e: npt.NDArray[np.int64]) -> Any:
    return _ROT[e % 4, table[e] ^ table[a]]


def _headers(d: npt.NDArray[np.uint8]) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Offsets whose 5 bytes read as a header of a non-empty body, and the body lengths."""
    if d.size < _HEADER + 1:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    c = _CLASS[d]  # bit 0: id character, bit 1: upper-case hex digit
    hexes = c[2:-2] & c[3:-1] & c[4:]
    ok = (c[:-4] & c[1:-3] & (hexes >> 1)).view(bool)
    pos = np.flatnonzero(ok).astype(np.int64)
    hv = _HEXVAL.astype(np.int64)
    length = hv[d[pos + 2]] * 256 + hv[d[pos + 3]] * 16 + hv[d[pos + 4]]
    keep = length >= 1
    return pos[keep], length[keep]


def _candidates(
    headers: tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]], n: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """The headers whose body ends inside the data."""
    pos, length = headers
    keep = pos + _HEADER + length <= n
    return pos[keep], length[keep]


def _checked(
    d: npt.NDArray[np.uint8], pos: npt.NDArray[np.int64], length: npt.NDArray[np.int64]
) -> npt.NDArray[np.bool_]:
    """Which candidate messages pass their check (binary, ``@HH`` text, ``[MF]``, none)."""
    table = _prefix_xor(d)
    end = pos + _HEADER + length
    code = (d[pos].astype(np.int64) << 8) | d[pos + 1]
    ok: npt.NDArray[np.bool_] = np.asarray(_cs(table, pos, end - 1) == d[end - 1], dtype=bool)
    hexpair = _HEXVAL[d[end - 2]].astype(np.int64) * 16 + _HEXVAL[d[end - 1]]
    has_pair = (length >= 2) & (_HEXVAL[d[end - 2]] >= 0) & (_HEXVAL[d[end - 1]] >= 0)
    text = has_pair & (length >= 3) & (d[end - 3] == ord("@"))
    ok |= text & (_cs(table, pos, end - 2) == hexpair)
    ok |= (code == MF) & has_pair & (_cs(table, pos, end - 2) == hexpair)
    free = np.flatnonzero((code == JP) | (code == RE) | (code == ER))
    for i in free.tolist():  # a few header and reply messages per log
        ok[i] = bool(_PRINTABLE[d[pos[i] + _HEADER : end[i]]].all())
    return ok


def _frame(d: npt.NDArray[np.uint8], report: GreisIngestReport | None) -> _Framing:
    """Walk the message chain from the start, re-synchronising after damage.

    A message that passes its check is kept only when it is confirmed by its
    neighbours: the next message (or the end of the log) starts right after it, or
    it starts right after another one. A random header with a lucky checksum
    inside garbage (1 in 256) is thereby not taken for a message. The bytes between
    the messages are accounted in ``report``; ``None`` skips that (the format sniff,
    where it was two thirds of the time on a 16 KiB NMEA head).
    """
    n = d.size
    headers = _headers(d)
    pos, length = _candidates(headers, n)
    code = (d[pos].astype(np.int64) << 8) | d[pos + 1]
    ok = _checked(d, pos, length)
    sep = (d == 10) | (d == 13)
    after = _skip_separators(sep, pos + _HEADER + length)
    mark = np.zeros(n + 1, dtype=bool)
    mark[pos[ok]] = True
    fwd = (after == n) | mark[after]
    mark[:] = False
    mark[after[ok]] = True
    back = mark[pos]
    # A decoded message with its exact layout length needs no neighbour to confirm it.
    exact = np.zeros(pos.size, dtype=bool)
    for table in (_EXACT_LENGTH, _EXACT_LENGTH_OLD):
        for c, size in table.items():
            exact |= (code == c) & (length == size)
    keep = ok & (fwd | back | exact)
    crc = (code == _CRC16[0]) | (code == _CRC16[1])
    if crc.any():
        mark[:] = False
        mark[pos[keep]] = True
        keep |= crc & ~ok & ((after == n) | mark[after])
    vpos, vlen = pos[keep], length[keep]
    vend = vpos + _HEADER + vlen
    nxt = np.searchsorted(vpos, vend)  # index of the first kept message at or after the end
    if vpos.size and bool(np.all(nxt[:-1] == np.arange(1, vpos.size))):
        chain = np.arange(vpos.size)
    else:
        chain = _walk(nxt, vpos.size)
    start, blen = vpos[chain], vlen[chain]
    if report is not None:
        _account_gaps(d, start, start + _HEADER + blen, sep, headers, report)
    scode = (d[start].astype(np.int64) << 8) | d[start + 1]
    return _Framing(start=start, length=blen, code=scode)


def _skip_separators(
    sep: npt.NDArray[np.bool_], at: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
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


def _walk(nxt: npt.NDArray[np.int64], count: int) -> npt.NDArray[np.int64]:
    """Indices of the messages reached by following ends from the first checked message."""
    out: list[int] = []
    jumps = nxt.tolist()
    i = 0
    while i < count:
        out.append(i)
        i = jumps[i]
    return np.asarray(out, dtype=np.int64)


def _account_gaps(
    d: npt.NDArray[np.uint8],
    start: npt.NDArray[np.int64],
    end: npt.NDArray[np.int64],
    sep: npt.NDArray[np.bool_],
    headers: tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]],
    report: GreisIngestReport,
) -> None:
    """Count skipped bytes, checksum failures and a truncated last message between messages."""
    n = d.size
    a = np.concatenate([[0], end])
    b = np.concatenate([start, [n]])
    width = b - a
    # Gaps of one or two separators (CR, LF, CR LF) are the normal case.
    clean = (width == 0) | ((width == 1) & sep[np.minimum(a, n - 1)])
    clean |= (width == 2) & sep[np.minimum(a, n - 1)] & sep[np.minimum(a + 1, n - 1)]
    hpos, hlen = headers
    hend = hpos + _HEADER + hlen
    for g in np.flatnonzero(~clean).tolist():
        if not sep[int(a[g]) : int(b[g])].all():
            _scan_gap(d, int(a[g]), int(b[g]), sep, hpos, hend, report)


def _scan_gap(
    d: npt.NDArray[np.uint8],
    a: int,
    b: int,
    sep: npt.NDArray[np.bool_],
    hpos: npt.NDArray[np.int64],
    hend: npt.NDArray[np.int64],
    report: GreisIngestReport,
) -> None:
    """Classify the bytes of one gap: messages with a failed check, a cut-off end, garbage.

    Python steps only over the header-shaped offsets inside the gap; the garbage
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
                report.resync_gaps += 1
                if report.first_gap_offset is None:
                    report.first_gap_offset = p + int(junk[0])
            report.skipped_bytes += int(junk.size)
            in_garbage = True
        if q >= b:
            if b == n and junk.size:  # the log may end inside the 5 bytes of a header
                for t in range(max(p, n - _HEADER + 1), n):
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
            report.resync_gaps += 1
            if report.first_gap_offset is None:
                report.first_gap_offset = q
        report.skipped_bytes += 1
        p, in_garbage = q + 1, True


def _header_prefix(d: npt.NDArray[np.uint8], p: int) -> bool:
    """The bytes from ``p`` to the end could begin a header (a cut inside the 5 header bytes)."""
    tail = d[p:]
    if tail.size >= _HEADER or tail.size == 0:
        return False
    if not ((tail[:2] >= 0x30) & (tail[:2] <= 0x7E)).all():
        return False
    return bool((_HEXVAL[tail[2:]] >= 0).all())


# ---------------------------------------------------------------------------
# Message bodies


def _dtype(fields: list[tuple[str, str]], big_endian: bool) -> np.dtype[Any]:
    order = ">" if big_endian else "<"
    return np.dtype([(name, order + t if t[0] in "uif" and t != "u1" else t) for name, t in fields])


_LAYOUT: dict[int, list[tuple[str, str]]] = {
    RT: [("tod", "u4")],
    ET: [("tod", "u4")],
    RD: [("year", "u2"), ("month", "u1"), ("day", "u1"), ("base", "u1")],
    GT: [("tow", "u4"), ("wn", "u2")],
    UO: [
        ("a0", "f8"),
        ("a1", "f4"),
        ("tot", "u4"),
        ("wnt", "u2"),
        ("dtls", "i1"),
        ("dn", "u1"),
        ("wnlsf", "u2"),
        ("dtlsf", "i1"),
    ],
    PV: [
        ("x", "f8"),
        ("y", "f8"),
        ("z", "f8"),
        ("psigma", "f4"),
        ("vx", "f4"),
        ("vy", "f4"),
        ("vz", "f4"),
        ("vsigma", "f4"),
        ("sol", "u1"),
    ],
    PG: [("lat", "f8"), ("lon", "f8"), ("alt", "f8"), ("psigma", "f4"), ("sol", "u1")],
    SG: [("hpos", "f4"), ("vpos", "f4"), ("hvel", "f4"), ("vvel", "f4"), ("sol", "u1")],
    DP: [("hdop", "f4"), ("vdop", "f4"), ("tdop", "f4"), ("sol", "u1")],
}


def _bodies(
    d: npt.NDArray[np.uint8],
    fr: _Framing,
    code: int,
    big_endian: bool,
    report: GreisIngestReport,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[Any]]:
    """(message indices, structured records) of every message ``code`` long enough for its layout."""
    dtype = _dtype(_LAYOUT[code], big_endian)
    idx = np.flatnonzero(fr.code == code)
    short = fr.length[idx] < dtype.itemsize + 1  # + checksum
    if short.any():
        name = bytes([code >> 8, code & 0xFF]).decode("latin-1")
        report.short_messages[name] = report.short_messages.get(name, 0) + int(short.sum())
        idx = idx[~short]
    gathered = d[fr.start[idx, None] + _HEADER + np.arange(dtype.itemsize)]
    return idx, np.ascontiguousarray(gathered).view(dtype).ravel()


def _first_per_epoch(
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


# ---------------------------------------------------------------------------
# Reader


def looks_like_greis(raw: bytes) -> bool:
    """True when the start of ``raw`` is a GREIS stream: >= 3 confirmed messages that
    cover at least half of the first 16 KiB's non-separator bytes."""
    head = np.frombuffer(raw[:16384], dtype=np.uint8)
    if head.size < 2 * (_HEADER + 1):
        return False
    fr = _frame(head, None)
    if fr.start.size < 3:
        return False
    covered = int((fr.length + _HEADER).sum())
    body = int(((head != 10) & (head != 13)).sum())
    return covered >= 0.5 * body


def read_greis(path: Path, raw: bytes) -> RtkFixes:
    """Parse a GREIS log's bytes (already gunzipped) into epochs (see the module docstring).

    Raises:
        InputFormatError: no GREIS message, no time, or no epoch with a position
            (the message names the byte offset).
    """
    path = Path(path)
    if not raw:
        raise InputFormatError(path, None, "empty file (0 bytes): no GREIS message")
    d = np.frombuffer(raw, dtype=np.uint8)
    report = GreisIngestReport(bytes_read=d.size)
    fr = _frame(d, report)
    report.lines_read = int(fr.start.size)
    if fr.start.size == 0:
        raise InputFormatError(
            path, None, "byte 0: no GREIS message (expected 'ID' + 3 hex length digits + body)"
        )
    big_endian = _big_endian(d, fr)
    _count_unknown(fr, report)
    epoch, n_epochs = _epochs(fr, path, report)
    fixes = _fixes(d, fr, epoch, n_epochs, big_endian, report, path)
    _note_headers(d, fr, report)
    report.skipped_lines = report.skipped_bytes
    report.epochs = fixes["data"].height
    return RtkFixes(
        path=path,
        format="greis",
        time_source=fixes["time_source"],
        height_ref="ellipsoid",
        data=fixes["data"],
        report=report,
    )


def _big_endian(d: npt.NDArray[np.uint8], fr: _Framing) -> bool:
    """``[MF]`` byte-order character: ``'1'`` big-endian, else little-endian (default)."""
    mf = np.flatnonzero((fr.code == MF) & (fr.length >= 9))
    if mf.size == 0:
        return False
    return bool(d[fr.start[mf[0]] + _HEADER + 6] == ord("1"))


def _count_unknown(fr: _Framing, report: GreisIngestReport) -> None:
    codes, counts = np.unique(fr.code, return_counts=True)
    for c, k in zip(codes.tolist(), counts.tolist(), strict=True):
        if not _is_standard(c):
            report.unknown_messages[bytes([c >> 8, c & 0xFF]).decode("latin-1")] = k


def _epochs(
    fr: _Framing, path: Path, report: GreisIngestReport
) -> tuple[npt.NDArray[np.int64], int]:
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


def _fixes(
    d: npt.NDArray[np.uint8],
    fr: _Framing,
    epoch: npt.NDArray[np.int64],
    n_epochs: int,
    big_endian: bool,
    report: GreisIngestReport,
    path: Path,
) -> dict[str, Any]:
    recs = {c: _bodies(d, fr, c, big_endian, report) for c in _LAYOUT}
    first = {c: _first_per_epoch(epoch, idx, n_epochs) for c, (idx, _) in recs.items()}
    _check_epoch_ends(recs, first, report)
    pv_i, pv = recs[PV]
    pg_i, pg = recs[PG]
    has_pv, has_pg = first[PV] >= 0, first[PG] >= 0
    if not (has_pv | has_pg).any():
        raise InputFormatError(
            path,
            None,
            f"byte 0: no [PV] or [PG] position message in {fr.start.size} GREIS messages",
        )
    # Position per epoch: [PV] ECEF, else [PG] geodetic.
    rows = np.flatnonzero(has_pv | has_pg)
    use_pv = has_pv[rows]
    k_pv, k_pg = first[PV][rows], first[PG][rows]
    sol = np.where(use_pv, pv["sol"][np.maximum(k_pv, 0)] if pv.size else 0, 0).astype(np.int64)
    if pg.size:
        sol = np.where(use_pv, sol, pg["sol"][np.maximum(k_pg, 0)])
    msg = np.where(use_pv, pv_i[np.maximum(k_pv, 0)] if pv.size else 0, 0)
    if pg.size:
        msg = np.where(use_pv, msg, pg_i[np.maximum(k_pg, 0)])
    lat, lon, h, radius = _positions(pv, pg, k_pv, k_pg, use_pv)
    finite = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
    nofix = (sol == 0) | ~finite
    bad_range = ~nofix & ((radius < 6.2e6) | (radius > 6.6e6))
    report.no_fix_epochs = int(nofix.sum())
    report.out_of_range = int(bad_range.sum())
    keep = ~nofix & ~bad_range
    if not keep.any():
        off = int(fr.start[msg[0]])
        raise InputFormatError(
            path,
            None,
            f"byte {off}: no position in the log: {rows.size} epochs with [PV]/[PG], "
            f"{int(nofix.sum())} without a solution (type 0 or NaN), {int(bad_range.sum())} "
            "off the Earth's surface; expected at least one solution",
        )
    rows, sol, msg, lat, lon, h = rows[keep], sol[keep], msg[keep], lat[keep], lon[keep], h[keep]
    k_pv, use_pv = k_pv[keep], use_pv[keep]
    t_ns, time_source = _epoch_times(d, fr, recs, first, rows, msg, report, path)
    dated = t_ns >= 0
    rows, sol, msg, t_ns = rows[dated], sol[dated], msg[dated], t_ns[dated]
    lat, lon, h = lat[dated], lon[dated], h[dated]
    k_pv, use_pv = k_pv[dated], use_pv[dated]
    sig_e, sig_n, sig_u = _sigmas(recs, first, rows, k_pv, use_pv)
    hdop = np.full(rows.size, np.nan)
    k_dp = first[DP][rows]
    if recs[DP][1].size:
        hdop = np.where(k_dp >= 0, recs[DP][1]["hdop"][np.maximum(k_dp, 0)], np.nan)
    sats = _satellites(fr, epoch, rows, n_epochs)
    unknown_sol = sorted(set(np.unique(sol).tolist()) - set(GREIS_QUALITY))
    if unknown_sol:
        report.warnings.append(f"solution type(s) {unknown_sol} unknown: quality 'none'")
    offset = fr.start[msg]
    _discontinuities(t_ns, offset, report)
    # Time order (stable: stream order within a time), later repeats of a time dropped.
    order = np.argsort(t_ns, kind="stable")
    t_sorted = t_ns[order]
    dup = np.concatenate([[False], np.diff(t_sorted) == 0])
    if dup.any():
        report.duplicate_epochs = int(dup.sum())
        report.warnings.append(
            f"{report.duplicate_epochs} fixes repeat an earlier epoch's time: dropped"
        )
    order = order[~dup]
    msg, sol = msg[order], sol[order]
    data = pl.DataFrame(
        {
            "utc_ns": t_ns[order],
            "latitude_deg": lat[order],
            "longitude_deg": lon[order],
            "height_m": h[order],
            "quality": _QUALITY_NAMES[np.clip(sol, 0, 255)],
            "quality_code": sol,
            "satellites": sats[order],
            "hdop": np.asarray(hdop, np.float64)[order],
            "line": msg + 1,
            "text": _texts(fr, msg, sol),
            "offset": offset[order],
            "sigma_east_m": sig_e[order],
            "sigma_north_m": sig_n[order],
            "sigma_up_m": sig_u[order],
        },
        schema={
            **FIXES_SCHEMA,
            "offset": pl.Int64(),
            "sigma_east_m": pl.Float64(),
            "sigma_north_m": pl.Float64(),
            "sigma_up_m": pl.Float64(),
        },
    )
    return {"data": data, "time_source": time_source}


def _check_epoch_ends(
    recs: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[Any]]],
    first: dict[int, npt.NDArray[np.int64]],
    report: GreisIngestReport,
) -> None:
    rt, et = first[RT], first[ET]
    both = (rt >= 0) & (et >= 0)
    if both.any() and recs[RT][1].size and recs[ET][1].size:
        a = recs[RT][1]["tod"][rt[both]]
        b = recs[ET][1]["tod"][et[both]]
        report.broken_epochs = int((a != b).sum())
        if report.broken_epochs:
            report.warnings.append(
                f"{report.broken_epochs} epochs end ([::]) at another time than they began ([~~])"
            )


def _positions(
    pv: npt.NDArray[Any],
    pg: npt.NDArray[Any],
    k_pv: npt.NDArray[np.int64],
    k_pg: npt.NDArray[np.int64],
    use_pv: npt.NDArray[np.bool_],
) -> tuple[npt.NDArray[np.float64], ...]:
    """WGS84 (lat deg, lon deg, h m) and ECEF radius (m) of each row."""
    m = k_pv.size
    lat, lon, h, radius = (np.full(m, np.nan) for _ in range(4))
    if pv.size and use_pv.any():
        sel = np.flatnonzero(use_pv)
        r = pv[k_pv[sel]]
        x, y, z = (r[c].astype(np.float64) for c in ("x", "y", "z"))
        with np.errstate(invalid="ignore"):
            la, lo, hh = pymap3d.ecef2geodetic(x, y, z, deg=True)
        lat[sel], lon[sel], h[sel] = la, lo, hh
        radius[sel] = np.sqrt(x * x + y * y + z * z)
    if pg.size and (~use_pv).any():
        sel = np.flatnonzero(~use_pv)
        r = pg[k_pg[sel]]
        la, lo, hh = (r[c].astype(np.float64) for c in ("lat", "lon", "alt"))
        with np.errstate(invalid="ignore"):
            degrees = bool(((np.abs(la) > np.pi / 2 + 1e-9) | (np.abs(lo) > np.pi + 1e-9)).any())
        if not degrees:  # the guide's unit; values beyond +-pi/2, +-pi can only be degrees
            la, lo = np.rad2deg(la), np.rad2deg(lo)
        lat[sel], lon[sel], h[sel] = la, lo, hh
        with np.errstate(invalid="ignore"):
            x, y, z = pymap3d.geodetic2ecef(la, lo, hh, deg=True)
        radius[sel] = np.sqrt(x * x + y * y + z * z)
    return lat, lon, h, radius


def _sigmas(
    recs: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[Any]]],
    first: dict[int, npt.NDArray[np.int64]],
    rows: npt.NDArray[np.int64],
    k_pv: npt.NDArray[np.int64],
    use_pv: npt.NDArray[np.bool_],
) -> tuple[npt.NDArray[np.float64], ...]:
    """1-sigma east, north, up (m): [SG] RMS, else [PV] SEP; NaN where neither is usable."""
    m = rows.size
    e, nn, u = (np.full(m, np.nan) for _ in range(3))
    pv = recs[PV][1]
    if pv.size and use_pv.any():
        s = pv["psigma"][np.maximum(k_pv, 0)].astype(np.float64) / _SEP_PER_SIGMA
        s = np.where(use_pv, s, np.nan)
        e, nn, u = s.copy(), s.copy(), s.copy()
    sg = recs[SG][1]
    k = first[SG][rows]
    if sg.size and (k >= 0).any():
        hp = np.where(k >= 0, sg["hpos"][np.maximum(k, 0)].astype(np.float64), np.nan)
        vp = np.where(k >= 0, sg["vpos"][np.maximum(k, 0)].astype(np.float64), np.nan)
        good = np.isfinite(hp) & np.isfinite(vp) & (hp > 0) & (vp > 0)
        e = np.where(good, hp / np.sqrt(2.0), e)
        nn = np.where(good, hp / np.sqrt(2.0), nn)
        u = np.where(good, vp, u)
    bad = ~(np.isfinite(e) & (e > 0) & np.isfinite(u) & (u > 0))
    return (np.where(bad, np.nan, e), np.where(bad, np.nan, nn), np.where(bad, np.nan, u))


def _satellites(
    fr: _Framing, epoch: npt.NDArray[np.int64], rows: npt.NDArray[np.int64], n_epochs: int
) -> npt.NDArray[np.int64]:
    """Satellites tracked per row ([SI] body length - 1), 0 without [SI]."""
    idx = np.flatnonzero(fr.code == SI)
    k = _first_per_epoch(epoch, idx, n_epochs)[rows]
    count = np.where(k >= 0, fr.length[idx][np.maximum(k, 0)] - 1 if idx.size else 0, 0)
    return np.maximum(count, 0).astype(np.int64)


def _texts(fr: _Framing, msg: npt.NDArray[np.int64], sol: npt.NDArray[np.int64]) -> pl.Series:
    """Where each fix came from: ``[PV] @offset len 46 solType 4`` (the message header)."""
    frame = pl.DataFrame(
        {"pv": fr.code[msg] == PV, "o": fr.start[msg], "n": fr.length[msg], "s": sol}
    )
    return frame.select(
        pl.format(
            "[{}] @{} len {} solType {}",
            pl.when("pv").then(pl.lit("PV")).otherwise(pl.lit("PG")),
            "o",
            "n",
            "s",
        ).alias("t")
    )["t"]


# ---------------------------------------------------------------------------
# Time


def _epoch_times(
    d: npt.NDArray[np.uint8],
    fr: _Framing,
    recs: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[Any]]],
    first: dict[int, npt.NDArray[np.int64]],
    rows: npt.NDArray[np.int64],
    pos_msg: npt.NDArray[np.int64],
    report: GreisIngestReport,
    path: Path,
) -> tuple[npt.NDArray[np.int64], str]:
    """UTC ns of every fix row, and a sentence saying how it was obtained.

    An epoch's ``[GT]`` dates its fix only when it comes before the position message
    (``pos_msg``, message index per row): one after it belongs to a later epoch whose
    start was lost, and the fix is then dated by its own ``[~~]``.
    """
    n_epochs = first[RT].size
    gps_ns = np.full(n_epochs, -1, dtype=np.int64)
    how = []
    gt_i, gt = recs[GT]
    k = first[GT]
    has_gt = (k >= 0) if gt.size else np.zeros(n_epochs, bool)
    if gt.size:
        before = np.ones(n_epochs, dtype=bool)
        before[rows] = gt_i[np.maximum(k[rows], 0)] < pos_msg
        has_gt &= before
    ref_week = _reference_week(recs, first)
    if has_gt.any():
        tow = gt["tow"][k[has_gt]].astype(np.int64)
        wn = gt["wn"][k[has_gt]].astype(np.int64)
        week = _resolve_week(wn, ref_week[has_gt])
        gps_ns[has_gt] = GPS_EPOCH_UTC_NS + week * _WEEK_NS + tow * 1_000_000
        how.append("[GT] GPS week/time of week")
        if bool((wn < 1024).any()):
            how.append("(week modulo 1024 resolved with [RD] or today's date)")
    rt = recs[RT][1]
    need = ~has_gt
    if need.any() and rt.size:
        filled = _from_receiver_time(recs, first, gps_ns, need)
        if (filled >= 0).any():
            report.warnings.append(
                f"{int((filled >= 0).sum())} epochs without [GT] timed by receiver time [~~]"
            )
            how.append("[~~] receiver time where [GT] is missing")
        gps_ns = np.where(need, filled, gps_ns)
    t = gps_ns[rows]
    untimed = t < 0
    if untimed.all():
        off = int(fr.start[0])
        raise InputFormatError(
            path,
            None,
            f"byte {off}: no epoch can be dated: expected [GT] GPS time, or [~~] receiver "
            "time with [RD] receiver date",
        )
    if untimed.any():
        report.warnings.append(f"{int(untimed.sum())} fixes without a time: dropped")
    utc, leap_text = _to_utc(t, recs, report)
    utc = np.where(untimed, -1, utc)
    return utc, f"{' '.join(how)}, GPS time - UTC {leap_text}"


def _reference_week(
    recs: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[Any]]],
    first: dict[int, npt.NDArray[np.int64]],
) -> npt.NDArray[np.int64]:
    """Full GPS week per epoch near which a 10-bit week is resolved ([RD] date, else today)."""
    n_epochs = first[RT].size
    today = dt.datetime.now(dt.UTC)
    week_now = int((int(today.timestamp()) * NS_PER_S - GPS_EPOCH_UTC_NS) // _WEEK_NS)
    out = np.full(n_epochs, week_now, dtype=np.int64)
    rd = recs[RD][1]
    if rd.size:
        k = _ffill(first[RD])
        ok = k >= 0
        y, mo, da = (rd[c][k[ok]].astype(np.int64) for c in ("year", "month", "day"))
        days = ((y - 1970).astype("datetime64[Y]").astype("datetime64[M]") + (mo - 1)).astype(
            "datetime64[D]"
        ) + (da - 1)
        ns = days.astype("datetime64[ns]").astype(np.int64)
        out[ok] = (ns - GPS_EPOCH_UTC_NS) // _WEEK_NS
    return out


def _resolve_week(wn: npt.NDArray[np.int64], ref: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Full weeks: ``wn`` as is when >= 1024, else the 1024-week era nearest ``ref``."""
    era = np.rint((ref - wn) / 1024.0).astype(np.int64)
    return np.where(wn >= 1024, wn, wn + 1024 * era)


def _ffill(k: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Carry the last non-negative value forward (first ones backward)."""
    pos = np.where(k >= 0, np.arange(k.size), -1)
    last = np.maximum.accumulate(pos)
    valid = np.flatnonzero(k >= 0)
    if valid.size == 0:
        return k
    last = np.where(last < 0, valid[0], last)
    return k[last]


def _from_receiver_time(
    recs: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[Any]]],
    first: dict[int, npt.NDArray[np.int64]],
    gps_ns: npt.NDArray[np.int64],
    need: npt.NDArray[np.bool_],
) -> npt.NDArray[np.int64]:
    """GPS ns of epochs without [GT] from [~~] tod on the nearest dated epoch's day."""
    n_epochs = gps_ns.size
    rt = recs[RT][1]
    k = first[RT]
    tod = np.where(k >= 0, rt["tod"][np.maximum(k, 0)].astype(np.int64), -1) * 1_000_000
    out = np.full(n_epochs, -1, dtype=np.int64)
    # Receiver day start (GPS ns) from epochs that have both: gps - tod.
    anchor = (gps_ns >= 0) & (tod >= 0)
    if anchor.any():
        base = np.where(anchor, gps_ns - tod, -1)
        idx = np.where(anchor, np.arange(n_epochs), -1)
        last = np.maximum.accumulate(idx)
        last = np.where(last < 0, np.flatnonzero(anchor)[0], last)
        t = base[last] + tod
        prev_tod = tod[last]
        t = t + np.where(tod < prev_tod - _DAY_NS // 2, _DAY_NS, 0)
        t = t - np.where(tod > prev_tod + _DAY_NS // 2, _DAY_NS, 0)
        out = np.where(need & (tod >= 0), t, -1)
    rd = recs[RD][1]
    if rd.size:
        kr = first[RD]
        here = need & (out < 0) & (kr >= 0) & (tod >= 0)
        if here.any():
            r = rd[kr[here]]
            y, mo, da = (r[c].astype(np.int64) for c in ("year", "month", "day"))
            days = ((y - 1970).astype("datetime64[Y]").astype("datetime64[M]") + (mo - 1)).astype(
                "datetime64[D]"
            ) + (da - 1)
            t = days.astype("datetime64[ns]").astype(np.int64) + tod[here]
            base = r["base"].astype(np.int64)
            # Receiver time scale -> GPS: UTC scales get the table's leap seconds back.
            utc_like = np.isin(base, [1, 2, 3])
            t = t - np.where(base == 2, 3 * 3600 * NS_PER_S, 0)
            t = np.where(utc_like, utc_ns_to_gpst_ns(t), t)
            out[np.flatnonzero(here)] = t
    return out


def _to_utc(
    gps_ns: npt.NDArray[np.int64],
    recs: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[Any]]],
    report: GreisIngestReport,
) -> tuple[npt.NDArray[np.int64], str]:
    """UTC ns from GPS ns with [UO] leap seconds, else the project's leap table."""
    uo = recs[UO][1]
    valid = (uo["dtls"] > 0) if uo.size else np.zeros(0, bool)
    table = gpst_ns_to_utc_ns(np.where(gps_ns >= 0, gps_ns, GPS_EPOCH_UTC_NS))
    table_leap = (np.where(gps_ns >= 0, gps_ns, GPS_EPOCH_UTC_NS) - table) // NS_PER_S
    if not valid.any():
        report.leap_seconds = {
            "source": "the project's leap-second table (no valid [UO] in the log)",
            "gps_minus_utc_s": sorted(set(table_leap[gps_ns >= 0].tolist())),
        }
        report.warnings.append("no [UO] GPS-UTC parameters: leap seconds from the project's table")
        values = report.leap_seconds["gps_minus_utc_s"]
        return (
            table,
            f"{'/'.join(str(v) for v in values)} s from the project's leap table (no [UO])",
        )
    u = uo[valid][-1]  # the latest valid parameters apply to the whole log
    dtls, dtlsf = int(u["dtls"]), int(u["dtlsf"])
    leap = np.full(gps_ns.size, dtls, dtype=np.int64)
    if dtlsf != dtls:
        week_now = (gps_ns - GPS_EPOCH_UTC_NS) // _WEEK_NS
        wnlsf = int(u["wnlsf"])
        week_lsf = np.where(wnlsf >= 256, wnlsf, week_now - ((week_now - wnlsf) % 256))
        week_lsf = np.where(week_now - week_lsf > 127, week_lsf + 256, week_lsf)
        t_eff = GPS_EPOCH_UTC_NS + (week_lsf * 7 + int(u["dn"])) * _DAY_NS + dtls * NS_PER_S
        leap = np.where(gps_ns >= t_eff, dtlsf, dtls)
    used = sorted(set(leap[gps_ns >= 0].tolist()))
    report.leap_seconds = {"source": "[UO] GPS-UTC parameters", "gps_minus_utc_s": used}
    differ = (leap != table_leap) & (gps_ns >= 0)
    if differ.any():
        report.warnings.append(
            f"[UO] leap seconds {used} differ from the project's table "
            f"{sorted(set(table_leap[differ].tolist()))}: [UO] used"
        )
    return gps_ns - leap * NS_PER_S, f"{'/'.join(str(v) for v in used)} s from [UO]"


# ---------------------------------------------------------------------------
# Discontinuities


def _discontinuities(
    t: npt.NDArray[np.int64], off: npt.NDArray[np.int64], report: GreisIngestReport
) -> None:
    """Time going backwards or jumping over 10 periods, in stream order."""
    if t.size < 3:
        return
    step = np.diff(t)
    period = float(np.median(step[step > 0])) if (step > 0).any() else 1e8
    jump = (step <= 0) | (step > 10 * period)
    for i in np.flatnonzero(jump)[:50].tolist():
        report.discontinuities.append(
            {
                "kind": "time backwards" if step[i] <= 0 else "time gap",
                "byte_offset": int(off[i + 1]),
                "from_utc": _iso(int(t[i])),
                "to_utc": _iso(int(t[i + 1])),
                "jump_s": float(step[i]) / NS_PER_S,
            }
        )
    if jump.any():
        report.warnings.append(
            f"{int(jump.sum())} time discontinuities (gaps over 10 periods or time going "
            "backwards: outage, receiver reset, restarted log): fixes on both sides kept"
        )


def _note_headers(d: npt.NDArray[np.uint8], fr: _Framing, report: GreisIngestReport) -> None:
    """[JP] headers after the start (a restarted log) and [RE] replies, as discontinuities."""
    jp = np.flatnonzero((fr.code == JP) & (fr.start > 0))
    re_ = np.flatnonzero(fr.code == RE)
    for i in jp[:20].tolist():
        report.discontinuities.append(
            {"kind": "restarted log ([JP])", "byte_offset": int(fr.start[i])}
        )
    for i in re_[:20].tolist():
        s = int(fr.start[i])
        body = bytes(d[s + _HEADER : s + _HEADER + int(fr.length[i])]).decode("latin-1").strip()
        report.discontinuities.append(
            {"kind": "receiver reply [RE]", "byte_offset": s, "text": body[:80]}
        )


def _iso(t_ns: int) -> str:
    return dt.datetime.fromtimestamp(t_ns / NS_PER_S, tz=dt.UTC).isoformat()


# ---------------------------------------------------------------------------
# Writer


def _records(code: bytes, fields: list[tuple[str, str]], n: int) -> npt.NDArray[Any]:
    """``n`` empty little-endian messages ``code`` with header filled and a checksum slot."""
    dtype = np.dtype(
        [
            ("id", "S2"),
            ("len", "S3"),
            *[(k, "<" + t if t != "u1" else t) for k, t in fields],
            ("cs", "u1"),
        ]
    )
    rec = np.zeros(n, dtype=dtype)
    rec["id"] = code
    rec["len"] = f"{dtype.itemsize - _HEADER:03X}".encode()
    return rec


def _seal(rec: npt.NDArray[Any]) -> npt.NDArray[np.uint8]:
    """Bytes (n, size) of the messages with their checksums set."""
    b = rec.view(np.uint8).reshape(rec.size, rec.dtype.itemsize).copy()
    size = b.shape[1]
    acc = np.zeros(b.shape[0], dtype=np.uint8)
    for k in range(size - 1):  # columns, not samples: one vector op per byte of the layout
        acc ^= _ROT[(size - 1 - k) % 4, b[:, k]]
    b[:, -1] = acc
    return b


def write_greis(
    path: Path,
    utc_ns: npt.NDArray[np.int64],
    latitude_deg: npt.NDArray[np.float64],
    longitude_deg: npt.NDArray[np.float64],
    height_m: npt.NDArray[np.float64],
    sol_type: npt.NDArray[np.int64],
    sigma_h_m: npt.NDArray[np.float64] | float = 0.01,
    sigma_v_m: npt.NDArray[np.float64] | float = 0.02,
    hdop: float = 0.7,
    with_pg: bool = True,
    with_sg: bool = True,
    with_dp: bool = True,
    with_uo: bool = True,
    week_modulo_1024: bool = False,
    separator: bytes = b"\n",
) -> None:
    """Write a GREIS log (``[JP]`` ``[MF]`` ``[UO]`` header, then per epoch ``[~~]`` ``[GT]``
    ``[PV]`` (``[PG]``) (``[SG]``) (``[DP]``) ``[::]``) atomically, little-endian.

    Args:
        utc_ns: epoch times, UTC ns (written as GPS time with the project's leap table).
        latitude_deg, longitude_deg, height_m: WGS84, ellipsoidal height.
        sol_type: GREIS solution types (4 fixed, 3 float, ...).
        sigma_h_m, sigma_v_m: horizontal (2D) and vertical RMS for ``[SG]``; ``[PV]``
            gets the SEP of the same errors.
        week_modulo_1024: write ``[GT]`` weeks modulo 1024 as old firmware does.
        separator: bytes after every message (receivers write CR/LF or LF).
    """
    t = np.asarray(utc_ns, dtype=np.int64)
    n = t.size
    gps = utc_ns_to_gpst_ns(t)
    rel = gps - GPS_EPOCH_UTC_NS
    week = rel // _WEEK_NS
    tow_ms = (rel % _WEEK_NS) // 1_000_000
    tod_ms = (rel % _DAY_NS) // 1_000_000
    lat = np.asarray(latitude_deg, float)
    lon = np.asarray(longitude_deg, float)
    h = np.asarray(height_m, float)
    x, y, z = pymap3d.geodetic2ecef(lat, lon, h, deg=True)
    sh = np.broadcast_to(np.asarray(sigma_h_m, float), (n,))
    sv = np.broadcast_to(np.asarray(sigma_v_m, float), (n,))
    sep3d = _SEP_PER_SIGMA * np.sqrt((sh * sh + sv * sv) / 3.0)
    sol = np.asarray(sol_type, dtype=np.int64)

    blocks: list[npt.NDArray[np.uint8]] = []
    rt = _records(b"~~", _LAYOUT[RT], n)
    rt["tod"] = tod_ms
    blocks.append(_seal(rt))
    gt = _records(b"GT", _LAYOUT[GT], n)
    gt["tow"] = tow_ms
    gt["wn"] = week % 1024 if week_modulo_1024 else week
    blocks.append(_seal(gt))
    pv = _records(b"PV", _LAYOUT[PV], n)
    pv["x"], pv["y"], pv["z"] = x, y, z
    pv["psigma"] = sep3d
    pv["vsigma"] = 0.05
    pv["sol"] = sol
    blocks.append(_seal(pv))
    if with_pg:
        pg = _records(b"PG", _LAYOUT[PG], n)
        pg["lat"], pg["lon"], pg["alt"] = np.deg2rad(lat), np.deg2rad(lon), h
        pg["psigma"] = sep3d
        pg["sol"] = sol
        blocks.append(_seal(pg))
    if with_sg:
        sg = _records(b"SG", _LAYOUT[SG], n)
        sg["hpos"], sg["vpos"], sg["hvel"], sg["vvel"] = sh, sv, 0.03, 0.05
        sg["sol"] = sol
        blocks.append(_seal(sg))
    if with_dp:
        dp = _records(b"DP", [*_LAYOUT[DP], ("edop", "f4")], n)  # current layout: 18 bytes
        dp["hdop"], dp["vdop"], dp["tdop"] = hdop, 1.4 * hdop, 0.9 * hdop
        dp["edop"] = 0.7 * hdop
        dp["sol"] = sol
        blocks.append(_seal(dp))
    et = _records(b"::", _LAYOUT[ET], n)
    et["tod"] = tod_ms
    blocks.append(_seal(et))
    sepa = np.frombuffer(separator, np.uint8)
    parts = []
    for b in blocks:
        parts.append(b)
        parts.append(np.broadcast_to(sepa, (n, sepa.size)))
    body = np.hstack(parts).tobytes()
    head = _header_bytes(gps[0] if n else GPS_EPOCH_UTC_NS, with_uo, separator)
    with atomic_output(Path(path)) as f:
        f.write(head + body)


def _header_bytes(gps0_ns: int, with_uo: bool, separator: bytes) -> bytes:
    """``[JP]`` file id, ``[MF]`` format (little-endian), and ``[UO]`` with the table's leap."""
    jp_body = b"RLOGF JPS morpinet-data write_greis".ljust(35)
    out = b"JP" + f"{len(jp_body):03X}".encode() + jp_body + separator
    mf = b"MF009JP0101" + b"0"
    out += mf + f"{greis_checksum(mf):02X}".encode() + separator
    if with_uo:
        leap = int((gps0_ns - gpst_ns_to_utc_ns(np.asarray([gps0_ns]))[0]) // NS_PER_S)
        rel = gps0_ns - GPS_EPOCH_UTC_NS
        uo = _records(b"UO", _LAYOUT[UO], 1)
        uo["tot"] = (rel % _WEEK_NS) // NS_PER_S // 4096 * 4096
        uo["wnt"] = (rel // _WEEK_NS) % 256
        uo["dtls"], uo["dtlsf"] = leap, leap
        uo["dn"] = 7
        uo["wnlsf"] = (rel // _WEEK_NS) % 256
        out += _seal(uo).tobytes() + separator
    return out
