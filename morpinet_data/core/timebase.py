"""Integer-nanosecond time: device-clock unwrapping, UTC and GPS time.

All times in morpinet-data are int64 nanoseconds (``*_ns``). Two clocks occur:

* the Movella DOT device clock, ``SampleTimeFine``: a uint32 microsecond counter
  that wraps at 2**32 us (about 71.6 min); unwrapped to int64 ns here;
* UTC, nanoseconds since the Unix epoch (1970-01-01T00:00:00 UTC), for GNSS.

GPS time (GPST) runs ahead of UTC by the leap seconds accumulated since
1980-01-06; :data:`LEAP_SECONDS` is the explicit table (IERS Bulletin C).

:class:`ClockModel` (a device clock's offset and drift to UTC) and :class:`Span` are
what ``sync`` fits and reports; they live here so that reading a sync report needs
numpy only.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "GPS_EPOCH_UTC_NS",
    "LEAP_SECONDS",
    "NS_PER_S",
    "U32_WRAP",
    "ClockModel",
    "Span",
    "date_of_utc_ns",
    "gps_minus_utc_s",
    "gpst_ns_to_utc_ns",
    "gpst_week_tow_to_utc_ns",
    "unwrap_u32",
    "utc_ns",
    "utc_ns_to_gpst_ns",
]

NS_PER_S = 1_000_000_000
U32_WRAP = 1 << 32
GPS_EPOCH_UTC_NS = int(dt.datetime(1980, 1, 6, tzinfo=dt.UTC).timestamp()) * NS_PER_S

# (UTC date from which it applies, GPST - UTC in seconds)
LEAP_SECONDS: tuple[tuple[dt.date, int], ...] = (
    (dt.date(1981, 7, 1), 1),
    (dt.date(1982, 7, 1), 2),
    (dt.date(1983, 7, 1), 3),
    (dt.date(1985, 7, 1), 4),
    (dt.date(1988, 1, 1), 5),
    (dt.date(1990, 1, 1), 6),
    (dt.date(1991, 1, 1), 7),
    (dt.date(1992, 7, 1), 8),
    (dt.date(1993, 7, 1), 9),
    (dt.date(1994, 7, 1), 10),
    (dt.date(1996, 1, 1), 11),
    (dt.date(1997, 7, 1), 12),
    (dt.date(1999, 1, 1), 13),
    (dt.date(2006, 1, 1), 14),
    (dt.date(2009, 1, 1), 15),
    (dt.date(2012, 7, 1), 16),
    (dt.date(2015, 7, 1), 17),
    (dt.date(2017, 1, 1), 18),
)


def gps_minus_utc_s(utc_date: dt.date) -> int:
    """GPST - UTC in whole seconds on ``utc_date`` (0 before the first leap second)."""
    offset = 0
    for since, value in LEAP_SECONDS:
        if utc_date >= since:
            offset = value
    return offset


def gpst_ns_to_utc_ns(gpst_ns: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """GPS time (ns since the Unix epoch, GPS scale) to UTC ns.

    The leap-second offset is taken per sample, so a log spanning a leap second
    is converted correctly (the 1 s jump appears in UTC, as it should).
    """
    gpst_ns = np.asarray(gpst_ns, dtype=np.int64)
    out = gpst_ns.copy()
    for since, value in LEAP_SECONDS:
        # A leap second applies once GPST passes the leap instant expressed in GPST.
        leap_utc = int(dt.datetime(since.year, since.month, since.day, tzinfo=dt.UTC).timestamp())
        leap_gpst_ns = (leap_utc + value) * NS_PER_S
        out = np.where(gpst_ns >= leap_gpst_ns, gpst_ns - value * NS_PER_S, out)
    return out


def utc_ns_to_gpst_ns(utc: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """UTC ns to GPS time ns (same epoch, GPS scale); inverse of :func:`gpst_ns_to_utc_ns`."""
    utc = np.asarray(utc, dtype=np.int64)
    out = utc.copy()
    for since, value in LEAP_SECONDS:
        leap_utc_ns = (
            int(dt.datetime(since.year, since.month, since.day, tzinfo=dt.UTC).timestamp())
            * NS_PER_S
        )
        out = np.where(utc >= leap_utc_ns, utc + value * NS_PER_S, out)
    return out


def gpst_week_tow_to_utc_ns(
    week: npt.NDArray[np.int64], tow_s: npt.NDArray[np.float64]
) -> npt.NDArray[np.int64]:
    """GPS week number and time of week (s) to UTC ns.

    ``tow_s`` is rounded to whole nanoseconds via its millisecond-and-below
    decimal digits (RTKLIB prints 3 decimals); the week is the full GPS week
    (no 1024 rollover ambiguity is resolved here).
    """
    week = np.asarray(week, dtype=np.int64)
    tow_ns = np.rint(np.asarray(tow_s, dtype=np.float64) * 1e6).astype(np.int64) * 1000
    gpst = GPS_EPOCH_UTC_NS + week * (7 * 86400 * NS_PER_S) + tow_ns
    return gpst_ns_to_utc_ns(gpst)


def utc_ns(date: dt.date, seconds_of_day: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """UTC ns from a calendar date and seconds since that date's midnight.

    Seconds are rounded to the microsecond first (NMEA gives hundredths), so the
    result is an exact integer and free of float noise.
    """
    midnight = int(dt.datetime(date.year, date.month, date.day, tzinfo=dt.UTC).timestamp())
    sod_us = np.rint(np.asarray(seconds_of_day, dtype=np.float64) * 1e6).astype(np.int64)
    return midnight * NS_PER_S + sod_us * 1000


def unwrap_u32(counter: npt.NDArray[np.integer]) -> npt.NDArray[np.int64]:
    """Unwrap a uint32 counter that wraps at 2**32 into a monotone int64 series.

    Each step is taken modulo 2**32 and read as signed, so a forward wrap
    (4294967000 -> 100) becomes a small positive step and an out-of-order sample
    stays visible as a small negative step for the caller to reject. The first
    value is kept as is.

    Args:
        counter: (N,) raw counter values, 0 <= v < 2**32.

    Returns:
        (N,) int64, ``out[0] == counter[0]``.
    """
    c = np.asarray(counter, dtype=np.int64)
    if c.size == 0:
        return c
    step = np.diff(c) % U32_WRAP
    step = np.where(step >= U32_WRAP // 2, step - U32_WRAP, step)
    out = np.empty_like(c)
    out[0] = c[0]
    np.cumsum(step, out=out[1:])
    out[1:] += c[0]
    return out


def date_of_utc_ns(t_ns: int) -> dt.date:
    """The UTC calendar date of a UTC ns timestamp."""
    return dt.datetime.fromtimestamp(t_ns // NS_PER_S, tz=dt.UTC).date()


@dataclass(frozen=True)
class ClockModel:
    """Device clock -> UTC for one sensor: ``utc = device + offset_ns + drift * (device - mid)``.

    Attributes:
        imu_id: sensor.
        offset_ns: UTC - device time at ``device_mid_ns`` (ns).
        device_mid_ns: reference device time of the model (ns).
        drift_ppm: clock rate error, parts per million (0 when not observable).
        drift_observable: whether drift was estimated or assumed 0.
        method: how it was found.
        lever_m: fitted lead length ``l`` of the course model (m).
        correlation: correlation of course rate with the fitted model at the peak.
        coarse_margin: relative margin of the coarse correlation peak.
        residual_rps: RMS of the fit residual (rad/s).
        lag_without_lead_ms: the lag a plain yaw-rate/course-rate fit gives,
            relative to the chosen one (ms; positive = later).
        onset_offset_ns: the offset from motion onsets alone (a cross-check).
        confidence: ``correlation`` scaled by the coarse margin, in [0, 1].
        drift_blocks: motion blocks whose offsets gave the drift (0: not observable).
        drift_residual_ms: RMS of those offsets about the fitted drift line (ms;
            None when drift was not observable).
    """

    imu_id: str
    offset_ns: int
    device_mid_ns: int
    drift_ppm: float
    drift_observable: bool
    method: str
    lever_m: float
    correlation: float
    coarse_margin: float
    residual_rps: float
    lag_without_lead_ms: float
    onset_offset_ns: int | None
    confidence: float
    drift_blocks: int = 0
    drift_residual_ms: float | None = None

    def to_utc_ns(self, device_ns: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
        """Map device times (ns) to UTC ns."""
        rel = (np.asarray(device_ns, dtype=np.int64) - self.device_mid_ns).astype(np.float64)
        corr = np.rint(rel * self.drift_ppm * 1e-6).astype(np.int64)
        return np.asarray(device_ns, dtype=np.int64) + self.offset_ns + corr


@dataclass(frozen=True)
class Span:
    """A span of output epochs ``[start_epoch, end_epoch)`` with its kind and reason."""

    kind: str  # "static", "motion" or "rejected"
    start_epoch: int
    end_epoch: int
    start_ns: int
    end_ns: int
    reason: str
