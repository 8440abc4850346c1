"""Rates: IMU samples onto the 120 Hz grid, GNSS positions onto the 10 Hz grid.

IMU (:func:`resample_imu`):

* within 0.5 % of 120 Hz the samples **pass through untouched** (values and stamps,
  bit for bit): ``sync`` picks the nearest sample to each grid time, as for a DOT export;
* any other rate is resampled onto a 120 Hz grid ``T0 + round(k * 1e9 / 120)`` ns
  (``T0`` shared by every IMU of the bag, so they keep one clock) by **windowed-sinc
  interpolation** evaluated at the grid times: ``y(t) = sum_i x_i h(t - t_i) dt_i /
  sum_i h(t - t_i) dt_i`` with ``h`` a sinc of cutoff ``0.46 * min(rate, 120)`` Hz
  under a Kaiser window (beta 6) of +-48 periods of the slower rate (transition about
  4.5 Hz wide at 120 Hz). Downsampling it is the anti-alias low-pass (55 Hz, below the
  60 Hz Nyquist frequency of the grid);
  upsampling a band-limited interpolation (below the input's Nyquist frequency). The
  ``dt_i`` weights take the stamps' jitter as it is (no assumption of a uniform input),
  and the normalisation keeps a constant (gravity) exact. Grid samples closer than the
  kernel's half-width to either end of the stream are not produced.
* gaps (:func:`find_gaps`: samples lost, told from a stamp's jitter by the clock phase
  around a long step) cannot be resampled across: an error naming the message; at
  120 Hz they pass through as a DOT export's packet gaps do (``sync`` rejects those
  epochs).

Gaps and jitter (:func:`find_gaps`). A driver's stamps are ``t_i = t_0 + k_i P + e_i``:
``k_i`` the sample's slot (``k_{i+1} = k_i + 1`` unless samples were lost), ``P`` the
period, ``e_i`` the stamp's jitter (when the driver stamped it, not when it was taken; it
does not accumulate). ``P`` is the median step (robust: most steps are one period),
the jitter's scale ``1.4826 * MAD`` of the steps (the ingest report's
``step_jitter_ns``). A step over 1.5 periods is *long*: it either loses samples or ends
at a late stamp (the step after it is short by as much). Which one the clock phase
tells: ``phase_i = (t_i - t_0) / P - i`` (periods) stays level through jitter and rises
by one per lost sample. Around each long step the phase before (the median of up to
:data:`PHASE_STAMPS` stamps up to the step) and after (up to :data:`PHASE_STAMPS`
stamps from it), neither side reaching past a neighbouring long step, differ by the
samples lost, ``round(after - before)``: zero is jitter, one or more a gap. The
medians make one or two displaced stamps (late then early, early then late) count as
jitter, and the short windows make the rule blind to a slow drift of the clock. On the
real 250 Hz Phidgets bag (``../shared/datasets/ros2-bags``): 132 long steps, 36 of them
jitter, 96 gaps losing 97 samples: what the span says is missing
(``round((t_last - t_0) / P) - (N - 1)`` = 97).

GNSS (:func:`grid_fixes`): a stream on the 10 Hz grid (every stamp within 5 ms of
``t0 + k * 0.1 s``, the tolerance of ``sync``) passes through. Otherwise every grid
epoch ``t0 + k * 0.1 s`` (``t0``: the first fix) takes the fix within 5 ms of it, else
the linear interpolation in time of latitude, longitude, altitude and covariance of the
two fixes around it (flagged interpolated; quality and covariance type the worse of the
two) when they are at most 1.5 nominal periods apart; else no epoch (an outage, which
``sync`` rejects).

Floors: an IMU below :data:`MIN_IMU_HZ` and GNSS below :data:`MIN_GNSS_HZ` are errors
(see their comments for why).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "GNSS_GRID_NS",
    "GNSS_TOLERANCE_NS",
    "IMU_GRID_HZ",
    "LONG_STEP",
    "MIN_GNSS_HZ",
    "MIN_IMU_HZ",
    "PASS_THROUGH_TOLERANCE",
    "PHASE_STAMPS",
    "FixGrid",
    "StampGaps",
    "find_gaps",
    "grid_fixes",
    "imu_grid",
    "is_grid_rate",
    "median_rate_hz",
    "resample_imu",
    "resample_kernel",
]

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]

IMU_GRID_HZ = 120
PASS_THROUGH_TOLERANCE = 0.005  # relative rate difference that counts as 120 Hz
# Below 60 Hz an IMU has nothing above 30 Hz: half the band of the 120 Hz window that
# D-Net was trained on is empty, and the 24-sample window holds at most 12 measured
# samples (measured on the sample: ``tests/ros2/test_rates.py``).
MIN_IMU_HZ = 60.0
# Below 1 Hz the 10 Hz ground truth is interpolated over more than a second: at the
# robot's turn rates the chord error (a v^2 T^2 / 8, tens of cm for T = 2 s) is the size
# of a window's 0.2 s travel, the very quantity D-Net learns.
MIN_GNSS_HZ = 1.0
GNSS_GRID_NS = 100_000_000
GNSS_TOLERANCE_NS = 5_000_000
_KAISER_BETA = 6.0
_HALF_PERIODS = 48
_CUTOFF = 0.46
_BLOCK = 1 << 12
# Stamps each side of a long step whose median phase is compared: enough for a median to
# outvote two displaced stamps, few enough that a clock drift of 1e-3 moves it < 0.01 P.
PHASE_STAMPS = 4
LONG_STEP = 1.5  # periods: a step this long may hide a lost sample


def median_rate_hz(t_ns: I64) -> float:
    """Rate from the median step of increasing stamps (Hz); 0 for fewer than 2."""
    if t_ns.size < 2:
        return 0.0
    return 1e9 / float(np.median(np.diff(t_ns)))


def is_grid_rate(rate_hz: float) -> bool:
    """Whether ``rate_hz`` counts as the 120 Hz grid rate (passes through)."""
    return abs(rate_hz - IMU_GRID_HZ) <= PASS_THROUGH_TOLERANCE * IMU_GRID_HZ


@dataclass(frozen=True)
class StampGaps:
    """Gaps in increasing stamps (:func:`find_gaps`).

    Attributes:
        index: int64 (G,) steps ``t[i] -> t[i + 1]`` that lose samples.
        lost: int64 (G,) samples lost at each (>= 1).
        long_steps: steps over :data:`LONG_STEP` periods (gaps and jitter).
        jitter_steps: long steps that lose nothing (a late stamp, made up after).
        step_jitter_ns: the steps' robust scatter, ``1.4826 * MAD`` (ns).
    """

    index: I64
    lost: I64
    long_steps: int
    jitter_steps: int
    step_jitter_ns: float

    @property
    def size(self) -> int:
        """Number of gaps."""
        return int(self.index.size)


def find_gaps(t_ns: I64, period_ns: float) -> StampGaps:
    """Gaps (lost samples) in increasing stamps of period ``period_ns``, told from the
    stamps' jitter by the clock phase around each long step (module docstring)."""
    t = np.asarray(t_ns, dtype=np.int64)
    d = np.diff(t).astype(np.float64)
    none = np.zeros(0, np.int64)
    if d.size == 0:
        return StampGaps(none, none, 0, 0, 0.0)
    jitter = float(1.4826 * np.median(np.abs(d - np.median(d))))
    cand = np.flatnonzero(d > LONG_STEP * period_ns)
    if cand.size == 0:
        return StampGaps(none, none, 0, 0, jitter)
    phase = (t - t[0]) / period_ns - np.arange(t.size)
    # Neither side reaches past a neighbouring long step (its own level change).
    prev = np.concatenate([[-1], cand[:-1]])
    nxt = np.concatenate([cand[1:], [t.size - 1]])
    lost = np.empty(cand.size, np.int64)
    for j, (i, lo_b, hi_a) in enumerate(
        zip(cand.tolist(), prev.tolist(), nxt.tolist(), strict=True)
    ):
        lo = max(lo_b + 1, i - PHASE_STAMPS + 1)
        hi = min(hi_a, i + PHASE_STAMPS)
        before = float(np.median(phase[lo : i + 1]))
        after = float(np.median(phase[i + 1 : hi + 1]))
        lost[j] = max(0, round(after - before))
    gap = lost > 0
    return StampGaps(
        cand[gap].astype(np.int64), lost[gap], int(cand.size), int((~gap).sum()), jitter
    )


