"""The synchronization's settings, result and error (see :mod:`morpinet_data.sync.align`)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ParamSpec, TypeVar

import numpy as np
import numpy.typing as npt

from morpinet_data.core.rates import SAMPLES_PER_EPOCH
from morpinet_data.core.timebase import NS_PER_S, ClockModel, Span
from morpinet_data.errors import MorpinetError
from morpinet_data.mcap.raw import RawRecording

__all__ = [
    "RTK_DT_S",
    "RTK_PERIOD_NS",
    "SAMPLES_PER_EPOCH",
    "SyncConfig",
    "SyncError",
    "SyncResult",
]

RTK_PERIOD_NS = NS_PER_S // 10
RTK_DT_S = 0.1
Array = npt.NDArray[np.float64]


class SyncError(MorpinetError):
    """The recording cannot be synchronized (or not with enough confidence)."""


P = ParamSpec("P")
R = TypeVar("R")


def names_input(fn: Callable[..., R]) -> Callable[..., R]:
    """Errors of ``fn(rec, ...)`` name the raw MCAP they are about (``rec.path``)."""

    @functools.wraps(fn)
    def wrapper(rec: RawRecording, *args: Any, **kwargs: Any) -> R:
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
