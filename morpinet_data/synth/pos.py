"""Writer of RTKLIB ``.pos`` solution files, the counterpart of :mod:`morpinet_data.ingest.rtk.pos`."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Literal, get_args

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data.core.atomic import atomic_output
from morpinet_data.core.timebase import (
    GPS_EPOCH_UTC_NS,
    NS_PER_S,
    gps_minus_utc_s,
    utc_ns_to_gpst_ns,
)

__all__ = ["PosTimeForm", "PosTimeSystem", "write_pos"]

PosTimeSystem = Literal["GPST", "UTC"]
PosTimeForm = Literal["calendar", "week_tow"]
_WEEK_NS = 7 * 86400 * NS_PER_S


def _stamps(
    t_ns: npt.NDArray[np.int64], time_system: PosTimeSystem, time_form: PosTimeForm
) -> tuple[npt.NDArray[np.str_], str]:
    """The time columns of each line (``t_ns`` on the file's time scale) and the title's start."""
    if time_form == "calendar":
        ms = pl.Series((t_ns // 1_000_000).astype("datetime64[ms]"))
        # astype(str): older polars gives an object array, which np.char refuses
        stamp: npt.NDArray[np.str_] = ms.dt.strftime("%Y/%m/%d %H:%M:%S%.3f").to_numpy().astype(str)
        return stamp, f"%  {time_system:<21s}"
    rel = t_ns - GPS_EPOCH_UTC_NS
    week = rel // _WEEK_NS
    tow = (rel % _WEEK_NS) / NS_PER_S
    stamp = np.char.add(np.char.add(np.char.mod("%4d", week), "   "), np.char.mod("%10.3f", tow))
    return stamp, f"%  {'GPST':<21s}"


def write_pos(
    path: Path,
    utc_ns: npt.NDArray[np.int64],
    latitude_deg: npt.NDArray[np.float64],
    longitude_deg: npt.NDArray[np.float64],
    height_m: npt.NDArray[np.float64],
    q: npt.NDArray[np.int64],
    satellites: npt.NDArray[np.int64],
    time_system: PosTimeSystem = "GPST",
    time_form: PosTimeForm = "calendar",
) -> None:
    """Write an RTKLIB-style ``.pos`` file atomically.

    Args:
        utc_ns: epoch times, UTC ns.
        q: RTKLIB Q codes (1 fix ... 6 ppp).
        time_system: ``"GPST"`` (UTC shifted by the leap seconds) or ``"UTC"``.
        time_form: ``"calendar"`` or ``"week_tow"`` (GPST only).
    """
    if time_system not in get_args(PosTimeSystem):
        raise ValueError(f"time_system {time_system!r}: expected GPST or UTC")
    if time_form == "week_tow" and time_system != "GPST":
        raise ValueError("week/TOW form is GPS time: use time_system='GPST'")
    t = np.asarray(utc_ns, dtype=np.int64)
    if time_system == "GPST":
        t = utc_ns_to_gpst_ns(t)
    stamp, title = _stamps(t, time_system, time_form)
    body = np.char.add(stamp, "   ")
    body = np.char.add(body, np.char.mod("%14.9f", np.asarray(latitude_deg, float)))
    body = np.char.add(body, " ")
    body = np.char.add(body, np.char.mod("%14.9f", np.asarray(longitude_deg, float)))
    body = np.char.add(body, " ")
    body = np.char.add(body, np.char.mod("%10.4f", np.asarray(height_m, float)))
    body = np.char.add(body, np.char.mod("%4d", np.asarray(q, np.int64)))
    body = np.char.add(body, np.char.mod("%4d", np.asarray(satellites, np.int64)))
    body = np.char.add(body, "   0.0100   0.0100   0.0200   0.0000   0.0000   0.0000   1.00    9.9")
    first = dt.datetime.fromtimestamp(int(np.asarray(utc_ns)[0]) // NS_PER_S, tz=dt.UTC).date()
    header = [
        "% program   : morpinet-data write_pos",
        f"% (lat/lon/height=WGS84/ellipsoidal,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,ns=# of satellites)"
        f" GPST-UTC={gps_minus_utc_s(first)}s",
        title
        + "latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  sdne(m)"
        "  sdeu(m)  sdun(m) age(s)  ratio",
    ]
    text = "\n".join([*header, *body.tolist()]) + "\n"
    with atomic_output(Path(path)) as f:
        f.write(text.encode("ascii"))