def imu_grid(anchor_ns: int, t_first_ns: int, t_last_ns: int, half_ns: int) -> I64:
    """The 120 Hz grid times ``anchor + round(k * 1e9 / 120)`` inside
    ``[t_first + half, t_last - half]``."""
    lo, hi = t_first_ns + half_ns, t_last_ns - half_ns
    k0 = int(np.ceil((lo - anchor_ns) * IMU_GRID_HZ / 1e9)) - 1
    k1 = int(np.floor((hi - anchor_ns) * IMU_GRID_HZ / 1e9)) + 1
    k = np.arange(max(k0, 0), max(k1, 0) + 1, dtype=np.int64)
    t = anchor_ns + (k * 2_000_000_000 + IMU_GRID_HZ) // (2 * IMU_GRID_HZ)
    return t[(t >= lo) & (t <= hi)]


def resample_kernel(rate_hz: float, out_hz: float = IMU_GRID_HZ) -> tuple[float, int]:
    """Cutoff (Hz) and half-width (ns) of the interpolation kernel, ``rate_hz`` -> ``out_hz``."""
    slow = min(rate_hz, float(out_hz))
    return _CUTOFF * slow, round(_HALF_PERIODS * 1e9 / slow)


def resample_imu(
    t_ns: I64, values: F64, grid_ns: I64, rate_hz: float, out_hz: float = IMU_GRID_HZ
) -> F64:
    """``values`` (N, C) sampled at ``t_ns`` -> (M, C) at ``grid_ns`` (module docstring).

    At the grid rate (:func:`is_grid_rate`) call nothing: the caller passes the samples
    through. ``grid_ns`` (at ``out_hz``) must lie inside the stream by the kernel's
    half-width.
    """
    fc, half = resample_kernel(rate_hz, out_hz)
    t = np.asarray(t_ns, dtype=np.int64)
    v = np.asarray(values, dtype=np.float64)
    dt = np.empty(t.size)
    dt[1:-1] = (t[2:] - t[:-2]) / 2e9
    dt[0], dt[-1] = (t[1] - t[0]) / 1e9, (t[-1] - t[-2]) / 1e9
    taps = int(np.ceil(half / 1e9 * rate_hz * 1.5)) + 2
    out = np.empty((grid_ns.size, v.shape[1]))
    offs = np.arange(-taps, taps + 1)
    for a in range(0, grid_ns.size, _BLOCK):
        g = grid_ns[a : a + _BLOCK]
        centre = np.searchsorted(t, g)
        idx = np.clip(centre[:, None] + offs, 0, t.size - 1)
        tau = (g[:, None] - t[idx]) / 1e9  # s
        inside = np.abs(tau) < half / 1e9
        window = np.where(
            inside, np.i0(_KAISER_BETA * np.sqrt(np.clip(1 - (tau * 1e9 / half) ** 2, 0, 1))), 0.0
        ) / np.i0(_KAISER_BETA)
        w = 2 * fc * np.sinc(2 * fc * tau) * window * dt[idx]
        # Clipped indices repeat the end sample: count each source sample once.
        dup = np.zeros_like(inside)
        dup[:, 1:] = idx[:, 1:] == idx[:, :-1]
        w[dup] = 0.0
        w /= w.sum(axis=1, keepdims=True)
        out[a : a + g.size] = np.einsum("mk,mkc->mc", w, v[idx])
    return out


