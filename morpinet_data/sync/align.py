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

import functools
import json
import logging
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from morpinet_data.core.frames import geodetic_to_ned, sensor_to_body
from morpinet_data.core.numerics import cumtrapz
from morpinet_data.core.timebase import NS_PER_S, U32_WRAP, ClockModel, Span
from morpinet_data.errors import MorpinetError
from morpinet_data.mcap.contracts import (
    RawImuStream,
    RawRecording,
    imu_sample_times_ns,
    write_synced_mcap,
)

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

RTK_PERIOD_NS = NS_PER_S // 10
RTK_DT_S = 0.1
SAMPLES_PER_EPOCH = 12
Array = npt.NDArray[np.float64]


class SyncError(MorpinetError):
    """The recording cannot be synchronized (or not with enough confidence)."""


def _names_input(fn: Any) -> Any:
    """Errors of ``fn(rec, ...)`` name the raw MCAP they are about (``rec.path``)."""

    @functools.wraps(fn)
    def wrapper(rec: RawRecording, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(rec, *args, **kwargs)
        except MorpinetError as exc:
            if getattr(rec, "path", None) is not None:
                raise exc.with_path(rec.path) from None
            raise

    return wrapper


@dataclass(frozen=True)
class SyncConfig:
    """Thresholds of the synchronization (units in the names).

    Attributes:
        moving_speed_mps: RTK speed above which an epoch is moving.
        activity_rps: IMU activity (1 s mean of |gyro - median|) above which the
            sensor is moving.
        min_static_s, min_motion_s: shortest static / motion segment kept.
        merge_gap_s: motion segments closer than this are merged.
        medium_half_s, medium_step_s, fine_step_s: refinement search grid.
        min_confidence: least correlation at the peak (refuse below, unless force).
        min_shared_correlation: least peak correlation of the yaw rates of two IMUs
            that share a clock (SampleTimeFine): below it they did not move together
            and the shared clock is refused (unless force or per_sensor).
        min_margin: least relative margin of the coarse peak over the best lag
            more than 1 s away.
        drift_min_motion_s: motion needed to estimate drift.
        drift_segment_s: drift is the slope of the clock offsets fitted on blocks of
            this length, each starting at a moving epoch (and with at least 10 s of
            motion).
        drift_max_ppm: largest drift searched for (sets each block's search range).
        per_sensor: align each IMU on its own even if they share a clock.
        force: write the output even when confidence is too low.
    """

    moving_speed_mps: float = 0.3
    activity_rps: float = 0.1
    min_static_s: float = 3.0
    min_motion_s: float = 3.0
    merge_gap_s: float = 2.0
    medium_half_s: float = 0.4
    medium_step_s: float = 0.005
    fine_step_s: float = 0.0005
    min_confidence: float = 0.6
    min_shared_correlation: float = 0.5
    min_margin: float = 0.1
    drift_min_motion_s: float = 120.0
    drift_segment_s: float = 60.0
    drift_max_ppm: float = 200.0
    per_sensor: bool = False
    force: bool = False

    def __post_init__(self) -> None:
        for name in (
            "moving_speed_mps",
            "activity_rps",
            "medium_half_s",
            "medium_step_s",
            "fine_step_s",
            "drift_min_motion_s",
            "drift_segment_s",
            "drift_max_ppm",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"SyncConfig.{name} must be positive")
        if not 0 <= self.min_confidence <= 1:
            raise ValueError("SyncConfig.min_confidence must be within [0, 1]")


@dataclass
class SyncResult:
    """Everything the synced writer and the report need.

    Attributes:
        epoch_ns: int64 (M,) UTC of the output epochs (10 Hz grid).
        ned_m: float64 (M, 3) NED about ``origin`` (outage epochs interpolated).
        quality: (M,) fix quality per epoch (``none`` in outages).
        interpolated: bool (M,) epochs without a fix (position interpolated).
        origin: WGS84 (lat deg, lon deg, h m) of the NED origin.
        origin_epoch: output epoch index of the origin (first motion epoch).
        imu: IMU id -> (source packet counters (12 M,), body samples (12 M, 6)
            accel m/s^2 and gyro rad/s).
        clocks: one clock model per IMU.
        spans: static, motion and rejected spans.
        report: the JSON-ready report (every number above and the policy).
        curves: correlation curves and aligned series for the plot.
    """

    epoch_ns: npt.NDArray[np.int64]
    ned_m: Array
    quality: list[str]
    interpolated: npt.NDArray[np.bool_]
    origin: tuple[float, float, float]
    origin_epoch: int
    imu: dict[str, tuple[npt.NDArray[np.int64], Array]]
    clocks: dict[str, ClockModel]
    spans: list[Span]
    report: dict[str, Any]
    curves: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------
# small pure helpers


def _segments(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Half-open index ranges where ``mask`` is true."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _moving_mean(y: Array, n: int) -> Array:
    n = max(int(n), 1)
    c = np.concatenate([[0.0], np.cumsum(y)])
    idx = np.arange(y.size)
    lo = np.clip(idx - n // 2, 0, y.size)
    hi = np.clip(idx + n - n // 2, 0, y.size)
    out: Array = (c[hi] - c[lo]) / np.maximum(hi - lo, 1)
    return out


def _wrap(a: Array) -> Array:
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class _ImuSignal:
    t_s: Array  # device seconds from the stream's own reference
    yaw_rps: Array  # yaw rate about body down, bias removed
    heading_int: Array  # C(t) = integral of heading (rad s)
    active: npt.NDArray[np.bool_]
    static: tuple[int, int] | None  # sample range of the static period used
    motion: tuple[int, int]  # sample range of the main motion
    bias_rps: Array
    up_body: Array


def _imu_signal(
    stream: RawImuStream, dev0_ns: int, cfg: SyncConfig, imu_id: str, warnings: list[str]
) -> _ImuSignal:
    t_s = (stream.device_time_ns - dev0_ns) / 1e9
    accel = sensor_to_body(stream.accel_mps2)
    gyro = np.deg2rad(sensor_to_body(stream.gyro_dps))
    period = float(np.median(np.diff(t_s))) if t_s.size > 1 else 1 / 120
    n_win = round(1.0 / period)
    activity = _moving_mean(np.linalg.norm(gyro - np.median(gyro, axis=0), axis=1), n_win)
    active = activity > cfg.activity_rps
    segs = [s for s in _segments(active) if (t_s[s[1] - 1] - t_s[s[0]]) >= 0.2]
    merged: list[list[int]] = []
    for a, b in segs:
        if merged and t_s[a] - t_s[merged[-1][1] - 1] < cfg.merge_gap_s:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    motions = [(a, b) for a, b in merged if t_s[b - 1] - t_s[a] >= cfg.min_motion_s]
    if not motions:
        raise SyncError(
            f"imu {imu_id}: no motion at all (gyro activity never above {cfg.activity_rps} rad/s "
            f"for {cfg.min_motion_s} s; max {activity.max():.3f} rad/s)"
        )
    motion = max(motions, key=lambda s: t_s[s[1] - 1] - t_s[s[0]])
    quiet = [s for s in _segments(~active) if t_s[s[1] - 1] - t_s[s[0]] >= cfg.min_static_s]
    before = [s for s in quiet if s[1] <= motion[0] + 1]
    static = max(before, key=lambda s: s[1] - s[0]) if before else None
    if static is None and quiet:
        static = max(quiet, key=lambda s: s[1] - s[0])
        warnings.append(
            f"imu {imu_id}: no static period before the motion: gyro bias and levelling from the "
            f"static period at {t_s[static[0]]:.1f}-{t_s[static[1] - 1]:.1f} s; the heading filter "
            "will have to level from the accelerometer"
        )
    if static is None:
        warnings.append(
            f"imu {imu_id}: no static period (>= {cfg.min_static_s} s): gyro bias and levelling "
            "taken from the whole recording; syncing on correlation alone"
        )
        bias = np.median(gyro, axis=0)
        up = accel.mean(axis=0)
    else:
        edge = min(n_win, (static[1] - static[0]) // 4)
        sl = slice(static[0] + edge, static[1] - edge)
        bias = gyro[sl].mean(axis=0)
        up = accel[sl].mean(axis=0)
    up = up / np.linalg.norm(up)  # specific force at rest points up (body z is down)
    yaw = -(gyro - bias) @ up
    heading = cumtrapz(yaw, np.diff(t_s))
    return _ImuSignal(
        t_s=t_s,
        yaw_rps=yaw,
        heading_int=cumtrapz(heading, np.diff(t_s)),
        active=active,
        static=static,
        motion=motion,
        bias_rps=bias,
        up_body=up,
    )


@dataclass(frozen=True)
class _RtkGrid:
    utc0_ns: int
    k: npt.NDArray[np.int64]  # grid index of each fix
    n: int  # grid length
    have: npt.NDArray[np.bool_]  # (n,) a fix exists
    quality: npt.NDArray[np.str_]  # (n,) quality, "none" where missing
    ned: Array  # (n, 3) about the first fix, NaN where missing
    speed: Array  # (n,) m/s, NaN where not computable
    speed0: Array  # (n,) m/s, ``speed`` with NaN as 0
    t_s: Array  # (n,) epoch times s from the first fix
    rate: Array  # (n,) course rate rad/s, NaN where not computable
    lat: Array
    lon: Array
    h: Array


def _rtk_grid(rec: RawRecording) -> _RtkGrid:
    t = rec.rtk_utc_ns
    if t.size < 10:
        raise SyncError(f"only {t.size} RTK fixes", path=rec.path)
    utc0 = int(t[0])
    k = np.rint((t - utc0) / RTK_PERIOD_NS).astype(np.int64)
    jitter = np.abs(t - (utc0 + k * RTK_PERIOD_NS))
    if jitter.max() > 5_000_000:
        i = int(np.argmax(jitter))
        raise SyncError(
            f"RTK epoch {i} is {jitter[i] / 1e6:.1f} ms off the 10 Hz grid", path=rec.path
        )
    if np.any(np.diff(k) <= 0):
        raise SyncError("RTK epochs are not strictly increasing", path=rec.path)
    n = int(k[-1]) + 1
    have = np.zeros(n, dtype=bool)
    have[k] = True
    quality = np.full(n, "none", dtype=object)
    quality[k] = rec.quality
    origin = (float(rec.latitude_deg[0]), float(rec.longitude_deg[0]), float(rec.height_m[0]))
    ned = np.full((n, 3), np.nan)
    ned[k] = geodetic_to_ned(rec.latitude_deg, rec.longitude_deg, rec.height_m, origin)
    lat, lon, h = (np.full(n, np.nan) for _ in range(3))
    lat[k], lon[k], h[k] = rec.latitude_deg, rec.longitude_deg, rec.height_m
    good = have & (quality == "fixed")
    p = np.where(good[:, None], ned, np.nan)
    v = np.full((n, 2), np.nan)
    v[1:-1] = (p[2:, :2] - p[:-2, :2]) / (2 * RTK_DT_S)
    speed = np.hypot(v[:, 0], v[:, 1])
    course = np.arctan2(v[:, 1], v[:, 0])  # from north, clockwise (east) positive
    rate = np.full(n, np.nan)
    rate[1:-1] = _wrap(course[2:] - course[:-2]) / (2 * RTK_DT_S)
    return _RtkGrid(
        utc0_ns=utc0,
        k=k,
        n=n,
        have=have,
        quality=quality.astype(str),
        ned=ned,
        speed=speed,
        speed0=np.nan_to_num(speed, nan=0.0),
        t_s=np.arange(n, dtype=np.float64) * RTK_DT_S,
        rate=rate,
        lat=lat,
        lon=lon,
        h=h,
    )


def _op(cum: Array, t_s: Array, tq: Array) -> Array:
    """0.2 s boxcar then 0.2 s central difference of the signal whose integral is ``cum``."""
    d = 2 * RTK_DT_S
    return (
        np.interp(tq + d, t_s, cum) - 2 * np.interp(tq, t_s, cum) + np.interp(tq - d, t_s, cum)
    ) / (d * d)


def _fit(rate: Array, a: Array, b: Array | None) -> tuple[float, float, float, float]:
    """Least squares rate ~ a_coef * a (+ l * b) + c: (sse, corr, l, a_coef)."""
    cols = [a, np.ones_like(a)] if b is None else [a, b, np.ones_like(a)]
    x = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(x, rate, rcond=None)
    fitted = x @ coef
    resid = rate - fitted
    sse = float(resid @ resid)
    sf, sr = float(np.std(fitted)), float(np.std(rate))
    corr = (
        float(np.mean((fitted - fitted.mean()) * (rate - rate.mean())) / (sf * sr))
        if sf > 0 and sr > 0
        else 0.0
    )
    lever = float(coef[1]) if b is not None else 0.0
    return sse, corr, lever, float(coef[0])


def _lead_cum(sig: _ImuSignal, grid: _RtkGrid, off_s: float, cfg: SyncConfig) -> Array:
    """The lever-arm signal's integral for offset ``off_s``.

    The grid's speed (NaN as 0) is interpolated on the grid epochs around the signal's
    own times only (``np.interp`` is local: the same values as over the whole grid), so
    a block of a long recording costs its own length, not the recording's.
    """
    tg, speed_mps = grid.t_s, grid.speed0
    q = sig.t_s + off_s
    a, b = 0, tg.size
    if q.size:
        a = max(int(np.searchsorted(tg, q[0], side="right")) - 1, 0)
        b = min(int(np.searchsorted(tg, q[-1], side="left")) + 1, tg.size)
    v = np.interp(q, tg[a:b], speed_mps[a:b])
    lead = np.where(
        v > cfg.moving_speed_mps, sig.yaw_rps / np.maximum(v, cfg.moving_speed_mps), 0.0
    )
    return cumtrapz(lead, np.diff(sig.t_s))


# A fitted block's clock offset is known to about this (s): the slack of the search
# window it sets for its neighbours (block offsets scatter 0.1-1 ms about the drift line).
_NEIGHBOUR_TOL_S = 0.02


def _offsets(center_s: float, half_s: float, step_s: float) -> Array:
    """The search grid ``center_s - half_s .. center_s + half_s`` in steps of ``step_s`` (s)."""
    out: Array = center_s + np.arange(-half_s, half_s + step_s / 2, step_s)
    return out


def _refine(
    sig: _ImuSignal,
    grid: _RtkGrid,
    use: npt.NDArray[np.bool_] | npt.NDArray[np.int64],
    offs: Array,
    cfg: SyncConfig,
    lead: bool,
) -> tuple[Array, Array]:
    """Fit each clock offset of ``offs`` (s) on the grid epochs ``use`` (a mask or
    indices): the sse (offsets,) and the corr and lever (offsets, 2) of each."""
    out = np.full((offs.size, 3), np.nan)
    r, tg_use = grid.rate[use], grid.t_s[use]
    for i, off in enumerate(offs):
        tq = tg_use - off
        a = _op(sig.heading_int, sig.t_s, tq)
        b = _op(_lead_cum(sig, grid, off, cfg), sig.t_s, tq) if lead else None
        out[i] = _fit(r, a, b)[:3]
    return out[:, 0], out[:, 1:]


def _segment_offsets(
    sig: _ImuSignal,
    grid: _RtkGrid,
    moving_idx: npt.NDArray[np.int64],
    best: float,
    mid_s: float,
    cfg: SyncConfig,
) -> list[tuple[float, float, int]]:
    """Clock offset of each ``drift_segment_s`` block of moving epochs
    (:func:`_motion_blocks`): (offset s, device time s of the block's mean epoch,
    epochs), for blocks of at least 10 s of motion, in time order.

    ``best``, the offset fitted on the whole motion, is the offset of some part of it,
    so a block's offset is within ``drift_max_ppm`` times its distance to the farthest
    moving epoch of ``best``; and within that times their distance (plus
    ``_NEIGHBOUR_TOL_S``) of a block already fitted. The blocks are fitted from the
    middle outwards, each on the medium grid where both bounds allow, then on the fine
    grid within two medium steps of its best: a few offsets per block, so the cost
    grows with the recording's length, not with its square. A block whose medium minimum lies on the edge of its neighbour's
    window is searched again over the whole first bound. Each block is fitted on the
    IMU samples around it only (the cumulative signals restart there; ``_op``'s
    second difference cancels the constant).
    """
    t_epoch = moving_idx * RTK_DT_S
    ppm = cfg.drift_max_ppm * 1e-6
    first_s, last_s = t_epoch[0] - best, t_epoch[-1] - best
    todo = []
    for a, z in _motion_blocks(t_epoch, cfg.drift_segment_s):
        idx = moving_idx[a:z]
        if idx.size * RTK_DT_S >= 10.0:
            todo.append((idx, float(np.mean(idx) * RTK_DT_S - best)))
    todo.sort(key=lambda item: abs(item[1] - mid_s))
    fitted: list[tuple[float, float, int]] = []
    for idx, t_dev in todo:
        half = max(0.02, ppm * max(t_dev - first_s, last_s - t_dev))
        whole = _offsets(best, half, cfg.medium_step_s)
        windows = [whole]
        if fitted:
            near_off, near_t, _ = min(fitted, key=lambda f: abs(f[1] - t_dev))
            reach = ppm * abs(t_dev - near_t) + _NEIGHBOUR_TOL_S
            windows.insert(0, whole[np.abs(whole - near_off) <= reach])
        # The neighbour's window first; the whole bound when that one is all of it, or
        # when its minimum is on its edge (or it has none).
        for offs in windows:
            sub = _around(sig, idx, offs, cfg)
            sse, _ = _refine(sub, grid, idx, offs, cfg, lead=True)
            interior = (
                offs.size >= 3
                and not np.isnan(sse).all()
                and int(np.nanargmin(sse)) not in (0, offs.size - 1)
            )
            if interior or offs.size == whole.size:
                break
        if np.isnan(sse).all():
            continue
        center = float(offs[int(np.nanargmin(sse))])
        fine = _offsets(center, 2 * cfg.medium_step_s, cfg.fine_step_s)
        sse, _ = _refine(sub, grid, idx, fine, cfg, lead=True)
        fitted.append((_parabola_min(fine, sse), t_dev, int(idx.size)))
    return sorted(fitted, key=lambda f: f[1])


def _motion_blocks(t_s: npt.NDArray[np.floating[Any]], length_s: float) -> list[tuple[int, int]]:
    """Index ranges of the sorted epoch times ``t_s`` (s) in blocks of ``length_s``,
    each starting at its first epoch: the first block at the first epoch, the next
    at the first epoch after it ends. A drive that pauses starts a block when it
    moves again, so a block is not cut into a few seconds at each end (a short fit
    leans its own way) and the number of blocks follows the motion."""
    out = []
    a = 0
    while a < t_s.size:
        z = int(np.searchsorted(t_s, t_s[a] + length_s, side="left"))
        out.append((a, z))
        a = z
    return out


def _around(
    sig: _ImuSignal, idx: npt.NDArray[np.int64], offs: Array, cfg: SyncConfig
) -> _ImuSignal:
    """The IMU samples that grid epochs ``idx`` meet at offsets ``offs`` (s), and the
    fine search about them, with 1 s to spare (for ``_op``'s 0.2 s differences)."""
    spare = 1.0 + 3 * cfg.medium_step_s
    top, bottom = (float(offs.max()), float(offs.min())) if offs.size else (0.0, 0.0)
    lo = idx[0] * RTK_DT_S - top - spare
    hi = idx[-1] * RTK_DT_S - bottom + spare
    a, z = np.searchsorted(sig.t_s, [lo, hi])
    return replace(
        sig, t_s=sig.t_s[a:z], yaw_rps=sig.yaw_rps[a:z], heading_int=sig.heading_int[a:z]
    )


def _drifted_offset(
    sig: _ImuSignal,
    grid: _RtkGrid,
    use: npt.NDArray[np.bool_],
    slope: float,
    mid_s: float,
    guess_s: float,
    cfg: SyncConfig,
) -> float:
    """The clock offset (s) at device time ``mid_s`` fitted on the whole motion with
    the IMU's time corrected by the drift ``slope`` (s/s) about ``mid_s``: fine grid
    about ``guess_s``."""
    warped = replace(sig, t_s=sig.t_s + slope * (sig.t_s - mid_s))
    offs = _offsets(guess_s, 3 * cfg.medium_step_s, cfg.fine_step_s)
    sse, _ = _refine(warped, grid, use, offs, cfg, lead=True)
    return guess_s if np.isnan(sse).all() else _parabola_min(offs, sse)


def _weighted_line(
    points: list[tuple[float, float, int]], at_s: float
) -> tuple[float, float, float]:
    """Least-squares line of offset on time, each point weighted by its epochs: its
    slope (s/s), its value at ``at_s`` (s) and the weighted RMS of the offsets about
    it (s)."""
    off, t, w = (np.array(c, dtype=np.float64) for c in zip(*points, strict=True))
    tm, om = np.average(t, weights=w), np.average(off, weights=w)
    slope = float(np.sum(w * (t - tm) * (off - om)) / np.sum(w * (t - tm) ** 2))
    resid = off - om - slope * (t - tm)
    return (
        slope,
        float(om + slope * (at_s - tm)),
        float(np.sqrt(np.average(resid * resid, weights=w))),
    )


def _parabola_min(x: Array, y: Array) -> float:
    i = int(np.nanargmin(y))
    if 0 < i < x.size - 1:
        y0, y1, y2 = y[i - 1], y[i], y[i + 1]
        den = y0 - 2 * y1 + y2
        if den > 0:
            return float(x[i] + 0.5 * (y0 - y2) / den * (x[1] - x[0]))
    return float(x[i])


def _xcorr_full(r: Array, a: Array) -> Array:
    """``np.correlate(r, a, "full")`` by FFT: O(N log N) instead of O(N^2) over every lag."""
    n = r.size + a.size - 1
    size = 1 << max(n - 1, 1).bit_length()
    spec = np.fft.rfft(r, size) * np.conj(np.fft.rfft(a, size))
    circ = np.fft.irfft(spec, size)
    # Lag L = m - (a.size - 1) sits at circular index L mod size.
    out: Array = np.concatenate([circ[size - (a.size - 1) :], circ[: r.size]])
    return out


def _coarse(sig: _ImuSignal, grid: _RtkGrid, use: npt.NDArray[np.bool_]) -> tuple[Array, Array]:
    """Normalized cross-correlation over every lag on the 10 Hz grid: (offsets s, ncc)."""
    tdev = np.arange(sig.t_s[0] + 0.3, sig.t_s[-1] - 0.3, RTK_DT_S)
    a = _op(sig.heading_int, sig.t_s, tdev)
    r = np.where(use, grid.rate, 0.0)
    r = np.where(use, r - r[use].mean(), 0.0)
    a = a - a.mean()
    # off = T_k - tdev_j  -> correlate over j - k
    full = _xcorr_full(r, a)  # index m -> lag (m - (a.size - 1)) in samples of r vs a
    lags = np.arange(full.size) - (a.size - 1)
    norm = np.sqrt((r @ r) * (a @ a)) or 1.0
    offs = lags * RTK_DT_S - tdev[0]
    return offs, full / norm


# ---------------------------------------------------------------------------


def _shared_clock(rec: RawRecording, cfg: SyncConfig) -> tuple[bool, dict[str, int], str]:
    """Whether the IMUs share SampleTimeFine; per-IMU 2**32-us shifts to one unwrap."""
    ids = list(rec.imus)
    ref = rec.imus[ids[0]]
    shifts = {ids[0]: 0}
    spans = {}
    for i in ids:
        s = rec.imus[i]
        shift = 0
        if i != ids[0]:
            diff = int(s.device_time_ns[0] - ref.device_time_ns[0])
            wrap_ns = U32_WRAP * 1000
            shift = -round(diff / wrap_ns) * wrap_ns
            shifts[i] = shift
        spans[i] = (int(s.device_time_ns[0] + shift), int(s.device_time_ns[-1] + shift))
    if len(ids) == 1:
        return True, shifts, "single sensor"
    lo = max(a for a, _ in spans.values())
    hi = min(b for _, b in spans.values())
    statuses = {i: rec.imus[i].metadata.get("sync_status", "unknown") for i in ids}
    explicit_unsynced = any(st.lower() not in ("unknown", "synced", "") for st in statuses.values())
    if hi <= lo:
        if explicit_unsynced or cfg.per_sensor:
            return False, shifts, "per sensor (SyncStatus says not synced)"
        detail = ", ".join(f"imu {i}: {a / 1e9:.1f}-{b / 1e9:.1f} s" for i, (a, b) in spans.items())
        raise SyncError(
            f"IMUs from different sessions: their SampleTimeFine spans do not overlap ({detail}); "
            "if their clocks were never synchronized, pass --per-sensor"
        )
    if cfg.per_sensor or explicit_unsynced:
        return (
            False,
            shifts,
            "per sensor (requested)" if cfg.per_sensor else "per sensor (SyncStatus)",
        )
    period_ns = float(np.median(np.diff(ref.device_time_ns)))
    phases = []
    for i in ids[1:]:
        d = (rec.imus[i].device_time_ns[0] + shifts[i] - ref.device_time_ns[0]) % period_ns
        phases.append(min(d, period_ns - d))
    if max(phases) < 0.05 * period_ns:
        return (
            True,
            shifts,
            "shared SampleTimeFine (DOT sync: overlapping spans, same sample phase)",
        )
    return False, shifts, "per sensor (sample phases differ: clocks not shared)"


def _inter_imu_lag(ref: RawImuStream, other: RawImuStream, shift_ns: int) -> tuple[float, float]:
    """Lag of ``other`` vs ``ref`` (samples, + = other late) on the shared clock, and the peak corr."""
    period = float(np.median(np.diff(ref.device_time_ns)))
    t_o = other.device_time_ns + shift_ns
    lo, hi = max(ref.device_time_ns[0], t_o[0]), min(ref.device_time_ns[-1], t_o[-1])
    grid = np.arange(lo, hi, period)
    g_r = np.interp(grid, ref.device_time_ns, ref.gyro_dps[:, 2])
    g_o = np.interp(grid, t_o, other.gyro_dps[:, 2])
    g_r, g_o = g_r - g_r.mean(), g_o - g_o.mean()
    lags = np.arange(-12, 13)
    n = grid.size
    cc = np.array(
        [
            float(g_r[max(0, -m) : n - max(0, m)] @ g_o[max(0, m) : n - max(0, -m)])
            for m in lags.tolist()
        ]
    ) / (np.linalg.norm(g_r) * np.linalg.norm(g_o) or 1.0)
    # cc[m] pairs ref[t] with other[t + m]: the peak is at m = how late ``other`` is.
    return _parabola_min(lags.astype(float), -cc), float(cc.max())


def _clock_for(
    imu_id: str,
    sig: _ImuSignal,
    dev0_ns: int,
    grid: _RtkGrid,
    cfg: SyncConfig,
    curves: dict[str, Any],
) -> ClockModel:
    good = (grid.quality == "fixed") & np.isfinite(grid.rate) & (grid.speed > cfg.moving_speed_mps)
    if good.sum() < 20:
        vmax = np.nanmax(grid.speed) if np.isfinite(grid.speed).any() else 0.0
        n_fixed = int((grid.quality == "fixed").sum())
        n_moving = int((grid.speed0 > cfg.moving_speed_mps).sum())
        if n_fixed < 20:
            counts = ", ".join(
                f"{q} {int((grid.quality[grid.have] == q).sum())}"
                for q in sorted(set(grid.quality[grid.have].tolist()))
            )
            raise SyncError(
                f"no fixed RTK epochs: {n_fixed} of {int(grid.have.sum())} epochs have an RTK "
                f"fixed solution ({counts}); expected at least 20 moving fixed epochs"
            )
        if n_moving >= 20:
            raise SyncError(
                f"the RTK log moves ({n_moving} epochs above {cfg.moving_speed_mps} m/s) but "
                f"only {int(good.sum())} of them are fixed; expected at least 20 moving fixed epochs"
            )
        raise SyncError(
            f"no motion in the RTK log: {int(good.sum())} moving fixed epochs (speed above "
            f"{cfg.moving_speed_mps} m/s; max {vmax:.2f} m/s)"
        )
    coarse_off, ncc = _coarse(sig, grid, good)
    # Only lags where the IMU motion lands inside the RTK span are physical.
    t_motion = sig.t_s[sig.motion[0]], sig.t_s[sig.motion[1] - 1]
    span = grid.n * RTK_DT_S
    physical = (t_motion[0] + coarse_off > -1.0) & (t_motion[1] + coarse_off < span + 1.0)
    if not physical.any():
        raise SyncError(
            f"imu {imu_id}: no RTK fixes in the IMU's time span (IMU motion lasts "
            f"{t_motion[1] - t_motion[0]:.1f} s, the RTK log {span:.1f} s)"
        )
    ncc_p = np.where(physical, ncc, -np.inf)
    ic = int(np.argmax(ncc_p))
    far = physical & (np.abs(coarse_off - coarse_off[ic]) > 1.0)
    second = float(ncc[far].max()) if far.any() else 0.0
    margin = float((ncc[ic] - max(second, 0.0)) / ncc[ic]) if ncc[ic] > 0 else 0.0
    offs_m = _offsets(float(coarse_off[ic]), cfg.medium_half_s, cfg.medium_step_s)
    sse_m, cl_m = _refine(sig, grid, good, offs_m, cfg, lead=True)
    center = float(offs_m[int(np.nanargmin(sse_m))])
    offs_f = _offsets(center, 3 * cfg.medium_step_s, cfg.fine_step_s)
    sse_f, cl_f = _refine(sig, grid, good, offs_f, cfg, lead=True)
    best = _parabola_min(offs_f, sse_f)
    j = int(np.nanargmin(np.abs(offs_f - best)))
    corr, lever = float(cl_f[j, 0]), float(cl_f[j, 1])
    # The plain yaw-rate fit, for the report (how much the lead term moves the lag).
    offs_n = _offsets(center, cfg.medium_half_s / 2, cfg.medium_step_s)
    sse_n, _ = _refine(sig, grid, good, offs_n, cfg, lead=False)
    plain = _parabola_min(offs_n, sse_n)
    resid = float(np.sqrt(np.nanmin(sse_f) / good.sum()))
    # Motion onsets as a cross-check.
    rtk_moving = np.flatnonzero(grid.speed0 > cfg.moving_speed_mps)
    onset_off = (
        float(rtk_moving[0] * RTK_DT_S - sig.t_s[sig.motion[0]]) if rtk_moving.size else None
    )
    # Drift: the slope of the offsets of short motion segments, when long enough to observe.
    moving_idx = np.flatnonzero(good)
    duration = (moving_idx[-1] - moving_idx[0]) * RTK_DT_S
    mid_s = float(np.mean(moving_idx) * RTK_DT_S - best)
    drift_ppm, observable, blocks, drift_resid, mid_off = 0.0, False, 0, None, best
    if duration >= cfg.drift_min_motion_s:
        segs = _segment_offsets(sig, grid, moving_idx, best, mid_s, cfg)
        if len(segs) >= 2 and segs[-1][1] - segs[0][1] >= cfg.drift_min_motion_s / 2:
            # With a drifting clock the whole motion's fit (``best``) is a compromise
            # between its parts: the offset at the middle is fitted again on the
            # IMU time corrected by the drift, about the blocks' line.
            slope, mid_off, resid_s = _weighted_line(segs, mid_s)
            mid_off = _drifted_offset(sig, grid, good, slope, mid_s, mid_off, cfg)
            drift_ppm, observable = slope * 1e6, True
            blocks, drift_resid = len(segs), resid_s * 1e3
    confidence = (
        max(0.0, corr) * min(1.0, margin / cfg.min_margin) if cfg.min_margin > 0 else max(0.0, corr)
    )
    mid_dev_ns = dev0_ns + round(mid_s * 1e9)
    offset_ns = grid.utc0_ns + round((mid_s + mid_off) * 1e9) - mid_dev_ns
    curves[imu_id] = {
        "coarse_offset_s": coarse_off[physical],
        "coarse_ncc": ncc[physical],
        "medium_offset_s": offs_m,
        "medium_corr": cl_m[:, 0],
        "best_offset_s": best,
        "plain_offset_s": plain,
        "good": good,
        "lever_m": lever,
    }
    return ClockModel(
        imu_id=imu_id,
        offset_ns=int(offset_ns),
        device_mid_ns=int(mid_dev_ns),
        drift_ppm=float(drift_ppm),
        drift_observable=observable,
        drift_blocks=blocks,
        drift_residual_ms=drift_resid,
        method="course rate vs yaw rate with lead term (coarse NCC, then least squares)",
        lever_m=lever,
        correlation=corr,
        coarse_margin=margin,
        residual_rps=resid,
        lag_without_lead_ms=(best - plain) * 1e3,
        onset_offset_ns=(grid.utc0_ns + round(onset_off * 1e9) - dev0_ns)
        if onset_off is not None
        else None,
        confidence=float(confidence),
    )


def _span_list(
    kind_per_epoch: list[tuple[str, str, npt.NDArray[np.bool_]]], epoch_ns: npt.NDArray[np.int64]
) -> list[Span]:
    spans: list[Span] = []
    for kind, reason, mask in kind_per_epoch:
        for a, b in _segments(mask):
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


@_names_input
def synchronize(rec: RawRecording, cfg: SyncConfig | None = None) -> SyncResult:
    """Synchronize a raw recording; see the module docstring for the method.

    Raises:
        SyncError: no motion, no RTK fixes in the IMU span, IMUs from different
            sessions, or confidence below ``cfg.min_confidence`` (unless force).
    """
    cfg = cfg or SyncConfig()
    warnings: list[str] = []
    _check_start_time(rec)
    grid = _rtk_grid(rec)
    shared, shifts, alignment = _shared_clock(rec, cfg)
    ids = list(rec.imus)
    curves: dict[str, Any] = {}
    clocks: dict[str, ClockModel] = {}
    signals: dict[str, _ImuSignal] = {}
    ref_id = ids[0]
    for imu_id in ids if not shared else [ref_id]:
        s = rec.imus[imu_id]
        dev0 = int(s.device_time_ns[0])
        signals[imu_id] = _imu_signal(s, dev0, cfg, imu_id, warnings)
        clocks[imu_id] = _clock_for(imu_id, signals[imu_id], dev0, grid, cfg, curves)
    inter: dict[str, Any] = {}
    if shared:
        base = clocks[ref_id]
        for imu_id in ids[1:]:
            clocks[imu_id] = ClockModel(
                **{
                    **asdict(base),
                    "imu_id": imu_id,
                    "offset_ns": base.offset_ns + shifts[imu_id],
                    "device_mid_ns": base.device_mid_ns - shifts[imu_id],
                    "method": f"shared clock of imu {ref_id}",
                }
            )
            lag, peak = _inter_imu_lag(rec.imus[ref_id], rec.imus[imu_id], shifts[imu_id])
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
    low = [c for c in clocks.values() if c.confidence < cfg.min_confidence]
    if low and not cfg.force:
        c = low[0]
        raise SyncError(
            f"imu {c.imu_id}: sync confidence {c.confidence:.2f} below {cfg.min_confidence} "
            f"(correlation {c.correlation:.2f}, coarse peak margin {c.coarse_margin:.2f}); "
            "check the inputs, or pass --force to write it anyway"
        )
    # --- output grid ------------------------------------------------------------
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
    # --- NED about the first motion epoch -------------------------------------------
    ref = signals[ref_id]
    dev_ref = rec.imus[ref_id].device_time_ns
    motion_ns = clocks[ref_id].to_utc_ns(dev_ref[[ref.motion[0], ref.motion[1] - 1]])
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
    quality = grid.quality[k_out].tolist()
    # --- spans -----------------------------------------------------------------
    motion_mask = np.zeros(m, dtype=bool)
    motion_mask[a:b] = True
    static_mask = np.zeros(m, dtype=bool)
    if ref.static is not None:
        st_ns = clocks[ref_id].to_utc_ns(dev_ref[[ref.static[0], ref.static[1] - 1]])
        static_mask = (epoch_ns >= st_ns[0]) & (epoch_ns + RTK_PERIOD_NS <= st_ns[1]) & ~motion_mask
    outage = ~have
    notfixed = have & ~fixed
    spans = _span_list(
        [
            ("static", "IMU quiet and before the motion: levelling and bias", static_mask),
            ("motion", "IMU active or RTK moving", motion_mask),
            ("rejected", "RTK outage (no fix; position interpolated)", outage),
            ("rejected", "RTK float or worse fix", notfixed),
            ("rejected", "IMU packet gap (samples missing near the grid time)", gap_epoch),
        ],
        epoch_ns,
    )
    report = {
        "recording": rec.name,
        "imu_alignment": alignment,
        "reference_imu": ref_id,
        "inter_imu": inter,
        "clocks": {i: asdict(c) for i, c in clocks.items()},
        "grid_policy": {
            "policy": "nearest raw sample to T_k + j/120 s on the RTK 10 Hz UTC grid; no resampling",
            "why": "keeps raw values (bit-exact with the publisher's slices) and traceable to CSV lines",
            "worst_misalignment_ms": {i: w / 1e6 for i, w in worst.items()},
            "non_consecutive_steps": repeats,
        },
        "epochs": int(m),
        "start_ns": int(epoch_ns[0]),
        "ned_origin": {
            "epoch": origin_epoch,
            "utc_ns": int(epoch_ns[origin_epoch]),
            "latitude_deg": origin[0],
            "longitude_deg": origin[1],
            "height_m": origin[2],
            "kind": "first fixed epoch of the motion span",
            "library": "pymap3d geodetic2ned (WGS84)",
        },
        "spans": [asdict(s) for s in spans],
        "warnings": warnings,
        "config": asdict(cfg),
    }
    for w in warnings:
        log.warning("%s", w)
    moving_fixed = (grid.quality == "fixed") & (grid.speed0 > cfg.moving_speed_mps)
    curves["epoch_rate"] = np.where(moving_fixed[k_out], grid.rate[k_out], np.nan)
    curves["epoch_ns"] = epoch_ns
    curves["ref"] = ref_id
    curves["model_rate"] = _model_rate(signals[ref_id], clocks[ref_id], rec.imus[ref_id], epoch_ns)
    return SyncResult(
        epoch_ns=epoch_ns,
        ned_m=ned,
        quality=quality,
        interpolated=~have,
        origin=origin,
        origin_epoch=origin_epoch,
        imu=imu_out,
        clocks=clocks,
        spans=spans,
        report=json.loads(json.dumps(report)),
        curves=curves,
    )


def _model_rate(
    sig: _ImuSignal, clock: ClockModel, stream: RawImuStream, epoch_ns: npt.NDArray[np.int64]
) -> Array:
    """The IMU yaw rate through the same operator, on the output epochs (for the plot)."""
    utc_s = (clock.to_utc_ns(stream.device_time_ns) - epoch_ns[0]) / 1e9
    tq = (epoch_ns - epoch_ns[0]) / 1e9
    return _op(sig.heading_int, utc_s, tq)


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
