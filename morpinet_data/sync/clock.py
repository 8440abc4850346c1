"""The clock fit: one clock model per IMU (or one shared), from the yaw and course rates.

See :mod:`morpinet_data.sync.align` for the method (coarse cross-correlation, then the
medium and fine least squares, drift from 60 s blocks of motion).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from morpinet_data.core.numerics import cumtrapz
from morpinet_data.core.timebase import U32_WRAP, ClockModel
from morpinet_data.mcap.raw import RawImuStream, RawRecording
from morpinet_data.sync.config import RTK_DT_S, SyncConfig, SyncError
from morpinet_data.sync.signals import ImuSignal, RtkGrid

Array = npt.NDArray[np.float64]


def rate_operator(cum: Array, t_s: Array, tq: Array) -> Array:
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


def _lead_cum(sig: ImuSignal, grid: RtkGrid, off_s: float, cfg: SyncConfig) -> Array:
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
    sig: ImuSignal,
    grid: RtkGrid,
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
        a = rate_operator(sig.heading_int, sig.t_s, tq)
        b = rate_operator(_lead_cum(sig, grid, off, cfg), sig.t_s, tq) if lead else None
        out[i] = _fit(r, a, b)[:3]
    return out[:, 0], out[:, 1:]


def _segment_offsets(
    sig: ImuSignal,
    grid: RtkGrid,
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
    IMU samples around it only (the cumulative signals restart there; ``rate_operator``'s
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


def _around(sig: ImuSignal, idx: npt.NDArray[np.int64], offs: Array, cfg: SyncConfig) -> ImuSignal:
    """The IMU samples that grid epochs ``idx`` meet at offsets ``offs`` (s), and the
    fine search about them, with 1 s to spare (for ``rate_operator``'s 0.2 s differences)."""
    spare = 1.0 + 3 * cfg.medium_step_s
    top, bottom = (float(offs.max()), float(offs.min())) if offs.size else (0.0, 0.0)
    lo = idx[0] * RTK_DT_S - top - spare
    hi = idx[-1] * RTK_DT_S - bottom + spare
    a, z = np.searchsorted(sig.t_s, [lo, hi])
    return replace(
        sig, t_s=sig.t_s[a:z], yaw_rps=sig.yaw_rps[a:z], heading_int=sig.heading_int[a:z]
    )


def _drifted_offset(
    sig: ImuSignal,
    grid: RtkGrid,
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


def _coarse(sig: ImuSignal, grid: RtkGrid, use: npt.NDArray[np.bool_]) -> tuple[Array, Array]:
    """Normalized cross-correlation over every lag on the 10 Hz grid: (offsets s, ncc)."""
    tdev = np.arange(sig.t_s[0] + 0.3, sig.t_s[-1] - 0.3, RTK_DT_S)
    a = rate_operator(sig.heading_int, sig.t_s, tdev)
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


def shared_clock(rec: RawRecording, cfg: SyncConfig) -> tuple[bool, dict[str, int], str]:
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


def inter_imu_lag(ref: RawImuStream, other: RawImuStream, shift_ns: int) -> tuple[float, float]:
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


def _moving_fixed(grid: RtkGrid, cfg: SyncConfig) -> npt.NDArray[np.bool_]:
    """The grid epochs the fit uses: RTK fixed, with a course rate, moving.

    Raises:
        SyncError: fewer than 20 such epochs, saying whether fixes or motion are missing.
    """
    fixed = grid.quality == "fixed"
    good = np.asarray(fixed & np.isfinite(grid.rate) & (grid.speed > cfg.moving_speed_mps), bool)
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
    return good


def _coarse_peak(
    imu_id: str, sig: ImuSignal, grid: RtkGrid, good: npt.NDArray[np.bool_]
) -> tuple[Array, Array, npt.NDArray[np.bool_], float, float]:
    """The coarse NCC lags (s), their NCC, which are physical, the best lag (s) and its margin.

    Raises:
        SyncError: no lag puts the IMU's motion inside the RTK log's span.
    """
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
    return coarse_off, ncc, physical, float(coarse_off[ic]), margin


def _drift(
    sig: ImuSignal, grid: RtkGrid, good: npt.NDArray[np.bool_], best: float, cfg: SyncConfig
) -> tuple[float, float, float, bool, int, float | None]:
    """Middle of the motion on the IMU clock (s), offset there (s), drift (ppm), observable,
    motion blocks and their residual (ms): the slope of the offsets of short motion
    segments, when the motion is long enough to observe it (else no drift, ``best``)."""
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
    return mid_s, mid_off, drift_ppm, observable, blocks, drift_resid


def clock_for(
    imu_id: str,
    sig: ImuSignal,
    dev0_ns: int,
    grid: RtkGrid,
    cfg: SyncConfig,
    curves: dict[str, Any],
) -> ClockModel:
    """IMU ``imu_id``'s clock model: coarse NCC of course rate vs yaw rate, then least
    squares with a lead term (medium, fine), the drift, and the fit's curves into ``curves``.

    Raises:
        SyncError: too few moving fixed epochs, or no physical lag.
    """
    good = _moving_fixed(grid, cfg)
    coarse_off, ncc, physical, coarse_best, margin = _coarse_peak(imu_id, sig, grid, good)
    offs_m = _offsets(coarse_best, cfg.medium_half_s, cfg.medium_step_s)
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
    mid_s, mid_off, drift_ppm, observable, blocks, drift_resid = _drift(sig, grid, good, best, cfg)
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
