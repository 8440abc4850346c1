"""Rebuild RTK logs from published NED arrays (no raw RTK log was ever published).

:func:`rebuild_rtk_track` turns a published ``ned_<traj>.npy`` track into a UTC
epoch series around a chosen WGS84 origin: a static period before and after the
motion at the first / last published position plus seeded Gaussian noise
(RTK-fixed grade), the published epochs unchanged in between, and optional
injected faults (an outage of missing epochs, a float-fix span with larger
noise). Write it with :func:`morpinet_data.synth.nmea.write_nmea`,
:func:`morpinet_data.synth.pos.write_pos` or
:func:`morpinet_data.synth.greis.write_greis` (``RebuiltTrack.write_*``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict, Unpack

import numpy as np
import numpy.typing as npt

from morpinet_data.core.frames import ned_to_geodetic

if TYPE_CHECKING:
    from morpinet_data.synth.pos import PosTimeForm, PosTimeSystem

__all__ = ["RebuildConfig", "RebuiltTrack", "rebuild_rtk_track"]

RTK_PERIOD_NS = 100_000_000


class NmeaOptions(TypedDict, total=False):
    """Options of :func:`morpinet_data.synth.nmea.write_nmea` beyond the track."""

    hdop: float
    talker: str
    geoid_sep_m: float
    with_rmc: bool


class GreisOptions(TypedDict, total=False):
    """Options of :func:`morpinet_data.synth.greis.write_greis` beyond the track."""

    sigma_h_m: npt.NDArray[np.float64] | float
    sigma_v_m: npt.NDArray[np.float64] | float
    hdop: float
    with_pg: bool
    with_sg: bool
    with_dp: bool
    with_uo: bool
    week_modulo_1024: bool
    separator: bytes


@dataclass(frozen=True)
class RebuildConfig:
    """How to rebuild a track.

    Attributes:
        origin: WGS84 (lat deg, lon deg, h m ellipsoidal) of published epoch 0.
        t0_utc_ns: UTC ns of published epoch 0 (a multiple of 100 ms).
        static_before_s, static_after_s: padding of static epochs, seconds.
        noise_h_m, noise_v_m: 1-sigma noise of the static padding (m), fixed fix.
        outage: (start s, duration s) after t0 of epochs to drop, or None.
        float_span: (start s, duration s) after t0 of epochs marked float with
            ``float_noise_m`` added, or None.
        seed: seed of the noise generator.
    """

    origin: tuple[float, float, float] = (32.1133, 34.8044, 40.0)
    t0_utc_ns: int = 1_717_232_400 * 1_000_000_000  # 2024-06-01T09:00:00Z
    static_before_s: float = 80.0
    static_after_s: float = 60.0
    noise_h_m: float = 0.008
    noise_v_m: float = 0.015
    outage: tuple[float, float] | None = None
    float_span: tuple[float, float] | None = None
    float_noise_m: float = 0.15
    seed: int = 7

    def __post_init__(self) -> None:
        if self.t0_utc_ns % RTK_PERIOD_NS:
            raise ValueError("t0_utc_ns must be on the 10 Hz epoch grid (multiple of 100 ms)")
        if self.static_before_s < 0 or self.static_after_s < 0:
            raise ValueError("static padding must be non-negative")


@dataclass(frozen=True)
class RebuiltTrack:
    """Epoch series of a rebuilt log: UTC ns, geodetic, GGA quality, satellites."""

    utc_ns: npt.NDArray[np.int64]
    latitude_deg: npt.NDArray[np.float64]
    longitude_deg: npt.NDArray[np.float64]
    height_m: npt.NDArray[np.float64]
    gga_quality: npt.NDArray[np.int64]
    satellites: npt.NDArray[np.int64]
    published_epoch: npt.NDArray[np.int64]  # index into ned (-1 in the padding)

    def write_nmea(self, path: Path, **options: Unpack[NmeaOptions]) -> Path:
        """Write the track as a GGA + RMC NMEA log (options: see ``synth.nmea.write_nmea``)."""
        from morpinet_data.synth.nmea import write_nmea

        write_nmea(
            path,
            self.utc_ns,
            self.latitude_deg,
            self.longitude_deg,
            self.height_m,
            self.gga_quality,
            self.satellites,
            **options,
        )
        return path

    def write_greis(self, path: Path, **options: Unpack[GreisOptions]) -> Path:
        """Write the track as a Javad GREIS log (GGA 4/5 -> solution type 4 fixed / 3 float;
        [SG] sigmas 1 cm / 2 cm fixed, 15 cm / 25 cm float; options: ``synth.greis.write_greis``)."""
        from morpinet_data.synth.greis import write_greis

        fixed = self.gga_quality == 4
        options.setdefault("sigma_h_m", np.where(fixed, 0.01, 0.15))
        options.setdefault("sigma_v_m", np.where(fixed, 0.02, 0.25))
        write_greis(
            path,
            self.utc_ns,
            self.latitude_deg,
            self.longitude_deg,
            self.height_m,
            np.where(fixed, 4, 3),
            **options,
        )
        return path

    def write_pos(
        self,
        path: Path,
        time_system: PosTimeSystem = "GPST",
        time_form: PosTimeForm = "calendar",
    ) -> Path:
        """Write the track as an RTKLIB ``.pos`` file (GGA 4/5 -> Q 1/2)."""
        from morpinet_data.synth.pos import write_pos

        write_pos(
            path,
            self.utc_ns,
            self.latitude_deg,
            self.longitude_deg,
            self.height_m,
            np.where(self.gga_quality == 4, 1, 2),
            self.satellites,
            time_system,
            time_form,
        )
        return path


def rebuild_rtk_track(ned_m: npt.NDArray[np.float64], cfg: RebuildConfig) -> RebuiltTrack:
    """Rebuild a 10 Hz RTK epoch series from a published (M, 3) NED track (m)."""
    rng = np.random.default_rng(cfg.seed)
    ned = np.asarray(ned_m, dtype=np.float64)
    n_before = round(cfg.static_before_s * 10)
    n_after = round(cfg.static_after_s * 10)
    m = ned.shape[0]
    idx = np.concatenate([np.full(n_before, -1), np.arange(m), np.full(n_after, -1)])
    k = np.arange(-n_before, m + n_after)
    pos = np.concatenate([np.repeat(ned[:1], n_before, 0), ned, np.repeat(ned[-1:], n_after, 0)])
    pad = idx < 0
    noise = rng.normal(size=(int(pad.sum()), 3)) * [cfg.noise_h_m, cfg.noise_h_m, cfg.noise_v_m]
    pos[pad] += noise
    t = cfg.t0_utc_ns + k * RTK_PERIOD_NS
    quality = np.full(k.size, 4, dtype=np.int64)
    keep = np.ones(k.size, dtype=bool)
    if cfg.float_span is not None:
        a, d = cfg.float_span
        sel = (k >= round(a * 10)) & (k < round((a + d) * 10))
        quality[sel] = 5
        pos[sel] += rng.normal(size=(int(sel.sum()), 3)) * cfg.float_noise_m
    if cfg.outage is not None:
        a, d = cfg.outage
        keep &= ~((k >= round(a * 10)) & (k < round((a + d) * 10)))
    lat, lon, h = ned_to_geodetic(pos[keep], cfg.origin)
    sats = 14 + (rng.integers(0, 4, size=int(keep.sum())))
    return RebuiltTrack(
        utc_ns=t[keep],
        latitude_deg=lat,
        longitude_deg=lon,
        height_m=h,
        gga_quality=quality[keep],
        satellites=sats.astype(np.int64),
        published_epoch=idx[keep].astype(np.int64),
    )
