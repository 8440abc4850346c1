"""The public MoRPINet dataset's synced arrays (``syncdata/``).

Layout (see the dataset README): ``syncdata/imu/IMU_<traj>_<imu>.npy`` float64
(N, 6) body frame, columns fx, fy, fz (m/s^2) and gx, gy, gz (**deg/s**);
``syncdata/rtk/ned_<traj>.npy`` float64 (M, 3) north, east, down metres with
N = 12 M. MoRPI gain crops live under ``syncdata/morpi_train/`` with one IMU
file per trajectory (no IMU id); they are named ``morpi_train/<traj>`` here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from tokenize import TokenError

import numpy as np
import numpy.typing as npt

from morpinet_data.errors import InputFormatError, MorpinetError, error_detail
from morpinet_data.ingest.published_layout import (
    CROP_PREFIX,
    SAMPLES_PER_EPOCH,
    list_trajectories,
    published_files,
    published_layout,
    syncdata_dir,
    synced_is_current,
)

__all__ = [
    "CROP_PREFIX",
    "SAMPLES_PER_EPOCH",
    "PublishedTrajectory",
    "list_trajectories",
    "load_published",
    "published_files",
    "published_layout",
    "syncdata_dir",
    "synced_is_current",
]


@dataclass(frozen=True)
class PublishedTrajectory:
    """One published trajectory.

    Attributes:
        name: ``"g"`` or ``"morpi_train/j"``.
        imu: IMU id -> float64 (N, 6): accel m/s^2 then gyro deg/s, body frame.
        ned_m: float64 (M, 3) north, east, down metres; N == 12 * M.
        files: every source file (RTK first, then IMUs in id order).
    """

    name: str
    imu: dict[str, npt.NDArray[np.float64]]
    ned_m: npt.NDArray[np.float64]
    files: list[Path]


def _load(path: Path, cols: int, check_values: bool = True) -> npt.NDArray[np.float64]:
    try:
        arr = np.load(path, allow_pickle=False, mmap_mode=None if check_values else "r")
    except (OSError, ValueError, EOFError) as exc:  # EOFError: an empty file
        raise InputFormatError(path, None, f"not a readable .npy array ({exc})") from None
    except (SyntaxError, TokenError) as exc:  # numpy parses the header as a Python literal
        raise InputFormatError(
            path, None, f"not a readable .npy array (header: {error_detail(exc)})"
        ) from None
    if arr.ndim != 2 or arr.shape[1] != cols or not np.issubdtype(arr.dtype, np.floating):
        raise InputFormatError(
            path, None, f"expected a float (N, {cols}) array, found {arr.dtype} {arr.shape}"
        )
    if check_values and not np.isfinite(arr).all():
        raise InputFormatError(path, None, "array holds NaN or infinity")
    out: npt.NDArray[np.float64] = arr.astype(np.float64, copy=False)
    return out


def load_published(root: Path, name: str, check_values: bool = True) -> PublishedTrajectory:
    """Load one trajectory's synced arrays and check the 12-samples-per-epoch contract.

    ``check_values=False`` maps the arrays read-only and checks shapes only (a
    quick validation before work is handed to other processes, which load fully).

    Raises:
        MorpinetError: unknown trajectory, no IMU files, or a length mismatch.
    """
    traj = name[len(CROP_PREFIX) :] if name.startswith(CROP_PREFIX) else name
    if not re.fullmatch(r"[A-Za-z0-9]+", traj):
        raise MorpinetError(f"trajectory {name!r}: expected a name such as g or morpi_train/j")
    rtk, imu_files = published_files(root, name)
    if not rtk.exists():
        known = ", ".join(list_trajectories(root))
        raise MorpinetError(f"trajectory {name!r}: no {rtk} (known: {known})")
    if not imu_files:
        raise MorpinetError(
            f"trajectory {name!r}: no IMU files ({syncdata_dir(root) / published_layout(name)[1]}) "
            "in this copy of the dataset"
        )
    ned = _load(rtk, 3, check_values)
    imus: dict[str, npt.NDArray[np.float64]] = {}
    for imu_id in sorted(imu_files, key=lambda s: (len(s), s)):
        arr = _load(imu_files[imu_id], 6, check_values)
        if arr.shape[0] != SAMPLES_PER_EPOCH * ned.shape[0]:
            raise InputFormatError(
                imu_files[imu_id],
                None,
                f"{arr.shape[0]} IMU samples for {ned.shape[0]} RTK epochs (expected exactly "
                f"{SAMPLES_PER_EPOCH} per epoch: {SAMPLES_PER_EPOCH * ned.shape[0]})",
            )
        imus[imu_id] = arr
    files = [rtk, *(imu_files[i] for i in imus)]
    return PublishedTrajectory(name=name, imu=imus, ned_m=ned, files=files)
