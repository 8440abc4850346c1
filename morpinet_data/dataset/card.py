"""What a dataset folder tells other tools: features, rates, statistics, hashes, README.

:func:`dataset_card` makes ``dataset.json`` from the windowing's per-recording results
(:func:`card_document`: the pipeline, window, conventions, cleaning, per-split totals and
the training normalization) and :func:`card_extras`, which adds to ``dataset.json`` (from the tables just written, and the
files' hashes and sizes as they are on disk; the training statistics from
:func:`train_statistics`):

* ``features``: per Parquet column its dtype, shape, names and units;
* ``rates``: IMU and RTK rates (Hz);
* ``stats``: per IMU channel and for ``dist_m``, over the training split's clean
  windows (``flags == 0``; every IMU; a sample counts once per window covering it):
  mean, std, min, max and the quantiles at :data:`QUANTILE_LEVELS`; ``dist_m`` per
  split too (every row);
* ``files``: sha256, size, rows and split of each Parquet file.

:func:`write_readme` writes ``README.md``: a Hugging Face dataset card whose YAML
front matter names the license, the citation and one ``data_files`` entry per split,
so ``datasets.load_dataset(<folder>)`` returns every split with the card's row counts
(without it, split names are guessed from file names and most files are dropped).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from morpinet_data import __version__
from morpinet_data.core.arrow import to_numpy
from morpinet_data.core.cpus import usable_cpus
from morpinet_data.core.digest import sha256_file
from morpinet_data.dataset.window_format import (
    CHANNELS,
    DATASET_SCHEMA_VERSION,
    FLAG_GT_INTERPOLATED,
    FLAGS,
    GT_INTERPOLATED,
)
from morpinet_data.mcap.synced import IMU_RATE_HZ, SYNCED_IMU_CHANNELS
from morpinet_data.paths import DATASET_README, WINDOWS_DIR
from morpinet_data.records import JSON, DatasetCard, JSONObject

if TYPE_CHECKING:
    from morpinet_data.dataset.pipeline import CleaningConfig, Pipeline, WindowConfig

__all__ = [
    "QUANTILE_LEVELS",
    "RTK_RATE_HZ",
    "WindowColumns",
    "card_document",
    "card_extras",
    "dataset_card",
    "features",
    "normalization",
    "readme_text",
    "split_totals",
    "train_statistics",
    "window_columns",
    "write_readme",
]

QUANTILE_LEVELS = (0.001, 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99, 0.999)
RTK_RATE_HZ = 10.0
CITATION = """@article{etzion2024morpinet,
  title   = {Snake-Inspired Mobile Robot Positioning with Hybrid Learning},
  author  = {Etzion and Cohen and Levy and Yampolsky and Klein},
  journal = {arXiv preprint arXiv:2411.17430},
  year    = {2024}
}"""
_UNITS = {"accel": "m/s^2", "gyro": "rad/s"}


def features(samples_per_window: int) -> dict[str, JSONObject]:
    """dtype, shape, names and units of every column of the windows table."""
    chans: list[JSON] = list(SYNCED_IMU_CHANNELS)
    units: list[JSON] = [_UNITS[c.split("_")[0]] for c in SYNCED_IMU_CHANNELS]
    scalar: list[JSON] = []
    return {
        "recording": {"dtype": "string", "shape": scalar, "unit": None},
        "imu": {"dtype": "string", "shape": scalar, "unit": None},
        "split": {"dtype": "string", "shape": scalar, "unit": None},
        "window": {"dtype": "int32", "shape": scalar, "unit": None},
        "start_epoch": {"dtype": "int32", "shape": scalar, "unit": "RTK epoch (0.1 s)"},
        "start_ns": {"dtype": "int64", "shape": scalar, "unit": "ns"},
        "samples": {
            "dtype": "float32",
            "shape": [len(chans), samples_per_window],
            "storage": f"fixed_size_list<float32>[{len(chans) * samples_per_window}]",
            "order": "channel-major: sample j of channel c at c * samples + j",
            "names": chans,
            "units": units,
            "frame": "body: x forward, y right, z down",
        },
        "dist_m": {"dtype": "float64", "shape": scalar, "unit": "m"},
        "heading_rad": {"dtype": "float64", "shape": scalar, "unit": "rad"},
        "dheading_rad": {"dtype": "float64", "shape": scalar, "unit": "rad", "nullable": True},
        "flags": {"dtype": "int32", "shape": scalar, "unit": None},
    }


def _summary(x: npt.NDArray[np.floating]) -> JSONObject:
    """count, mean, std, min, max and the :data:`QUANTILE_LEVELS` quantiles (numpy's
    default linear interpolation) of ``x``; float64 sums.

    The quantiles need only the order statistics at their two neighbouring ranks
    (and the extremes): one ``np.partition`` on those ranks, exact, instead of a full
    sort (0.85 -> 0.5 s of CPU for the paper's training statistics)."""
    if x.size == 0:
        return {"count": 0}
    n = x.size
    pos = np.asarray(QUANTILE_LEVELS) * (n - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, n - 1)
    v = np.partition(x, np.unique(np.concatenate([lo, hi, [0, n - 1]])))
    q = v[lo].astype(np.float64) + (pos - lo) * (v[hi].astype(np.float64) - v[lo])
    return {
        "count": int(n),
        "mean": round(float(x.mean(dtype=np.float64)), 9),
        "std": round(float(x.std(dtype=np.float64)), 9),
        "min": round(float(v[0]), 9),
        "max": round(float(v[-1]), 9),
        "quantiles": [round(float(val), 9) for val in q],
    }


WindowColumns = tuple[
    npt.NDArray[np.float64], npt.NDArray[np.int32] | None, npt.NDArray[np.float32] | None
]


def window_columns(table: pa.Table, split: str) -> WindowColumns:
    """What :func:`card_extras` needs of a windows table: ``dist_m`` (rows,) and, for the
    training split only (its statistics), ``flags`` (rows,) and the flat float32 ``samples``."""
    dist = to_numpy(table.column("dist_m"))
    if split != "train":
        return dist, None, None
    flat = to_numpy(table.column("samples").combine_chunks().flatten())
    return dist, to_numpy(table.column("flags")), flat


def train_statistics(columns: Sequence[WindowColumns], samples_per_window: int) -> JSONObject:
    """``channels`` and ``dist_m`` of the card's ``stats``: the training split's clean windows.

    ``columns``: :func:`window_columns` of the tables in the pipeline's order (those
    without ``flags``, other splits', are skipped). Needs only the training split, so
    :func:`morpinet_data.dataset.windows.build_dataset` starts it as soon as the last training
    table is written, while the other splits are still imported and windowed.
    """
    n_ch = len(SYNCED_IMU_CHANNELS)
    train = [
        (flat.reshape(-1, n_ch, samples_per_window), flags == 0, dist)
        for dist, flags, flat in columns
        if flags is not None and flat is not None and dist.size
    ]

    def channel(c: int) -> JSONObject:
        # One channel's clean samples, recording after recording: ~1/6 of the split's
        # samples in memory at a time, not a copy of them all.
        return _summary(np.concatenate([x[clean, c, :].ravel() for x, clean, _ in train]))

    channels: JSONObject = {}
    if train:
        # Threads: the sorts run without the GIL; the summaries in channel order.
        with ThreadPoolExecutor(max_workers=usable_cpus(4)) as pool:
            channels = dict(zip(SYNCED_IMU_CHANNELS, pool.map(channel, range(n_ch)), strict=True))
    ds = [dist[clean] for _, clean, dist in train]
    return {"channels": channels, "dist_m": _summary(np.concatenate(ds) if ds else np.zeros(0))}


def card_extras(
    dataset_dir: Path,
    recordings: Sequence[JSONObject],
    samples_per_window: int,
    columns: Sequence[WindowColumns],
    train: JSONObject | None = None,
) -> dict[str, JSON]:
    """``features``, ``rates``, ``stats`` and ``files`` of a dataset folder (see the module).

    ``columns``: :func:`window_columns` of each recording's table as it was written
    to its Parquet file (in the order of ``recordings``). ``train``: what
    :func:`train_statistics` gives for them, when the caller has it already.
    """
    if train is None:
        train = train_statistics(columns, samples_per_window)

    def one(item: tuple[JSONObject, WindowColumns]) -> tuple[str, JSONObject]:
        r, (dist, _, _) = item
        name = str(r["parquet"])
        path = Path(dataset_dir) / WINDOWS_DIR / name
        record: JSONObject = {
            "sha256": sha256_file(path),
            "size_bytes": path.stat().st_size,
            "rows": int(dist.size),
            "split": str(r["split"]),
        }
        return f"{WINDOWS_DIR}/{name}", record

    # Threads (hashing runs without the GIL), in the recordings' order: the same card
    # for any thread count.
    with ThreadPoolExecutor(max_workers=usable_cpus(4)) as pool:
        files: JSONObject = dict(pool.map(one, zip(recordings, columns, strict=True)))
    dist_by_split: dict[str, list[npt.NDArray[np.float64]]] = {}
    for r, (dist, _, _) in zip(recordings, columns, strict=True):
        dist_by_split.setdefault(str(r["split"]), []).append(dist)
    stats: JSONObject = {
        "split": "train",
        "over": "clean windows (flags == 0), every IMU; a sample counts once per window",
        "quantile_levels": list(QUANTILE_LEVELS),
        "channels": train["channels"],
        "dist_m": train["dist_m"],
        "dist_m_by_split": {s: _summary(np.concatenate(v)) for s, v in dist_by_split.items()},
        "dist_m_by_split_over": "every row of the split (flags ignored)",
    }
    feats: JSONObject = dict(features(samples_per_window).items())
    return {
        "features": feats,
        "rates": {"imu_hz": float(IMU_RATE_HZ), "rtk_hz": RTK_RATE_HZ},
        "stats": stats,
        "files": files,
    }


def readme_text(card: DatasetCard) -> str:
    """The Hugging Face dataset card (YAML front matter + a short description)."""
    import yaml

    by_split: dict[str, list[str]] = {}
    for path, f in card.files.items():
        by_split.setdefault(str(f["split"]), []).append(path)
    front = {
        "license": "other",
        "license_name": "morpinet-public",
        "license_link": "https://github.com/ansfl/MoRPINet",
        "citation": "Etzion, Cohen, Levy, Yampolsky, Klein: Snake-Inspired Mobile Robot "
        "Positioning with Hybrid Learning, arXiv 2411.17430 (2024)",
        "pretty_name": f"MoRPINet windows ({card.pipeline['name']})",
        "tags": ["imu", "inertial-navigation", "gnss", "robotics", "time-series"],
        "configs": [
            {
                "config_name": "default",
                "data_files": [{"split": s, "path": sorted(p)} for s, p in by_split.items()],
            }
        ],
    }
    head = yaml.safe_dump(front, sort_keys=False, default_flow_style=False)
    table = "\n".join(
        f"| {s} | {card.splits[s].rows_before} | {card.splits[s].rows_after} | "
        f"{', '.join(card.splits[s].recordings)} |"
        for s in by_split
    )
    return f"""---
{head}---

# MoRPINet windows: pipeline `{card.pipeline["name"]}`

Windows of {card.window["samples"]} IMU samples ({card.window["duration_s"]} s at
{card.rates["imu_hz"]:g} Hz) from a snake-driving robot's Movella DOT IMUs, with GT distance
and heading from RTK ({card.rates["rtk_hz"]:g} Hz). One row per (IMU, window). Columns,
dtypes and units: `features` in `dataset.json`; per-channel statistics: `stats`.

`samples` is 6 x 24 float32, channel-major (accel x, y, z in m/s^2, then gyro x, y, z in
rad/s; body frame x forward, y right, z down; uncalibrated). `flags == 0` is the clean set
(train and val are cleaned; see `cleaning` in `dataset.json`).

| split | rows | clean rows | recordings |
|---|---|---|---|
{table}

```python
import datasets, polars as pl, pyarrow.dataset as pads
ds = datasets.load_dataset("path/to/this/folder")          # every split above
tbl = pads.dataset("path/to/this/folder/windows").to_table()
df = pl.read_parquet("path/to/this/folder/windows/*.parquet")
```

Made by morpinet-data {card.tool_version} from the public MoRPINet dataset. Cite:

```bibtex
{CITATION}
```
"""


def write_readme(dataset_dir: Path, card: DatasetCard) -> Path:
    """Write ``README.md`` (the dataset card) into ``dataset_dir`` atomically."""
    from morpinet_data.core.atomic import atomic_output

    path = Path(dataset_dir) / DATASET_README
    with atomic_output(path) as f:
        f.write(readme_text(card).encode())
    return path


# ---------------------------------------------------------------------------
# dataset.json from the per-recording results of build_dataset

_SPLIT_COUNTS = (
    "windows_before",
    "windows_after",
    "rows_before",
    "rows_after",
    "gt_interpolated_windows",
)
_SPLIT_SECONDS = ("covered_s_before", "covered_s_after")


def dataset_card(
    stage: Path, pipe: Pipeline, results: list[dict[str, Any]], train: JSONObject
) -> DatasetCard:
    """The card with its features, rates, statistics and file hashes, as a typed record.

    ``stage``: the dataset folder being written (its ``windows/`` are hashed);
    ``results``: the per-recording results of the windowing, in the pipeline's order;
    ``train``: :func:`train_statistics` of the training split's tables."""
    doc = card_document(pipe, results)
    columns = [r["_columns"] for r in results]
    doc.update(card_extras(stage, doc["recordings"], pipe.windows.samples, columns, train))
    return DatasetCard.from_dict(doc, "dataset.json")


def card_document(pipe: Pipeline, results: list[dict[str, Any]]) -> dict[str, Any]:
    """``dataset.json`` without :func:`card_extras`: the pipeline, window, units, frames,
    conventions, cleaning, per-split totals, recordings, missing recordings and the
    training split's normalization."""
    return {
        "schema_version": DATASET_SCHEMA_VERSION,
        "tool": "morpinet-data",
        "tool_version": __version__,
        "pipeline": {
            "name": pipe.name,
            "file": pipe.path.name,
            "definition_sha256": pipe.dataset_sha256,
            "definition": "sha256 of the recordings, windows and cleaning sections (canonical JSON)",
        },
        "window": _window_section(pipe.windows),
        **_conventions(),
        "cleaning": _cleaning_section(pipe.cleaning),
        "splits": split_totals(results),
        "recordings": [{k: v for k, v in r.items() if not k.startswith("_")} for r in results],
        "missing": [
            {"name": r.name, "split": r.split, "reason": r.missing, "note": r.note}
            for r in pipe.recordings
            if r.missing is not None
        ],
        "normalization": normalization([r for r in results if r["split"] == "train"]),
    }


def normalization(train: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-channel mean and std (accel m/s^2, gyro rad/s) over the clean windows' samples
    of the training recordings' results (their ``_sum``, ``_sumsq`` and ``_n``)."""
    n = sum(r["_n"] for r in train)
    if not n:
        return {"split": "train", "samples": 0, "note": "no training split in this pipeline"}
    s = np.sum([r["_sum"] for r in train], axis=0)
    ss = np.sum([r["_sumsq"] for r in train], axis=0)
    mean = s / n
    std = np.sqrt(np.maximum(ss / n - mean**2, 0.0))
    return {
        "split": "train",
        "over": "clean windows' samples, every IMU",
        "samples": int(n),
        "channels": list(CHANNELS),
        "mean": [round(float(v), 9) for v in mean],
        "std": [round(float(v), 9) for v in std],
    }


def split_totals(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per split (in the order the results first name it): its recordings and the sums of
    their window and row counts and covered seconds (rounded to 1 ms at each step)."""
    splits: dict[str, Any] = {}
    for r in results:
        sp = splits.setdefault(
            r["split"],
            {
                "recordings": [],
                "windows_before": 0,
                "windows_after": 0,
                "rows_before": 0,
                "rows_after": 0,
                "covered_s_before": 0.0,
                "covered_s_after": 0.0,
                "gt_interpolated_windows": 0,
            },
        )
        sp["recordings"].append(r["name"])
        for key in _SPLIT_COUNTS:
            sp[key] += r[key]
        for key in _SPLIT_SECONDS:
            sp[key] = round(sp[key] + r[key], 3)
    return splits


def _window_section(win: WindowConfig) -> dict[str, Any]:
    return {
        "samples": win.samples,
        "epochs": win.epochs,
        "duration_s": win.samples / 120,
        "stride_epochs": {
            "train": win.train_stride_epochs,
            "val": win.train_stride_epochs,
            "other": win.test_stride_epochs,
        },
        "target": "GT between RTK epochs k and k + epochs; IMU samples 12k .. 12k + samples",
    }


def _conventions() -> dict[str, Any]:
    """The card's ``units``, ``frames`` and ``conventions`` sections (fixed texts)."""
    return {
        "units": {
            "samples": "accel m/s^2, gyro rad/s",
            "dist_m": "m",
            "heading_rad": "rad",
            "dheading_rad": "rad",
            "start_ns": "ns on the recording's time base",
        },
        "frames": {"imu": "body: x forward, y right, z down", "gt": "local NED (horizontal N, E)"},
        "conventions": {
            "samples": "fixed_size_list<float32>[144], channel-major: 24 accel x, 24 accel y, "
            "24 accel z, 24 gyro x, 24 gyro y, 24 gyro z; uncalibrated (raw synced values)",
            "heading_rad": "atan2(dN, dE) in [0, 2pi): the angle from East toward North (publisher's)",
            "dheading_rad": "heading_rad minus the previous window's, wrapped to (-pi, pi]; null for "
            "a segment's first window",
            "windows": "never cross a recording boundary, a rejected span or a static span",
            "final_window": "kept (the publisher's loop drops each recording's last window)",
        },
    }


def _cleaning_section(clean: CleaningConfig) -> dict[str, Any]:
    return {
        **asdict(clean),
        "applies_to": ["train", "val"],
        "flags": {str(b): m for b, m in FLAGS.items()},
        "other_flags": {str(FLAG_GT_INTERPOLATED): GT_INTERPOLATED},
        "note": "each recording's first window is dropped, as the publisher meant; its code "
        "instead drops two fixed positions of the concatenated set (its index bookkeeping "
        "runs before the indices exist)",
    }
