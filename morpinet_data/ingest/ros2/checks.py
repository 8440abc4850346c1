"""The message checks of a bag topic: header stamps (increasing, at a steady offset to the
log time) and values (finite, within any IMU's range). Each failure is one
:class:`~morpinet_data.errors.InputFormatError` naming the bag, the topic and the message."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.ros2.bag import BagTopics

__all__ = [
    "MAX_ACCEL_MPS2",
    "MAX_ALTITUDE_M",
    "MAX_GYRO_RPS",
    "RANGE_WHY",
    "check_bound",
    "check_finite",
    "check_stamps",
]

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]
_JUMP_NS = 1_000_000_000
# Beyond the widest ranges IMUs are built with (+-200 g shock accelerometers, +-4000 deg/s
# gyroscopes, with margin) a value is a damaged message, not a measurement: rosbag2
# storage carries no checksums, so bytes changed in a message decode as numbers.
MAX_ACCEL_MPS2 = 2500.0
MAX_GYRO_RPS = 100.0
RANGE_WHY = "beyond any IMU's range: a damaged message"
MAX_ALTITUDE_M = 100_000.0  # above the ellipsoid: beyond it a fix is a damaged message


def check_stamps(bag: BagTopics, topic: str, header_ns: I64, log_ns: I64) -> None:
    """Increasing header stamps, at a steady offset to the log times (no step over 1 s)."""
    step = np.diff(header_ns)
    back = np.flatnonzero(step <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i}: header stamp {-int(step[i - 1]) / 1e6:.3f} ms at or before "
            f"message {i - 1}'s (out of order); expected increasing stamps",
        )
    # A jump: the offset of the log time to the stamp changes by over 1 s from one
    # message to the next (the stamps leap while the recorder's clock goes on; a gap
    # moves both). Named where it happens, whichever part of the stream is longer.
    lag = log_ns - header_ns
    step_lag = np.diff(lag)
    jumps = np.flatnonzero(np.abs(step_lag) > _JUMP_NS)
    if jumps.size:
        i = int(jumps[0]) + 1
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i}: header stamp jumps by {-int(step_lag[i - 1]) / 1e9:+.3f} s "
            f"against the log time (after message {i - 1}; {jumps.size} jump(s)); expected "
            "stamps at a steady offset to the log time (within 1 s)",
        )


def check_finite(bag: BagTopics, topic: str, name: str, values: F64) -> None:
    """Every row of ``values`` (one per message) finite."""
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputFormatError(
            bag.path, None, f"{topic} message {i}: {name} is not finite ({values[i].tolist()})"
        )


def check_bound(
    bag: BagTopics, topic: str, name: str, values: F64, bound: float, unit: str, why: str
) -> None:
    """Every component within +-``bound``: beyond it a value is a damaged message."""
    bad = np.flatnonzero((np.abs(values) > bound).any(axis=1))
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(
            bag.path,
            None,
            f"{topic} message {i}: {name} {[float(f'{v:.6g}') for v in values[i].tolist()]} "
            f"{unit}, expected within +-{bound:g} ({why}; {bad.size} message(s))",
        )
