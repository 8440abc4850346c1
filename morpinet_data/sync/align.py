"""IMU <-> RTK synchronization from the signals alone (``morpinet-data sync``).

Clocks. Each DOT sensor logs on its device clock (unwrapped SampleTimeFine, ns);
the RTK log is on UTC. Sensors synchronized by the DOT app share SampleTimeFine:
that is detected from the data (overlapping spans and the same sample phase) and
checked with the signals (cross-correlating the sensors' yaw rates). Then one
clock model serves every sensor; otherwise each sensor is aligned on its own.

The clock model ``utc = device + offset + drift * (device - device_mid)`` is
found in three steps, each on the same signal: the **course rate** of the RTK
antenna (from central differences of NED positions, rad/s) against the body
**yaw rate** (gyro projected on the static gravity direction, body z down,
rad/s, bias from the static period), with the same linear operator (0.2 s
boxcar, 0.2 s central difference) applied to both:

1. coarse: normalized cross-correlation on the 10 Hz grid over every lag;
2. medium (5 ms steps, +-0.4 s) and fine (0.5 ms steps): least squares of
   ``course_rate = a * op(heading) + l * op(yaw_rate / speed) + c``.

The ``l`` term models why course is not heading: the antenna's velocity at a
point ``l`` ahead of the rear axle leads the body heading by ``atan(l w / v)``
(about ``l / v`` seconds); without it the lag lands ~150 ms late on trajectory g.
``l`` (m) is reported. Drift, when the motion spans long enough to observe it
(``drift_min_motion_s``), is the weighted least-squares slope of the offsets fitted
on each 60 s block of motion alone; else reported as not observable (0). (One fit
per half of the motion picked one block's offset where the offset moved within the
half: -62 ppm for a 40 ppm clock over 12 min.)

Grid policy: the output keeps the RTK 10 Hz UTC grid; sample ``j`` of epoch
``k`` is the raw sample **nearest** to ``T_k + j / 120 s`` (no resampling, so
values are the raw samples and ``packet_counter`` traces each to its CSV line).
The worst misalignment this leaves is reported (at most half a sample unless a
packet gap; gap epochs are rejected).
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from morpinet_data.core.timebase import NS_PER_S, ClockModel, Span
from morpinet_data.mcap.raw import RawRecording
from morpinet_data.mcap.synced import write_synced_mcap
from morpinet_data.sync.clock import clock_for, inter_imu_lag, shared_clock
from morpinet_data.sync.config import SyncConfig, SyncError, SyncResult, names_input
from morpinet_data.sync.grid import ned_about_motion, output_grid
from morpinet_data.sync.report import model_rate, spans_of, sync_report
from morpinet_data.sync.signals import ImuSignal, imu_signal, rtk_grid

__all__ = [
    "ClockModel",
    "Span",
    "SyncConfig",
    "SyncError",
    "SyncResult",
    "synchronize",
    "write_sync_result",
]

log = logging.getLogger(__name__)


_START_FORMATS = (
    "%Y-%m-%d %H:%M:%S",
    "%Y-%m-%d_%H:%M:%S",
    "%Y-%m-%dT%H:%M:%S",
    "%Y/%m/%d %H:%M:%S",
    "%d/%m/%Y %H:%M:%S",
    "%Y-%m-%d %H:%M:%S.%f",
)


def _check_start_time(rec: RawRecording) -> None:
    """Refuse an RTK log far from the DOT export's wall-clock StartTime (any time zone)."""
    import datetime as dt

    for imu_id, pre in rec.dot_preamble.items():
        text = str(pre.get("StartTime", "")).strip()
        if not text:
            continue
        for fmt in _START_FORMATS:
            try:
                start = dt.datetime.strptime(text, fmt).replace(tzinfo=dt.UTC)
                break
            except ValueError:
                continue
        else:
            continue
        s = rec.imus[imu_id]
        t0 = int(start.timestamp()) * NS_PER_S
        dur = int(s.device_time_ns[-1] - s.device_time_ns[0])
        zone = 14 * 3600 * NS_PER_S  # local time, zone unknown: +-14 h
        lo, hi = t0 - zone, t0 + dur + zone
        if rec.rtk_utc_ns[-1] < lo or rec.rtk_utc_ns[0] > hi:
            a = np.datetime64(int(rec.rtk_utc_ns[0]), "ns").astype("datetime64[s]")
            b = np.datetime64(int(rec.rtk_utc_ns[-1]), "ns").astype("datetime64[s]")
            raise SyncError(
                f"no RTK fixes in the IMU's time span: imu {imu_id} export started {text} "
                f"(local time, any zone), the RTK log covers {a}Z to {b}Z"
            )


