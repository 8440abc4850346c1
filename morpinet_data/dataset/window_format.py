"""The window files' format: the Parquet schema, the channel order and the flag bits.

A leaf of :mod:`morpinet_data.dataset`: the windowing (:mod:`~morpinet_data.dataset.windows`),
the card (:mod:`~morpinet_data.dataset.card`) and the loader
(:mod:`~morpinet_data.dataset.loading`) all read these; ``windows`` re-exports them.
"""

from __future__ import annotations

import pyarrow as pa

from morpinet_data.mcap.synced import SYNCED_IMU_CHANNELS

__all__ = [
    "CHANNELS",
    "DATASET_SCHEMA_VERSION",
    "FLAGS",
    "FLAG_DISTANCE",
    "FLAG_FIRST",
    "FLAG_GT_INTERPOLATED",
    "FLAG_HEADING",
    "FLAG_NEIGHBOUR",
    "GT_INTERPOLATED",
    "WINDOW_SCHEMA",
]

DATASET_SCHEMA_VERSION = "1"
CHANNELS = SYNCED_IMU_CHANNELS  # (6,) the order of the window channels
FLAG_FIRST, FLAG_HEADING, FLAG_NEIGHBOUR, FLAG_DISTANCE = 1, 2, 4, 8
# Not a cleaning reason (every split; not in FLAGS): the window's ground truth comes from
# GNSS positions interpolated onto the 10 Hz grid (a bag's GNSS below 10 Hz).
FLAG_GT_INTERPOLATED = 16
GT_INTERPOLATED = "GT from GNSS positions interpolated onto the 10 Hz grid (every split)"
FLAGS = {
    FLAG_FIRST: "first window of the recording",
    FLAG_HEADING: "GT heading change above the threshold",
    FLAG_NEIGHBOUR: "neighbour of a window with a heading change above the threshold",
    FLAG_DISTANCE: "GT distance above the threshold",
}
WINDOW_SCHEMA = pa.schema(
    [
        pa.field("recording", pa.string(), nullable=False),
        pa.field("imu", pa.string(), nullable=False),
        pa.field("split", pa.string(), nullable=False),
        pa.field("window", pa.int32(), nullable=False),
        pa.field("start_epoch", pa.int32(), nullable=False),
        pa.field("start_ns", pa.int64(), nullable=False),
        pa.field("samples", pa.list_(pa.float32(), 144), nullable=False),
        pa.field("dist_m", pa.float64(), nullable=False),
        pa.field("heading_rad", pa.float64(), nullable=False),
        pa.field("dheading_rad", pa.float64(), nullable=True),
        pa.field("flags", pa.int32(), nullable=False),
    ],
    metadata={
        b"samples": b"6 x 24 float32, channel-major: 24 accel x, 24 accel y, 24 accel z (m/s^2), "
        b"24 gyro x, 24 gyro y, 24 gyro z (rad/s); body frame x forward, y right, z down; uncalibrated",
        b"heading_rad": b"atan2(dN, dE) in [0, 2pi): from East toward North",
        b"flags": b"0 = clean; bits: 1 first window, 2 heading change, 4 its neighbour, 8 distance",
    },
)