@dataclass(frozen=True)
class FixGrid:
    """GNSS fixes on the 10 Hz grid.

    Attributes:
        t_ns: int64 (M,) epoch times (ns).
        source: int64 (M,) index of the fix each epoch takes (the earlier of the two
            around it when interpolated).
        partner: int64 (M,) the later fix of an interpolation (= ``source`` when measured).
        weight: float64 (M,) interpolation weight of ``partner`` (0 when measured).
        measured: bool (M,) the epoch is a fix (within 5 ms), not interpolated.
        passed_through: the stream was already on the grid (times kept as they are).
    """

    t_ns: I64
    source: I64
    partner: I64
    weight: F64
    measured: npt.NDArray[np.bool_]
    passed_through: bool

    def values(self, x: F64) -> F64:
        """(N, ...) per-fix values -> (M, ...) per epoch (linear interpolation)."""
        w = self.weight.reshape((-1,) + (1,) * (x.ndim - 1))
        return np.asarray((1 - w) * x[self.source] + w * x[self.partner], dtype=np.float64)


def grid_fixes(t_ns: I64, nominal_period_ns: float) -> FixGrid:
    """Place increasing fix times on the 10 Hz grid (see the module docstring)."""
    t = np.asarray(t_ns, dtype=np.int64)
    k = np.rint((t - t[0]) / GNSS_GRID_NS).astype(np.int64)
    on_grid = np.abs(t - (t[0] + k * GNSS_GRID_NS)) <= GNSS_TOLERANCE_NS
    if on_grid.all() and (np.diff(k) > 0).all() and np.median(np.diff(k)) == 1:
        i = np.arange(t.size, dtype=np.int64)
        return FixGrid(t.copy(), i, i, np.zeros(t.size), np.ones(t.size, bool), True)
    n = int((t[-1] - t[0]) // GNSS_GRID_NS) + 1
    g = t[0] + np.arange(n, dtype=np.int64) * GNSS_GRID_NS
    right = np.clip(np.searchsorted(t, g, side="left"), 0, t.size - 1)
    left = np.clip(right - 1, 0, t.size - 1)
    d_left, d_right = np.abs(g - t[left]), np.abs(t[right] - g)
    near = np.where(d_left <= d_right, left, right)
    measured = np.minimum(d_left, d_right) <= GNSS_TOLERANCE_NS
    # Later fix at or after g, earlier fix before it.
    after = np.searchsorted(t, g, side="left").clip(0, t.size - 1)
    before = np.maximum(after - 1, 0)
    span = (t[after] - t[before]).astype(np.float64)
    ok_interp = (t[before] <= g) & (t[after] >= g) & (span > 0)
    ok_interp &= span <= 1.5 * nominal_period_ns + GNSS_TOLERANCE_NS
    weight = np.where(ok_interp, (g - t[before]) / np.where(span > 0, span, 1.0), 0.0)
    keep = measured | ok_interp
    source = np.where(measured, near, before)
    partner = np.where(measured, near, after)
    weight = np.where(measured, 0.0, weight)
    return FixGrid(g[keep], source[keep], partner[keep], weight[keep], measured[keep], False)
