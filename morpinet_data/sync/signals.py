"""The two signals the clock fit compares: the IMU's yaw rate and the RTK course rate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from morpinet_data.core.frames import geodetic_to_ned, sensor_to_body
from morpinet_data.core.numerics import cumtrapz
from morpinet_data.mcap.raw import RawImuStream, RawRecording
from morpinet_data.sync.config import RTK_DT_S, RTK_PERIOD_NS, SyncConfig, SyncError

Array = npt.NDArray[np.float64]

# ---------------------------------------------------------------------------
# small pure helpers


def segments(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Half-open index ranges where ``mask`` is true."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def moving_mean(y: Array, n: int) -> Array:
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
class ImuSignal:
    t_s: Array  # device seconds from the stream's own reference
    yaw_rps: Array  # yaw rate about body down, bias removed
    heading_int: Array  # C(t) = integral of heading (rad s)
    active: npt.NDArray[np.bool_]
    static: tuple[int, int] | None  # sample range of the static period used
    motion: tuple[int, int]  # sample range of the main motion
    bias_rps: Array
    up_body: Array


def imu_signal(
    stream: RawImuStream, dev0_ns: int, cfg: SyncConfig, imu_id: str, warnings: list[str]
) -> ImuSignal:
    t_s = (stream.device_time_ns - dev0_ns) / 1e9
    accel = sensor_to_body(stream.accel_mps2)
    gyro = np.deg2rad(sensor_to_body(stream.gyro_dps))
    period = float(np.median(np.diff(t_s))) if t_s.size > 1 else 1 / 120
    n_win = round(1.0 / period)
    activity = moving_mean(np.linalg.norm(gyro - np.median(gyro, axis=0), axis=1), n_win)
    active = activity > cfg.activity_rps
    segs = [s for s in segments(active) if (t_s[s[1] - 1] - t_s[s[0]]) >= 0.2]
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
    quiet = [s for s in segments(~active) if t_s[s[1] - 1] - t_s[s[0]] >= cfg.min_static_s]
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
    return ImuSignal(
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
class RtkGrid:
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


def rtk_grid(rec: RawRecording) -> RtkGrid:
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
    return RtkGrid(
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
