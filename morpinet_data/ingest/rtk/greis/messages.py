"""GREIS message ids, body layouts, the lengths each id may have, and the 8-bit checksum.

A message id is kept as one integer, ``(id[0] << 8) | id[1]``. An id is *known*
when it is one of the GREIS standard messages (the decoded ones and those skipped
on purpose); a known id has *plausible* lengths: its exact size for a fixed-size
message, ``size * satellites + extra`` for a per-satellite one, a bounded range
for the others. Framing accepts only a known id with a plausible length.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from morpinet_data.core.timebase import NS_PER_S
from morpinet_data.ingest.rtk.fixes import FixQuality

__all__ = [
    "GREIS_QUALITY",
    "greis_checksum",
    "id_text",
    "is_known_id",
    "plausible_length",
]

GREIS_QUALITY: dict[int, FixQuality] = {
    0: FixQuality.NONE,
    1: FixQuality.SINGLE,
    2: FixQuality.DGPS,
    3: FixQuality.FLOAT,
    4: FixQuality.FIXED,
    5: FixQuality.DGPS,
}
QUALITY_NAMES = np.array(
    [GREIS_QUALITY.get(c, FixQuality.NONE).value for c in range(256)], dtype=object
)
WEEK_NS = 7 * 86400 * NS_PER_S
DAY_NS = 86400 * NS_PER_S
SEP_PER_SIGMA = 1.5382  # spherical error probable of an isotropic 3D normal, in sigmas
HEADER = 5  # two id characters and three hexadecimal length digits

# Structured records of one message kind (numpy dtypes built from the layouts below).
Records = npt.NDArray[np.void]

# rotl2 applied r times (r = 0..3) to every byte value.
_B = np.arange(256, dtype=np.uint16)
ROT = np.stack(
    [(((_B << (2 * r)) | (_B >> (8 - 2 * r))) & 0xFF).astype(np.uint8) for r in range(4)]
)
HEXVAL = np.full(256, -1, dtype=np.int16)
HEXVAL[np.frombuffer(b"0123456789", np.uint8)] = np.arange(10)
HEXVAL[np.frombuffer(b"ABCDEF", np.uint8)] = np.arange(10, 16)
CLASS = np.zeros(256, dtype=np.uint8)  # bit 0: id character, bit 1: upper-case hex digit
CLASS[0x30:0x7F] = 1
CLASS[HEXVAL >= 0] |= 2
PRINTABLE = np.zeros(256, dtype=bool)
PRINTABLE[0x20:0x7F] = True
PRINTABLE[[9, 10, 13]] = True


def code_of(ident: bytes) -> int:
    """The integer of a two-character id."""
    return (ident[0] << 8) | ident[1]


def id_text(code: int) -> str:
    """The two characters of an id, for reports."""
    return bytes([code >> 8, code & 0xFF]).decode("latin-1")


RT, ET, RD, GT, UO = (code_of(x) for x in (b"~~", b"::", b"RD", b"GT", b"UO"))
PV, PG, SG, DP, SI = (code_of(x) for x in (b"PV", b"PG", b"SG", b"DP", b"SI"))
JP, MF, RE, ER = (code_of(x) for x in (b"JP", b"MF", b"RE", b"ER"))
CRC16 = (code_of(b"rD"), code_of(b"rP"))  # CRC-16 messages: accepted when the chain confirms

# Body lengths (checksum included) of the decoded messages as the guide defines them.
EXACT_LENGTH = {RT: 5, ET: 5, GT: 7, RD: 6, UO: 24, PV: 46, PG: 30, SG: 18, DP: 18}
EXACT_LENGTH_OLD = {DP: 14}  # [DP] before the edop field was appended

LAYOUT: dict[int, list[tuple[str, str]]] = {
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


def layout_dtype(fields: list[tuple[str, str]], big_endian: bool) -> np.dtype[Any]:
    """The structured dtype of a layout in the log's byte order."""
    order = ">" if big_endian else "<"
    return np.dtype([(name, order + t if t[0] in "uif" and t != "u1" else t) for name, t in fields])


# Standard GREIS ids (Reference Guide message list) that this reader skips on purpose.
_STANDARD_IDS = (
    "JP MF ~~ :: RD TO DO BP GT GO NT NO EO WO QO CO Io UO WU EU NU QU CU IU ST PO VE PV "
    "PG VG SG DP SP SV BL PS PT SI AN NN EL AZ TC SS ID GA NA EA WA QA CA IA GE NE EN "
    "WE QE CN IE GD QD gd qd ED cd id LD lD WD IO RE ER PM LH BI SE SM TT OO mp mr MP "
    "HR AR ba bi rD rP rE rM rT rV rG rC rp rr XA XE XS XP mx ms BS RT RM ET MR ma PA "
    "LT DL TR ff ad SF SC SN SB SR IM"
)
_STANDARD = {code_of(x.encode()) for x in _STANDARD_IDS.split()}
# Measurement families: R* r* *R *r C* c* P* p* *P *p D* *d E* *E F* (one letter + one of
# the signal codes); checked by pattern.
_SIGNALS = set(b"cC12345l")

