"""Writer of NMEA 0183 RTK logs (GGA + RMC per epoch), the counterpart of
:mod:`morpinet_data.ingest.rtk.nmea`; used to rebuild RTK logs and in tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.core.atomic import atomic_output
from morpinet_data.core.timebase import NS_PER_S
from morpinet_data.ingest.rtk.nmea import nmea_checksums

__all__ = ["write_nmea"]

_HEX = np.array([f"{i:02X}" for i in range(256)])


def _fmt_coord(
    value_deg: npt.NDArray[np.float64], deg_digits: int, pos: str, neg: str
) -> tuple[npt.NDArray[np.str_], npt.NDArray[np.str_]]:
    """``ddmm.mmmmmmmm`` (``deg_digits`` degree digits) and the hemisphere letter."""
    a = np.abs(value_deg)
    deg = np.floor(a)
    minutes = np.round((a - deg) * 60.0, 8)
    carry = minutes >= 60.0
    deg = deg + carry
    minutes = np.where(carry, minutes - 60.0, minutes)
    txt = np.char.add(
        np.char.zfill(deg.astype(np.int64).astype(str), deg_digits),
        np.char.zfill(np.char.mod("%.8f", minutes), 11),
    )
    hemi = np.where(value_deg < 0, neg, pos)
    return txt, hemi


def _time_of_day(utc_ns: npt.NDArray[np.int64]) -> npt.NDArray[np.str_]:
    """``hhmmss.ss`` of each UTC time (hundredths, as a 10 Hz receiver prints it)."""
    secs = utc_ns // NS_PER_S
    cs = (utc_ns % NS_PER_S) // 10_000_000  # hundredths
    sod = secs % 86400
    hh, mm, ss = sod // 3600, (sod % 3600) // 60, sod % 60
    tod = np.char.mod("%02d", hh)
    tod = np.char.add(np.char.add(tod, np.char.mod("%02d", mm)), np.char.mod("%02d", ss))
    out: npt.NDArray[np.str_] = np.char.add(np.char.add(tod, "."), np.char.mod("%02d", cs))
    return out


def _gga_bodies(frame: pl.DataFrame, talker: str, hdop: float, geoid_sep_m: float) -> pl.Series:
    """GGA sentence bodies (between ``$`` and ``*``) of the epochs of ``frame``."""
    rtk = pl.col("q").is_in(["4", "5"])
    return frame.select(
        pl.concat_str(
            [
                pl.lit(f"{talker}GGA"),
                "tod",
                "lat",
                "ns",
                "lon",
                "ew",
                "q",
                "sats",
                pl.lit(f"{hdop:.1f}"),
                "alt",
                pl.lit("M"),
                pl.lit(f"{geoid_sep_m:.4f}"),
                pl.lit("M"),
                pl.when(rtk).then(pl.lit("1.0")).otherwise(pl.lit("")),
                pl.when(rtk).then(pl.lit("0001")).otherwise(pl.lit("")),
            ],
            separator=",",
        ).alias("b")
    )["b"]


def _rmc_bodies(
    frame: pl.DataFrame, talker: str, days: npt.NDArray[np.int64], q: npt.NDArray[np.int64]
) -> pl.Series:
    """RMC sentence bodies of the epochs of ``frame`` (``days`` since 1970, GGA qualities ``q``)."""
    ddmmyy = pl.Series(days.astype("datetime64[D]")).dt.strftime("%d%m%y").to_numpy()
    status = np.where(q > 0, "A", "V")
    mode = np.where(q == 4, "R", np.where(q == 5, "F", np.where(q > 0, "A", "N")))
    rframe = frame.select("tod", "lat", "ns", "lon", "ew").with_columns(
        pl.Series("st", status), pl.Series("date", ddmmyy), pl.Series("mode", mode)
    )
    return rframe.select(
        pl.concat_str(
            [
                pl.lit(f"{talker}RMC"),
                "tod",
                "st",
                "lat",
                "ns",
                "lon",
                "ew",
                pl.lit(""),
                pl.lit(""),
                "date",
                pl.lit(""),
                pl.lit(""),
                "mode",
            ],
            separator=",",
        ).alias("b")
    )["b"]


def _sentences(bodies: list[pl.Series]) -> str:
    """The log's text: per epoch one sentence of each kind, in the order given, ``*hh`` CR LF."""
    n = bodies[0].len()
    # Interleave per epoch: sort the stacked sentences by (epoch, kind).
    joined = pl.concat(
        [pl.DataFrame({"b": s, "i": np.arange(n), "k": k}) for k, s in enumerate(bodies)]
    ).sort(["i", "k"])["b"]
    chk = nmea_checksums(joined)
    lines = pl.DataFrame({"b": joined, "c": _HEX[chk]}).select(
        pl.concat_str([pl.lit("$"), "b", pl.lit("*"), "c", pl.lit("\r\n")]).alias("s")
    )["s"]
    return "".join(lines.to_list())


def write_nmea(
    path: Path,
    utc_ns: npt.NDArray[np.int64],
    latitude_deg: npt.NDArray[np.float64],
    longitude_deg: npt.NDArray[np.float64],
    height_m: npt.NDArray[np.float64],
    gga_quality: npt.NDArray[np.int64],
    satellites: npt.NDArray[np.int64],
    hdop: float = 0.7,
    talker: str = "GN",
    geoid_sep_m: float = 0.0,
    with_rmc: bool = True,
) -> None:
    """Write a GGA (+ RMC) NMEA log, one epoch per GGA, atomically.

    Coordinates get 8 decimals of minutes (~0.02 mm), heights 4 decimals; time
    of day hundredths, as a 10 Hz receiver prints it. ``height_m`` is above the
    ellipsoid; GGA carries ``height_m - geoid_sep_m`` above MSL plus the separation.
    """
    t = np.asarray(utc_ns, dtype=np.int64)
    lat, ns = _fmt_coord(np.asarray(latitude_deg, float), 2, "N", "S")
    lon, ew = _fmt_coord(np.asarray(longitude_deg, float), 3, "E", "W")
    q = np.asarray(gga_quality, dtype=np.int64)
    frame = pl.DataFrame(
        {
            "tod": _time_of_day(t),
            "lat": lat,
            "ns": ns,
            "lon": lon,
            "ew": ew,
            "q": q.astype(str),
            "sats": np.char.mod("%02d", np.asarray(satellites, dtype=np.int64)),
            "alt": np.char.mod("%.4f", np.asarray(height_m, float) - geoid_sep_m),
        }
    )
    bodies = [_gga_bodies(frame, talker, hdop, geoid_sep_m)]
    if with_rmc:
        bodies.append(_rmc_bodies(frame, talker, t // NS_PER_S // 86400, q))
    with atomic_output(Path(path)) as f:
        f.write(_sentences(bodies).encode("ascii"))
