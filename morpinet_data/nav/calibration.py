"""Per-sensor gyro z bias from recordings with GT: an input calibration for the heading.

The heading filter's yaw drifts at a rate set mostly by each DOT's own gyro z bias
(measured on the public data, Fusion yaw minus GT heading, deg/s: IMU 2 -0.66 to
-0.72 on seven of the eight training recordings, IMU 4 +0.15 to +0.28, IMU 5 +0.39
to +0.47; the test trajectories d-g show the same per-sensor rates). The published
synced arrays have no static period to take it from, so it is estimated on the
training recordings instead (never on the test split): for each recording and
IMU, the least-squares slope of the unwrapped difference between the filter's
window-mean heading and the GT heading (windows moving over 0.05 m), then the
median over recordings per IMU id. Body z is down, so a counter-clockwise drift
``s`` (rad/s) is a gyro z bias ``-s``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
import numpy.typing as npt

from morpinet_data.mcap.synced import SyncedRecording
from morpinet_data.nav.heading import window_mean

__all__ = ["gyro_z_bias_rps", "heading_drift_rps"]

Array = npt.NDArray[np.float64]


def heading_drift_rps(
    yaw_ccw: Array,
    start_samples: npt.NDArray[np.int64],
    gt_heading_rad: Array,
    dist_m: Array,
    rate_hz: float = 120.0,
    samples: int = 24,
    min_dist_m: float = 0.05,
) -> float:
    """Slope (rad/s, counter-clockwise) of filter heading minus GT heading over the windows."""
    psi = window_mean(yaw_ccw, start_samples, samples)
    diff = np.unwrap(psi - np.unwrap(gt_heading_rad))
    moving = dist_m > min_dist_m
    if moving.sum() < 10:
        raise ValueError("fewer than 10 moving windows to fit a heading drift")
    t = start_samples[moving] / rate_hz
    slope = float(np.polyfit(t, diff[moving], 1)[0])
    return slope


def gyro_z_bias_rps(
    recordings: Iterable[SyncedRecording],
    heading: Callable[[Array], Array],
    windows: Callable[[SyncedRecording], tuple[npt.NDArray[np.int64], Array, Array]],
    rate_hz: float = 120.0,
) -> dict[str, float]:
    """Median over ``recordings`` of each IMU id's gyro z bias (rad/s, body z down).

    ``heading(imu)`` is the filter's yaw (rad, CCW) of an (N, 6) stream;
    ``windows(synced)`` gives (start samples, GT heading rad, GT distance m).
    """
    per_imu: dict[str, list[float]] = {}
    for synced in recordings:
        starts, gt_heading, dist = windows(synced)
        for imu_id, imu in synced.imu.items():
            drift = heading_drift_rps(heading(imu), starts, gt_heading, dist, rate_hz)
            per_imu.setdefault(imu_id, []).append(-drift)
    return {k: float(np.median(v)) for k, v in sorted(per_imu.items())}
