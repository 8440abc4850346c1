"""MoRPI-A and MoRPI-G: peak-to-peak Weinberg steps with a calibrated gain.

Peaks of a periodic signal mark the robot's slithering periods:

* MoRPI-A: the lateral specific force ``fy`` (body y, m/s^2), peaks with
  distance 100 samples, prominence 0.9, width 65, rel_height 1;
* MoRPI-G: the yaw rate ``gz`` (body z, rad/s), peaks with height 0.25,
  prominence 0.3, distance 110, rel_height 0.5.

Between successive peaks the step is ``G * (max - min) ** 0.25`` of that signal
(Weinberg); the gain ``G`` is the GT path length of the gain crops over the sum
of their terms (``calibrate_gain``). Each step moves along the mean heading over
the step (the heading shared with MoRPINet). A step whose heading changes by
more than the turn threshold (45 deg) is counted as a turn in the result; the
public description gives no more of its use, so it does not change the step.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt

__all__ = [
    "MODES",
    "MorpiMode",
    "MorpiSteps",
    "calibrate_gain",
    "morpi_steps",
    "morpi_track",
    "publisher_step_samples",
]

Array = npt.NDArray[np.float64]


class MorpiMode(StrEnum):
    """The signal MoRPI detects steps in (``MoRPI-A``, ``MoRPI-G``)."""

    ACCEL = "A"  # fy, m/s^2
    GYRO = "G"  # gz, rad/s


MODES: dict[str, dict[str, float]] = {
    MorpiMode.ACCEL: {"distance": 100, "prominence": 0.9, "width": 65, "rel_height": 1.0},
    MorpiMode.GYRO: {"height": 0.25, "prominence": 0.3, "distance": 110, "rel_height": 0.5},
}
TURN_THRESHOLD_RAD = np.deg2rad(45.0)


def _signal(imu: Array, mode: str) -> Array:
    """The detection signal: fy (m/s^2) for A, gz (rad/s) for G; imu is (N, 6) body frame."""
    if mode not in MODES:
        raise ValueError(f"MoRPI mode {mode!r}: expected A or G")
    return np.asarray(imu[:, 1] if mode == MorpiMode.ACCEL else imu[:, 5], dtype=np.float64)


@dataclass(frozen=True)
class MorpiSteps:
    """Peaks (sample indices) and the unscaled Weinberg term of each step between them."""

    peaks: npt.NDArray[np.int64]
    terms: Array


def morpi_steps(imu: Array, mode: str) -> MorpiSteps:
    """Detect peaks and the per-step terms ``(max - min) ** 0.25`` (vectorized)."""
    sig = _signal(imu, mode)
    from scipy.signal import find_peaks  # 0.5 s to import: only where peaks are found

    peaks, _ = find_peaks(sig, **MODES[mode])
    peaks = peaks.astype(np.int64)
    if peaks.size < 2:
        return MorpiSteps(peaks=peaks, terms=np.zeros(0))
    # max - min over each [p_j, p_j+1] with reduceat (segments are contiguous).
    seg_max = np.maximum.reduceat(sig, peaks[:-1])[: peaks.size - 1]
    seg_min = np.minimum.reduceat(sig, peaks[:-1])[: peaks.size - 1]
    # reduceat over [p_j, p_j+1) misses the end peak itself: include it.
    seg_max = np.maximum(seg_max, sig[peaks[1:]])
    seg_min = np.minimum(seg_min, sig[peaks[1:]])
    return MorpiSteps(peaks=peaks, terms=(seg_max - seg_min) ** 0.25)


def calibrate_gain(crops: list[tuple[Array, Array]], mode: str) -> float:
    """Gain G (m per unit term) from gain crops: sum of GT path lengths / sum of terms.

    Each crop is (imu (N, 6) body frame, ned (N / 12, 3) m); its GT path length is
    measured between the epochs of its first and last peak.
    """
    length, total = 0.0, 0.0
    for imu, ned in crops:
        st = morpi_steps(imu, mode)
        if st.terms.size == 0:
            continue
        e0, e1 = int(st.peaks[0] // 12), int(st.peaks[-1] // 12)
        seg = np.diff(ned[e0 : e1 + 1, :2], axis=0)
        length += float(np.hypot(seg[:, 0], seg[:, 1]).sum())
        total += float(st.terms.sum())
    if total <= 0:
        raise ValueError(f"MoRPI-{mode}: no steps in the gain crops")
    return length / total


def morpi_track(
    imu: Array, heading_ccw: Array, gain: float, mode: str, query_samples: npt.NDArray[np.int64]
) -> tuple[Array, int, int]:
    """East, North positions (m) at ``query_samples``, the number of steps and of turns.

    ``heading_ccw`` is the per-sample heading (rad, from East toward North). The
    position moves by each step at its end peak and is linearly interpolated
    between peaks (held at 0 before the first peak).
    """
    st = morpi_steps(imu, mode)
    if st.terms.size == 0:
        return np.zeros((query_samples.size, 2)), 0, 0
    c = np.concatenate([[0.0], np.cumsum(heading_ccw)])
    a, b = st.peaks[:-1], st.peaks[1:]
    psi = (c[b] - c[a]) / (b - a)
    turns = int((np.abs(heading_ccw[b] - heading_ccw[a]) > TURN_THRESHOLD_RAD).sum())
    d = gain * st.terms
    east = np.concatenate([[0.0], np.cumsum(d * np.cos(psi))])
    north = np.concatenate([[0.0], np.cumsum(d * np.sin(psi))])
    t = st.peaks.astype(np.float64)
    q = np.asarray(query_samples, dtype=np.float64)
    return np.column_stack([np.interp(q, t, east), np.interp(q, t, north)]), int(d.size), turns


# --- the publisher's MoRPI, quirk for quirk (``--protocol publisher``) -----------------
# Differences from the method above, each from the publisher's code (ansfl/MoRPINet,
# scripts/models/morpi.py): peaks over the whole recording with its first and last sample
# added as boundaries; step terms over half-open segments [p_n, p_n+1); gain = mean over
# crops of (3D GT path length of the whole crop / its sum of terms); heading from a
# strapdown integration of the gyro started at the GT heading (its change enters with the
# clockwise sign of a z-down frame, against the counter-clockwise GT heading); each step
# moves along the initial heading plus that step's heading change ("straight lines"), the
# reference heading being replaced by the extreme heading of a step that turns more than
# 45 deg; positions are compared with the cubic-interpolated GT at the step's *start* peak.


def _segments(sig: Array, bounds: npt.NDArray[np.int64]) -> tuple[Array, Array]:
    """max and min of ``sig`` over each half-open [bounds[n], bounds[n+1])."""
    head = sig[: bounds[-1]]
    return np.maximum.reduceat(head, bounds[:-1]), np.minimum.reduceat(head, bounds[:-1])


def _publisher_bounds(sig: Array, mode: str) -> npt.NDArray[np.int64]:
    from scipy.signal import find_peaks  # 0.5 s to import: only where peaks are found

    peaks, _ = find_peaks(sig, **MODES[mode])
    return np.concatenate([[0], peaks, [sig.size - 1]]).astype(np.int64)


def publisher_step_samples(imu: Array, mode: str) -> npt.NDArray[np.int64]:
    """The sample of each point of :func:`publisher_morpi`'s estimate (n + 1 of them): the
    first peak for the start point, then the sample that ends each step."""
    return _publisher_bounds(_signal(imu, mode), mode)[1:]


def publisher_gain(crops: list[tuple[Array, Array]], mode: str) -> float:
    """The publisher's gain: mean over crops of GT path length (3D, whole crop) / sum of terms.

    Each crop is (imu (N, 6) body frame, rad/s; ned (N / 12, 3) m).
    """
    gains = []
    for imu, ned in crops:
        sig = _signal(imu, mode)
        hi, lo = _segments(sig, _publisher_bounds(sig, mode))
        length = float(np.linalg.norm(np.diff(ned, axis=0), axis=1).sum())
        gains.append(length / float(((hi - lo) ** 0.25).sum()))
    if not gains:
        raise ValueError(f"MoRPI-{mode}: no gain crops")
    return float(np.mean(gains))


def strapdown_heading(gyro_rps: Array, psi0_rad: float, rate_hz: float = 120.0) -> Array:
    """(N + 1,) ``atan2(C[1, 0], C[0, 0])`` of ``C_t = C_(t-1) expm([w_(t-1)]x dt)``, C_0 = Rz(psi0).

    The publisher's MoRPI heading (rad, in (-pi, pi]): a rotation-matrix integration
    of all three gyro axes from a level attitude; computed as a quaternion scan.
    """
    from morpinet_data.nav.ins import quaternion_scan

    w = np.asarray(gyro_rps, dtype=np.float64)
    angle = np.linalg.norm(w, axis=1) / rate_hz
    axis = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)
    dq = np.empty((w.shape[0] + 1, 4))
    dq[0] = [np.cos(psi0_rad / 2), 0.0, 0.0, np.sin(psi0_rad / 2)]
    dq[1:, 0] = np.cos(angle / 2)
    dq[1:, 1:] = axis * np.sin(angle / 2)[:, None]
    q = quaternion_scan(dq)
    qw, qx, qy, qz = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    psi: Array = np.arctan2(2 * (qx * qy + qw * qz), 1 - 2 * (qy * qy + qz * qz))
    return psi


def _wrap_once(a: Array) -> Array:
    """The publisher's wrap of a heading change (rad): by one turn, into [-pi, pi]."""
    out: Array = np.where(a > np.pi, a - 2 * np.pi, np.where(a < -np.pi, a + 2 * np.pi, a))
    return out


