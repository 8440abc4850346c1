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

__all__ = [
    "SAMPLES_PER_EPOCH",
    "PublishedTrajectory",
    "list_trajectories",
    "load_published",
    "published_files",
    "published_layout",
    "synced_is_current",
]

SAMPLES_PER_EPOCH = 12
CROP_PREFIX = "morpi_train/"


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


def _syncdata(root: Path) -> Path:
    root = Path(root)
    for cand in (root / "dataset" / "syncdata", root / "syncdata", root):
        if (cand / "rtk").is_dir():
            return cand
    raise MorpinetError(
        f"{root}: not the public MoRPINet dataset (expected dataset/syncdata/rtk/ned_<traj>.npy)"
    )


def list_trajectories(root: Path) -> list[str]:
    """Every trajectory with an RTK file, periodic ones first, then the gain crops."""
    sd = _syncdata(root)
    names = sorted(p.stem[4:] for p in (sd / "rtk").glob("ned_*.npy"))
    crops = sorted(p.stem[4:] for p in (sd / "morpi_train" / "rtk").glob("ned_*.npy"))
    return names + [CROP_PREFIX + c for c in crops]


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


def published_layout(name: str) -> tuple[str, str]:
    """(RTK file, IMU file glob) of a trajectory, relative to the ``syncdata`` folder.

    ``g`` -> ``rtk/ned_g.npy``, ``imu/IMU_g_*.npy``; a gain crop ``morpi_train/j`` ->
    ``morpi_train/rtk/ned_j.npy``, ``morpi_train/imu/IMU_j.npy`` (one IMU, no id).
    """
    crop = name.startswith(CROP_PREFIX)
    traj = name[len(CROP_PREFIX) :] if crop else name
    base = "morpi_train/" if crop else ""
    return f"{base}rtk/ned_{traj}.npy", f"{base}imu/IMU_{traj}{'' if crop else '_*'}.npy"


def published_files(root: Path, name: str) -> tuple[Path, dict[str, Path]]:
    """The RTK file (may not exist) and the IMU files by id (may be none) of a trajectory."""
    sd = _syncdata(root)
    rtk_rel, imu_glob = published_layout(name)
    found = sorted(sd.glob(imu_glob))
    if name.startswith(CROP_PREFIX):
        imus = {"1": found[0]} if found else {}
    else:
        imus = {p.stem.rsplit("_", 1)[1]: p for p in found}
    return sd / rtk_rel, imus


def synced_is_current(sources: list[Path], target: Path) -> bool:
    """Whether the synced MCAP ``target`` exists and is no older than every source array.

    The rule of ``import-published --out-dir`` (and of ``windows --import-published``):
    a trajectory is imported again only when ``target`` is missing or older than one of
    its ``sources`` (modification times, as make compares them).
    """
    target = Path(target)
    if not target.exists():
        return False
    newest = max(Path(p).stat().st_mtime for p in sources)
    return target.stat().st_mtime >= newest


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
            f"trajectory {name!r}: no IMU files ({_syncdata(root) / published_layout(name)[1]}) "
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
