"""The output grid of the synchronization: RTK 10 Hz UTC epochs, 12 raw samples each, and
the RTK positions as NED about the first fixed epoch of the motion.

Grid policy: sample ``j`` of epoch ``k`` is the raw sample **nearest** to
``T_k + j / 120 s`` (no resampling, so values are the raw samples and ``packet_counter``
traces each to its CSV line); a sample farther than half a period (5 % slack) is a packet
gap and rejects its epoch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from morpinet_data.core.frames import geodetic_to_ned, sensor_to_body
from morpinet_data.core.timebase import ClockModel
from morpinet_data.mcap.raw import RawRecording
from morpinet_data.mcap.synced import imu_sample_times_ns
from morpinet_data.sync.config import RTK_PERIOD_NS, SAMPLES_PER_EPOCH, SyncConfig, SyncError
from morpinet_data.sync.signals import ImuSignal, RtkGrid

__all__ = ["NedTrack", "OutputGrid", "ned_about_motion", "output_grid"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class OutputGrid:
    """The output epochs and each IMU's samples on them.

    Attributes:
        k_out: (M,) the RTK grid index of each output epoch.
        epoch_ns: int64 (M,) UTC of the output epochs.
        imu: IMU id -> (packet counters (12 M,), body samples (12 M, 6): accel m/s^2,
            gyro rad/s).
        gap_epoch: bool (M,) epochs with a packet gap in some IMU.
        worst_ns: IMU id -> the worst misalignment of a kept sample (ns).
        repeats: IMU id -> steps between grid samples that are not one raw sample.
    """

    k_out: npt.NDArray[np.int64]
    epoch_ns: npt.NDArray[np.int64]
    imu: dict[str, tuple[npt.NDArray[np.int64], Array]]
    gap_epoch: npt.NDArray[np.bool_]
    worst_ns: dict[str, float]
    repeats: dict[str, int]


def output_grid(rec: RawRecording, clocks: Mapping[str, ClockModel], grid: RtkGrid) -> OutputGrid:
    """The RTK epochs inside every IMU's aligned span, and the nearest raw samples.

    Raises:
        SyncError: fewer than 3 RTK epochs in the IMUs' common span.
    """
    ids = list(rec.imus)
    utc = {i: clocks[i].to_utc_ns(rec.imus[i].device_time_ns) for i in ids}
    period_ns = {i: float(np.median(np.diff(rec.imus[i].device_time_ns))) for i in ids}
    first = max(int(u[0]) for u in utc.values())
    last = min(int(u[-1]) for u in utc.values())
    k_all = np.arange(grid.n)
    t_all = grid.utc0_ns + k_all * RTK_PERIOD_NS
    inside = (t_all - 0.5 * min(period_ns.values()) >= first) & (
        t_all + RTK_PERIOD_NS - 1.5 * max(period_ns.values()) <= last
    )
    if inside.sum() < 3:
        raise SyncError("no RTK fixes in the IMU's time span after alignment")
    k_out = k_all[inside]
    epoch_ns = t_all[inside]
    m = epoch_ns.size
    grid_t = imu_sample_times_ns(SAMPLES_PER_EPOCH * m, epoch_ns)
    imu_out: dict[str, tuple[npt.NDArray[np.int64], Array]] = {}
    gap_epoch = np.zeros(m, dtype=bool)
    worst: dict[str, float] = {}
    repeats: dict[str, int] = {}
    for i in ids:
        u = utc[i]
        j = np.clip(np.searchsorted(u, grid_t), 1, u.size - 1)
        nearest = np.where(np.abs(u[j - 1] - grid_t) <= np.abs(u[j] - grid_t), j - 1, j)
        mis = (u[nearest] - grid_t).astype(np.float64)
        gap = np.abs(mis) > 0.5 * period_ns[i] * 1.05
        gap_epoch |= gap.reshape(m, SAMPLES_PER_EPOCH).any(axis=1)
        ok = ~gap
        worst[i] = float(np.abs(mis[ok]).max()) if ok.any() else float("nan")
        repeats[i] = int((np.diff(nearest) != 1).sum())
        s = rec.imus[i]
        body = np.column_stack(
            [sensor_to_body(s.accel_mps2[nearest]), np.deg2rad(sensor_to_body(s.gyro_dps[nearest]))]
        )
        imu_out[i] = (s.packet_counter[nearest], body)
    return OutputGrid(k_out, epoch_ns, imu_out, gap_epoch, worst, repeats)


@dataclass(frozen=True)
class NedTrack:
    """The RTK positions on the output epochs.

    Attributes:
        ned_m: (M, 3) NED about ``origin`` (outage epochs interpolated).
        origin: WGS84 (lat deg, lon deg, h m) of the first fixed epoch of the motion.
        origin_epoch: its output epoch.
        motion: (a, b) the output epochs of the motion span.
        have, fixed: bool (M,) epochs with a fix, with a fixed one.
        quality: (M,) fix quality per epoch.
    """

    ned_m: Array
    origin: tuple[float, float, float]
    origin_epoch: int
    motion: tuple[int, int]
    have: npt.NDArray[np.bool_]
    fixed: npt.NDArray[np.bool_]
    quality: Sequence[str]


def ned_about_motion(
    rec: RawRecording,
    ref_id: str,
    ref: ImuSignal,
    clock: ClockModel,
    grid: RtkGrid,
    out: OutputGrid,
    cfg: SyncConfig,
) -> NedTrack:
    """NED about the first fixed epoch of the motion span (the reference IMU's motion,
    widened to the RTK's moving epochs).

    Raises:
        SyncError: no fixed RTK epoch in the motion span.
    """
    k_out, epoch_ns = out.k_out, out.epoch_ns
    m = epoch_ns.size
    dev_ref = rec.imus[ref_id].device_time_ns
    motion_ns = clock.to_utc_ns(dev_ref[[ref.motion[0], ref.motion[1] - 1]])
    speed_out = np.nan_to_num(grid.speed[k_out])
    moving_rtk = speed_out > cfg.moving_speed_mps
    mv = np.flatnonzero(moving_rtk)
    imu_a = int(np.searchsorted(epoch_ns, motion_ns[0], side="right")) - 1
    imu_b = int(np.searchsorted(epoch_ns, motion_ns[1], side="left"))
    a = max(0, min(imu_a, int(mv[0]) if mv.size else imu_a))
    b = min(m, max(imu_b, int(mv[-1]) + 1 if mv.size else imu_b))
    have = grid.have[k_out]
    fixed = have & (grid.quality[k_out] == "fixed")
    cand = np.flatnonzero(fixed[a:])
    if cand.size == 0:
        raise SyncError("no fixed RTK epoch in the motion span")
    origin_epoch = a + int(cand[0])
    kk = k_out[origin_epoch]
    origin = (float(grid.lat[kk]), float(grid.lon[kk]), float(grid.h[kk]))
    ned = np.full((m, 3), np.nan)
    ned[have] = geodetic_to_ned(
        grid.lat[k_out][have], grid.lon[k_out][have], grid.h[k_out][have], origin
    )
    idx = np.arange(m)
    for axis in range(3):
        ned[~have, axis] = np.interp(idx[~have], idx[have], ned[have, axis])
    return NedTrack(ned, origin, origin_epoch, (a, b), have, fixed, grid.quality[k_out].tolist())