def _shared_clocks(
    rec: RawRecording,
    clocks: dict[str, ClockModel],
    ref_id: str,
    shifts: dict[str, int],
    cfg: SyncConfig,
    warnings: list[str],
) -> dict[str, dict[str, float | bool]]:
    """The clock of every other IMU that shares the reference's SampleTimeFine (added to
    ``clocks``), each checked by cross-correlating its yaw rate with the reference's.

    Raises:
        SyncError: the yaw rates do not correlate (not the same motion), unless force.
    """
    inter: dict[str, dict[str, float | bool]] = {}
    base = clocks[ref_id]
    for imu_id in list(rec.imus)[1:]:
        clocks[imu_id] = ClockModel(
            **{
                **asdict(base),
                "imu_id": imu_id,
                "offset_ns": base.offset_ns + shifts[imu_id],
                "device_mid_ns": base.device_mid_ns - shifts[imu_id],
                "method": f"shared clock of imu {ref_id}",
            }
        )
        lag, peak = inter_imu_lag(rec.imus[ref_id], rec.imus[imu_id], shifts[imu_id])
        inter[imu_id] = {
            "lag_samples_vs_ref": lag,
            "peak_correlation": peak,
            "min_correlation": cfg.min_shared_correlation,
            "correlates": peak >= cfg.min_shared_correlation,
        }
        if peak < cfg.min_shared_correlation:
            text = (
                f"imu {imu_id}: SampleTimeFine says it shares the clock of imu {ref_id}, but "
                f"their yaw rates do not correlate (peak {peak:.3f}, expected >= "
                f"{cfg.min_shared_correlation}): not the same motion; pass --per-sensor to "
                "align each on its own"
            )
            if not cfg.force:
                raise SyncError(text)
            warnings.append(text)
        if abs(lag) > 1.5:
            warnings.append(
                f"imu {imu_id}: SampleTimeFine says shared clock, but its yaw rate "
                f"lags imu {ref_id} by {lag:.1f} samples"
            )
    return inter


def _check_confidence(clocks: dict[str, ClockModel], cfg: SyncConfig) -> None:
    low = [c for c in clocks.values() if c.confidence < cfg.min_confidence]
    if low and not cfg.force:
        c = low[0]
        raise SyncError(
            f"imu {c.imu_id}: sync confidence {c.confidence:.2f} below {cfg.min_confidence} "
            f"(correlation {c.correlation:.2f}, coarse peak margin {c.coarse_margin:.2f}); "
            "check the inputs, or pass --force to write it anyway"
        )


@names_input
def synchronize(rec: RawRecording, cfg: SyncConfig | None = None) -> SyncResult:
    """Synchronize a raw recording; see the module docstring for the method.

    Raises:
        SyncError: no motion, no RTK fixes in the IMU span, IMUs from different
            sessions, or confidence below ``cfg.min_confidence`` (unless force).
    """
    cfg = cfg or SyncConfig()
    warnings: list[str] = []
    _check_start_time(rec)
    grid = rtk_grid(rec)
    shared, shifts, alignment = shared_clock(rec, cfg)
    ids = list(rec.imus)
    curves: dict[str, Any] = {}
    clocks: dict[str, ClockModel] = {}
    signals: dict[str, ImuSignal] = {}
    ref_id = ids[0]
    for imu_id in ids if not shared else [ref_id]:
        s = rec.imus[imu_id]
        dev0 = int(s.device_time_ns[0])
        signals[imu_id] = imu_signal(s, dev0, cfg, imu_id, warnings)
        clocks[imu_id] = clock_for(imu_id, signals[imu_id], dev0, grid, cfg, curves)
    inter = _shared_clocks(rec, clocks, ref_id, shifts, cfg, warnings) if shared else {}
    _check_confidence(clocks, cfg)
    out = output_grid(rec, clocks, grid)
    ref = signals[ref_id]
    ned = ned_about_motion(rec, ref_id, ref, clocks[ref_id], grid, out, cfg)
    spans = spans_of(rec, ref_id, ref, clocks[ref_id], out, ned)
    report = sync_report(rec, alignment, ref_id, inter, clocks, out, ned, spans, warnings, cfg)
    for w in warnings:
        log.warning("%s", w)
    moving_fixed = (grid.quality == "fixed") & (grid.speed0 > cfg.moving_speed_mps)
    curves["epoch_rate"] = np.where(moving_fixed[out.k_out], grid.rate[out.k_out], np.nan)
    curves["epoch_ns"] = out.epoch_ns
    curves["ref"] = ref_id
    curves["model_rate"] = model_rate(ref, clocks[ref_id], rec.imus[ref_id], out.epoch_ns)
    return SyncResult(
        epoch_ns=out.epoch_ns,
        ned_m=ned.ned_m,
        quality=list(ned.quality),
        interpolated=~ned.have,
        origin=ned.origin,
        origin_epoch=ned.origin_epoch,
        imu=out.imu,
        clocks=clocks,
        spans=spans,
        report=json.loads(json.dumps(report)),
        curves=curves,
    )


def write_sync_result(out: Path, rec: RawRecording, result: SyncResult) -> None:
    """Write a synchronization result in the synced contract (atomically)."""
    write_synced_mcap(
        out,
        rec,
        result.epoch_ns,
        result.ned_m,
        result.quality,
        result.interpolated,
        result.imu,
        result.origin,
        int(result.epoch_ns[result.origin_epoch]),
        result.report,
    )