MAX_LENGTH = 0xFFF  # three hexadecimal digits
_MAX_SATELLITES = 255  # satellite indices are one byte
# Messages of text (replies, parameters, file ids): any length the header can state.
_TEXT_IDS = {code_of(x.encode()) for x in ["JP", "RE", "ER", "PM", "LH", "TT"]}
# Per-satellite messages: body = size * satellites + extra (checksum included).
_PER_SATELLITE: dict[int, tuple[int, int]] = {
    **{code_of(x.encode()): (1, 1) for x in ["SI", "AN", "NN", "EL", "AZ"]},
    code_of(b"SS"): (1, 2),  # one status byte per satellite, then the solution type
    code_of(b"TC"): (2, 1),
    code_of(b"ID"): (4, 1),
}
_OTHER_MAX = 512  # the longest fixed-size standard message (ephemerides) is shorter


def _family(code: int) -> tuple[int, int] | None:
    """(size, extra) of a measurement family id (one letter + signal code), else None.

    Full pseudoranges ``R*`` and carrier phases ``P*`` are 8 bytes per satellite,
    Doppler ``D*`` 4 and signal-to-noise ``E*`` 1; the other families are bounded
    only by their largest element (8 bytes) per satellite.
    """
    a, b = code >> 8, code & 0xFF
    if a in b"RrCcPpDEF" and b in _SIGNALS:
        size = {ord("R"): 8, ord("P"): 8, ord("D"): 4, ord("E"): 1}.get(a, 1)
        return size, 1
    if b in b"RrPpdE" and a in _SIGNALS:
        return 1, 1
    return None


def is_known_id(code: int) -> bool:
    """Whether ``code`` is a GREIS standard message id (decoded or skipped on purpose)."""
    return bool(_LENGTHS[0, code] >= 0)


def _length_rule(code: int) -> tuple[int, int, int] | None:
    """(lowest, highest, step) of the body lengths ``code`` may have; None: unknown id."""
    if code in EXACT_LENGTH:  # [DP]: 14 (old firmware) or 18 bytes
        size = EXACT_LENGTH[code]
        low = EXACT_LENGTH_OLD.get(code, size)
        return low, size, max(size - low, 1)
    if code == MF:
        return 9, 9, 1
    per = _PER_SATELLITE.get(code) or _family(code)
    if per is not None:
        size, extra = per
        return extra, min(MAX_LENGTH, size * _MAX_SATELLITES + extra), size
    if code in _TEXT_IDS:
        return 1, MAX_LENGTH, 1
    if code in _STANDARD:
        return 1, _OTHER_MAX, 1
    return None


def _length_tables() -> npt.NDArray[np.int64]:
    """(3, 65536) lowest, highest and step of every id (lowest -1: unknown id)."""
    out = np.zeros((3, 1 << 16), dtype=np.int64)
    out[0] = -1
    out[2] = 1
    for a in range(0x30, 0x7F):  # id characters
        for b in range(0x30, 0x7F):
            rule = _length_rule((a << 8) | b)
            if rule is not None:
                out[:, (a << 8) | b] = rule
    return out


_LENGTHS = _length_tables()


def plausible_length(
    code: npt.NDArray[np.int64], length: npt.NDArray[np.int64]
) -> npt.NDArray[np.bool_]:
    """Which (id, body length) pairs are a known id with a length that id can have."""
    low, high, step = _LENGTHS[:, code]
    ok: npt.NDArray[np.bool_] = (low >= 0) & (length >= low) & (length <= high)
    ok &= (length - low) % step == 0
    return ok


def greis_checksum(message: bytes) -> int:
    """The GREIS 8-bit checksum of ``message`` (rotate left 2, xor; one more rotate).

    For a binary message this is computed over everything but its last byte,
    which must equal the result.
    """
    cs = 0
    for b in message:
        cs = (((cs << 2) | (cs >> 6)) & 0xFF) ^ b
    return ((cs << 2) | (cs >> 6)) & 0xFF


# Decoded messages of one log by id: (message indices, structured records).
Decoded = dict[int, tuple[npt.NDArray[np.int64], Records]]
