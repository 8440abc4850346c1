"""The tracks of one evaluated recording: what the plots and the results MCAP draw.

Every track is East, North (m) about the first test window's start, each point at its own
time (ns, the synced recording's time base): most methods have one point per test window
end, the publisher's MoRPI one per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["DnetTrack", "FusedTrack", "RecordingTracks", "Track", "WindowGrid"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Track:
    """One method's positions.

    Attributes:
        t_ns: int64 (n,) time of each position.
        en_m: float64 (n, 2) East, North (m) about the first window's start.
        heading_rad: (n,) heading (rad, from East toward North) at each point, or
            ``None``: the direction of travel.
    """

    t_ns: npt.NDArray[np.int64]
    en_m: Array
    heading_rad: Array | None = None

    def __post_init__(self) -> None:
        n = self.t_ns.shape[0]
        if self.en_m.shape != (n, 2):
            raise ValueError(f"track of {n} times has positions of shape {self.en_m.shape}")
        if self.heading_rad is not None and self.heading_rad.shape != (n,):
            raise ValueError(f"track of {n} times has {self.heading_rad.shape[0]} headings")


@dataclass(frozen=True)
class WindowGrid:
    """The test windows of a recording (n of them).

    Attributes:
        start_epoch: int64 (n,) RTK epoch of each window's start.
        end_ns: int64 (n,) time of each window's end (epoch ``k + 2``).
        start_ns: time of the first window's start (every track starts there).
        origin_ned_m: (3,) NED (m) of the first window's start about the recording's origin.
        gt_dist_m, gt_heading_rad: (n,) GT distance (m) and heading (rad) of each window.
    """

    start_epoch: npt.NDArray[np.int64]
    end_ns: npt.NDArray[np.int64]
    start_ns: int
    origin_ned_m: Array
    gt_dist_m: Array
    gt_heading_rad: Array


@dataclass(frozen=True)
class DnetTrack:
    """D-Net's distance (m) and the heading (rad) of each window, for one IMU."""

    dist_m: Array
    heading_rad: Array


@dataclass(frozen=True)
class FusedTrack:
    """Every IMU of the plate at once: dead reckoning with their mean distance and heading."""

    prmse_m: float
    pmae_m: float
    imus: int
    path: Array  # (n, 2) East, North (m), one point per window end

    def summary(self) -> dict[str, float | int]:
        """The figures ``metrics.json`` keeps (the path stays out)."""
        return {"prmse_m": self.prmse_m, "pmae_m": self.pmae_m, "imus": self.imus}


@dataclass(frozen=True)
class RecordingTracks:
    """GT and every method's track of one test recording.

    Attributes:
        gt: (n, 2) GT East, North (m) at each window end.
        windows: the test windows.
        methods: IMU id -> method name -> its track.
        dnet: IMU id -> D-Net distances and headings (absent for the INS-only recordings).
        fused: the all-IMU track, when the recording has more than one IMU.
    """

    gt: Array
    windows: WindowGrid
    methods: dict[str, dict[str, Track]] = field(default_factory=dict)
    dnet: dict[str, DnetTrack] = field(default_factory=dict)
    fused: FusedTrack | None = None
