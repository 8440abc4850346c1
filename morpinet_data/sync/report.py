"""The synchronization's evidence: its spans (static, motion, rejected) and the JSON report
that the synced MCAP's ``sync_report`` record and ``reports/sync/<rec>.json`` carry."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict

import numpy as np
import numpy.typing as npt

from morpinet_data.core.timebase import ClockModel, Span
from morpinet_data.mcap.raw import RawImuStream, RawRecording
from morpinet_data.sync.clock import rate_operator
from morpinet_data.sync.config import RTK_PERIOD_NS, SyncConfig
from morpinet_data.sync.grid import NedTrack, OutputGrid
from morpinet_data.sync.signals import ImuSignal, segments

__all__ = ["model_rate", "span_list", "spans_of", "sync_report"]

Array = npt.NDArray[np.float64]


def span_list(
    kind_per_epoch: list[tuple[str, str, npt.NDArray[np.bool_]]], epoch_ns: npt.NDArray[np.int64]
) -> list[Span]:
    spans: list[Span] = []
    for kind, reason, mask in kind_per_epoch:
        for a, b in segments(mask):
            spans.append(
                Span(
                    kind=kind,
                    start_epoch=a,
                    end_epoch=b,
                    start_ns=int(epoch_ns[a]),
                    end_ns=int(epoch_ns[b - 1]) + RTK_PERIOD_NS,
                    reason=reason,
                )
            )
    return sorted(spans, key=lambda s: (s.start_epoch, s.kind))


def spans_of(
    rec: RawRecording,
    ref_id: str,
    ref: ImuSignal,
    clock: ClockModel,
    out: OutputGrid,
    ned: NedTrack,
) -> list[Span]:
    """The static span (IMU quiet before the motion), the motion span and the rejected
    spans (RTK outages, float fixes, packet gaps) on the output epochs."""
    epoch_ns = out.epoch_ns
    m = epoch_ns.size
    a, b = ned.motion
    motion_mask = np.zeros(m, dtype=bool)
    motion_mask[a:b] = True
    static_mask = np.zeros(m, dtype=bool)
    if ref.static is not None:
        dev_ref = rec.imus[ref_id].device_time_ns
        st_ns = clock.to_utc_ns(dev_ref[[ref.static[0], ref.static[1] - 1]])
        static_mask = (epoch_ns >= st_ns[0]) & (epoch_ns + RTK_PERIOD_NS <= st_ns[1]) & ~motion_mask
    outage = ~ned.have
    notfixed = ned.have & ~ned.fixed
    return span_list(
        [
            ("static", "IMU quiet and before the motion: levelling and bias", static_mask),
            ("motion", "IMU active or RTK moving", motion_mask),
            ("rejected", "RTK outage (no fix; position interpolated)", outage),
            ("rejected", "RTK float or worse fix", notfixed),
            ("rejected", "IMU packet gap (samples missing near the grid time)", out.gap_epoch),
        ],
        epoch_ns,
    )


def sync_report(
    rec: RawRecording,
    alignment: str,
    ref_id: str,
    inter: Mapping[str, object],
    clocks: Mapping[str, ClockModel],
    out: OutputGrid,
    ned: NedTrack,
    spans: Sequence[Span],
    warnings: Sequence[str],
    cfg: SyncConfig,
) -> dict[str, object]:
    """The report of one synchronization: every number of the result and the policy."""
    epoch_ns = out.epoch_ns
    return {
        "recording": rec.name,
        "imu_alignment": alignment,
        "reference_imu": ref_id,
        "inter_imu": dict(inter),
        "clocks": {i: asdict(c) for i, c in clocks.items()},
        "grid_policy": {
            "policy": "nearest raw sample to T_k + j/120 s on the RTK 10 Hz UTC grid; no resampling",
            "why": "keeps raw values (bit-exact with the publisher's slices) and traceable to CSV lines",
            "worst_misalignment_ms": {i: w / 1e6 for i, w in out.worst_ns.items()},
            "non_consecutive_steps": out.repeats,
        },
        "epochs": int(epoch_ns.size),
        "start_ns": int(epoch_ns[0]),
        "ned_origin": {
            "epoch": ned.origin_epoch,
            "utc_ns": int(epoch_ns[ned.origin_epoch]),
            "latitude_deg": ned.origin[0],
            "longitude_deg": ned.origin[1],
            "height_m": ned.origin[2],
            "kind": "first fixed epoch of the motion span",
            "library": "pymap3d geodetic2ned (WGS84)",
        },
        "spans": [asdict(s) for s in spans],
        "warnings": list(warnings),
        "config": asdict(cfg),
    }


def model_rate(
    sig: ImuSignal, clock: ClockModel, stream: RawImuStream, epoch_ns: npt.NDArray[np.int64]
) -> Array:
    """The IMU yaw rate through the same operator, on the output epochs (for the plot)."""
    utc_s = (clock.to_utc_ns(stream.device_time_ns) - epoch_ns[0]) / 1e9
    tq = (epoch_ns - epoch_ns[0]) / 1e9
    return rate_operator(sig.heading_int, utc_s, tq)
