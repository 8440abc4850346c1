"""Writer of Javad GREIS logs (``.jps``), the counterpart of :mod:`morpinet_data.ingest.rtk.greis`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import pymap3d

from morpinet_data.core.atomic import atomic_output
from morpinet_data.core.timebase import (
    GPS_EPOCH_UTC_NS,
    NS_PER_S,
    gpst_ns_to_utc_ns,
    utc_ns_to_gpst_ns,
)
from morpinet_data.ingest.rtk.greis.messages import (
    DAY_NS,
    DP,
    ET,
    GT,
    HEADER,
    LAYOUT,
    PG,
    PV,
    ROT,
    RT,
    SEP_PER_SIGMA,
    SG,
    UO,
    WEEK_NS,
    Records,
    greis_checksum,
)

__all__ = ["write_greis"]

Bytes2D = npt.NDArray[np.uint8]


def _records(code: bytes, fields: list[tuple[str, str]], n: int) -> Records:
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
    rec["len"] = f"{dtype.itemsize - HEADER:03X}".encode()
    return rec


def _seal(rec: Records) -> Bytes2D:
    """Bytes (n, size) of the messages with their checksums set."""
    b = rec.view(np.uint8).reshape(rec.size, rec.dtype.itemsize).copy()
    size = b.shape[1]
    acc = np.zeros(b.shape[0], dtype=np.uint8)
    for k in range(size - 1):  # columns, not samples: one vector op per byte of the layout
        acc ^= ROT[(size - 1 - k) % 4, b[:, k]]
    b[:, -1] = acc
    return b


def _time_blocks(
    gps_ns: npt.NDArray[np.int64], week_modulo_1024: bool
) -> tuple[Bytes2D, Bytes2D, Bytes2D]:
    """``[~~]``, ``[GT]`` and ``[::]`` of every epoch (GPS time ``gps_ns``)."""
    n = gps_ns.size
    rel = gps_ns - GPS_EPOCH_UTC_NS
    week = rel // WEEK_NS
    tod_ms = (rel % DAY_NS) // 1_000_000
    rt = _records(b"~~", LAYOUT[RT], n)
    rt["tod"] = tod_ms
    gt = _records(b"GT", LAYOUT[GT], n)
    gt["tow"] = (rel % WEEK_NS) // 1_000_000
    gt["wn"] = week % 1024 if week_modulo_1024 else week
    et = _records(b"::", LAYOUT[ET], n)
    et["tod"] = tod_ms
    return _seal(rt), _seal(gt), _seal(et)


def _position_blocks(
    lat: npt.NDArray[np.float64],
    lon: npt.NDArray[np.float64],
    h: npt.NDArray[np.float64],
    sol: npt.NDArray[np.int64],
    sep3d: npt.NDArray[np.float64],
    with_pg: bool,
) -> list[Bytes2D]:
    """``[PV]`` (ECEF) and, when asked, ``[PG]`` (radians) of every epoch."""
    n = sol.size
    x, y, z = pymap3d.geodetic2ecef(lat, lon, h, deg=True)
    pv = _records(b"PV", LAYOUT[PV], n)
    pv["x"], pv["y"], pv["z"] = x, y, z
    pv["psigma"] = sep3d
    pv["vsigma"] = 0.05
    pv["sol"] = sol
    blocks = [_seal(pv)]
    if with_pg:
        pg = _records(b"PG", LAYOUT[PG], n)
        pg["lat"], pg["lon"], pg["alt"] = np.deg2rad(lat), np.deg2rad(lon), h
        pg["psigma"] = sep3d
        pg["sol"] = sol
        blocks.append(_seal(pg))
    return blocks


def _accuracy_blocks(
    sol: npt.NDArray[np.int64],
    sigma_h_m: npt.NDArray[np.float64],
    sigma_v_m: npt.NDArray[np.float64],
    hdop: float,
    with_sg: bool,
    with_dp: bool,
) -> list[Bytes2D]:
    """``[SG]`` sigmas and ``[DP]`` dilutions of every epoch, those asked for."""
    n = sol.size
    blocks = []
    if with_sg:
        sg = _records(b"SG", LAYOUT[SG], n)
        sg["hpos"], sg["vpos"], sg["hvel"], sg["vvel"] = sigma_h_m, sigma_v_m, 0.03, 0.05
        sg["sol"] = sol
        blocks.append(_seal(sg))
    if with_dp:
        dp = _records(b"DP", [*LAYOUT[DP], ("edop", "f4")], n)  # current layout: 18 bytes
        dp["hdop"], dp["vdop"], dp["tdop"] = hdop, 1.4 * hdop, 0.9 * hdop
        dp["edop"] = 0.7 * hdop
        dp["sol"] = sol
        blocks.append(_seal(dp))
    return blocks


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
    sh = np.broadcast_to(np.asarray(sigma_h_m, float), (n,))
    sv = np.broadcast_to(np.asarray(sigma_v_m, float), (n,))
    sep3d = SEP_PER_SIGMA * np.sqrt((sh * sh + sv * sv) / 3.0)
    sol = np.asarray(sol_type, dtype=np.int64)
    lat, lon, h = (np.asarray(v, float) for v in (latitude_deg, longitude_deg, height_m))
    rt, gt, et = _time_blocks(gps, week_modulo_1024)
    blocks = [
        rt,
        gt,
        *_position_blocks(lat, lon, h, sol, sep3d, with_pg),
        *_accuracy_blocks(sol, sh, sv, hdop, with_sg, with_dp),
        et,
    ]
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
        uo = _records(b"UO", LAYOUT[UO], 1)
        uo["tot"] = (rel % WEEK_NS) // NS_PER_S // 4096 * 4096
        uo["wnt"] = (rel // WEEK_NS) % 256
        uo["dtls"], uo["dtlsf"] = leap, leap
        uo["dn"] = 7
        uo["wnlsf"] = (rel // WEEK_NS) % 256
        out += _seal(uo).tobytes() + separator
    return out
