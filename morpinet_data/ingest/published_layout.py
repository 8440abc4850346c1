"""Where the public MoRPINet dataset keeps a trajectory's arrays (no numpy).

The layout half of :mod:`morpinet_data.ingest.published`, kept apart so that
planning a pipeline (``plan``: which files a recording needs, whether its synced
MCAP is current) reads no array and imports no numpy.
"""

from __future__ import annotations

from pathlib import Path

from morpinet_data.core.rates import SAMPLES_PER_EPOCH
from morpinet_data.errors import MorpinetError

__all__ = [
    "CROP_PREFIX",
    "SAMPLES_PER_EPOCH",
    "list_trajectories",
    "published_files",
    "published_layout",
    "syncdata_dir",
    "synced_is_current",
]

CROP_PREFIX = "morpi_train/"


def syncdata_dir(root: Path) -> Path:
    """The dataset's ``syncdata`` folder under ``root`` (the dataset root or that folder)."""
    root = Path(root)
    for cand in (root / "dataset" / "syncdata", root / "syncdata", root):
        if (cand / "rtk").is_dir():
            return cand
    raise MorpinetError(
        "not the public MoRPINet dataset (expected dataset/syncdata/rtk/ned_<traj>.npy)",
        path=root,
    )


def list_trajectories(root: Path) -> list[str]:
    """Every trajectory with an RTK file, periodic ones first, then the gain crops."""
    sd = syncdata_dir(root)
    names = sorted(p.stem[4:] for p in (sd / "rtk").glob("ned_*.npy"))
    crops = sorted(p.stem[4:] for p in (sd / "morpi_train" / "rtk").glob("ned_*.npy"))
    return names + [CROP_PREFIX + c for c in crops]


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
    sd = syncdata_dir(root)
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