def publisher_morpi(
    imu: Array,
    ned_m: Array,
    gain: float,
    mode: str,
    gyro_bias_rps: Array | None = None,
    rate_hz: float = 120.0,
    turn_deg: float = 45.0,
    gt_at_step_end: bool = False,
) -> tuple[Array, Array, int, int]:
    """The publisher's MoRPI on a whole recording: (estimated, GT) East, North (m), steps, turns.

    ``imu`` (N, 6) body frame, rad/s; ``ned_m`` (N / 12, 3) about the first epoch.
    Both position arrays have one row per step plus the start (0, 0).
    ``gt_at_step_end`` compares each position with GT at the peak that ends its
    step instead of the one that starts it (not the publisher's; for ablations).
    """
    from scipy.interpolate import make_interp_spline

    sig = _signal(imu, mode)
    bounds = _publisher_bounds(sig, mode)[1:]  # the first peak .. the last sample
    d = ned_m[2] - ned_m[0]
    psi0 = float(np.mod(np.arctan2(d[0], d[1]), 2 * np.pi))
    gyro = np.asarray(imu[:, 3:], dtype=np.float64)
    if gyro_bias_rps is not None:
        gyro = gyro - gyro_bias_rps
    psi = strapdown_heading(gyro, psi0, rate_hz)
    hi, lo = _segments(sig, bounds)
    steps = gain * (hi - lo) ** 0.25
    dpsi = _wrap_once(psi[bounds[1:]] - psi[bounds[:-1]])
    n = steps.size
    up = np.rad2deg(dpsi) > turn_deg
    down = np.rad2deg(dpsi) < -turn_deg
    turn = up | down
    # The reference heading after a turning step: psi's max (min) over [p_n, p_n+1 - 1).
    pairs = np.column_stack([bounds[:-1], bounds[1:] - 1]).reshape(-1)
    seg_hi = np.maximum.reduceat(psi, pairs)[::2] if n else np.zeros(0)
    seg_lo = np.minimum.reduceat(psi, pairs)[::2] if n else np.zeros(0)
    value = np.where(up, seg_hi, seg_lo)
    last = np.maximum.accumulate(np.where(turn, np.arange(n), -1))
    ref = np.full(n, psi0)
    prev = np.concatenate([[-1], last[:-1]]) if n else last
    ref[prev >= 0] = value[prev[prev >= 0]]
    heading = np.where(np.arange(n) == 0, ref, ref + dpsi)
    est = np.zeros((n + 1, 2))
    est[1:, 0] = np.cumsum(steps * np.cos(heading))
    est[1:, 1] = np.cumsum(steps * np.sin(heading))
    m = ned_m.shape[0]
    spline = make_interp_spline(np.arange(m) / 10.0, ned_m[:, :2] - ned_m[0, :2], k=3)
    gt_ne = spline((bounds[1:] if gt_at_step_end else bounds[:-1]) / rate_hz)
    gt = np.zeros((n + 1, 2))
    gt[1:] = gt_ne[:, ::-1]  # North, East -> East, North
    return est, gt, int(n), int(turn.sum())
