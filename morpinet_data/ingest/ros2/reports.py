"""What :func:`~morpinet_data.ingest.ros2.read_bag` returns and reports: the recording,
and the per-topic reports (the CSV path's reports plus ``ros``: topic, frame, sample
time, stamp spread, rate, resampling)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from morpinet_data.ingest.dot_csv import DotExport, DotIngestReport
from morpinet_data.ingest.rtk import RtkFixes, RtkIngestReport

__all__ = ["SAMPLE_TIME", "BagImuReport", "BagRecording", "BagRtkReport", "log_minus_header_ns"]

SAMPLE_TIME = "header.stamp"


@dataclass
class BagImuReport(DotIngestReport):
    """A bag IMU's row accounting (``rows_read``: messages, ``rows_kept``: samples
    written) plus ``ros``: topic, frame, sample time, stamp spread, rate, resampling,
    mounting, orientation."""

    ros: dict[str, object] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        """The DOT report's fields and ``ros``."""
        return {**super().to_json(), "ros": self.ros}


@dataclass
class BagRtkReport(RtkIngestReport):
    """A bag GNSS topic's accounting: ``ros`` (topic, statuses, drops, rate, grid) and
    ``gnss_measured_utc_ns``: the 10 Hz epochs that carry a fix (the others are
    interpolated; empty list with ``gnss_interpolated`` false when none is)."""

    ros: dict[str, object] = field(default_factory=dict)
    gnss_interpolated: bool = False
    gnss_measured_utc_ns: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class BagRecording:
    """What :func:`~morpinet_data.ingest.ros2.read_bag` read: one export per IMU and the
    fixes, raw-contract ready."""

    path: Path
    files: list[Path]
    exports: list[DotExport]
    fixes: RtkFixes
    topics: dict[str, str]


def log_minus_header_ns(
    log_ns: npt.NDArray[np.int64], header_ns: npt.NDArray[np.int64]
) -> dict[str, int]:
    """The spread (min, median, max; ns) of log time minus header stamp of one topic."""
    d = log_ns - header_ns
    return {"min": int(d.min()), "median": int(np.median(d)), "max": int(d.max())}
