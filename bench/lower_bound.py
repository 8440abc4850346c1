"""The Parquet lower bound of ``make dataset``: npy -> the same windows -> zstd Parquet.

No MCAP and no JSON: each published trajectory's arrays are loaded with
``np.load`` and turned into the arrays the synced contract carries (gyro deg/s ->
rad/s, the 100 ms epoch grid: :func:`morpinet_data.dataset.handoff.published_arrays`),
then windowed and written with the project's own windowing and Parquet settings,
one file per recording (``OUT/windows/<slug>.parquet``). The rows are the
project's rows (``tests/test_bench.py`` checks it); the time is what the build
would cost if the synced MCAP were not a stage.

    python bench/lower_bound.py pipelines/paper.yaml --data ROOT --out DIR

prints one JSON line: ``seconds`` (in process, from the first ``np.load`` to the
last Parquet file), ``rows``, ``recordings``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from morpinet_data.core.atomic import atomic_output  # noqa: E402
from morpinet_data.dataset.handoff import published_arrays  # noqa: E402
from morpinet_data.dataset.pipeline import Pipeline, load_pipeline  # noqa: E402
from morpinet_data.dataset.windows import (  # noqa: E402
    recording_windows,
    window_table,
    write_windows_parquet,
)
from morpinet_data.ingest.published import load_published  # noqa: E402
from morpinet_data.mcap.synced import SyncedRecording, imu_sample_times_ns  # noqa: E402


def synced_from_npy(root: Path, name: str) -> SyncedRecording:
    """What ``read_synced`` gives for the import of ``name``, straight from its arrays."""
    traj = load_published(root, name)
    epoch_ns, imus = published_arrays(traj)
    m = epoch_ns.size
    return SyncedRecording(
        name=name.replace("/", "_"),
        epoch_ns=epoch_ns,
        ned_m=traj.ned_m,
        quality=["unknown"] * m,
        interpolated=np.zeros(m, bool),
        imu={i: v for i, (_, v) in imus.items()},
        imu_time_ns={i: imu_sample_times_ns(v.shape[0], epoch_ns) for i, (_, v) in imus.items()},
        source_index={i: c for i, (c, _) in imus.items()},
        metadata={},
    )


def build(pipe: Pipeline, root: Path, out: Path) -> int:
    """Write the windows of every published recording of ``pipe``; returns the row count."""
    rows = 0
    for rec in pipe.available():
        if rec.source != "published":
            continue
        synced = synced_from_npy(root, rec.name)
        w = recording_windows(synced, rec.split, pipe.windows, pipe.cleaning)
        table = window_table(rec, synced, w, pipe.windows)
        with atomic_output(out / "windows" / f"{rec.slug}.parquet") as f:
            write_windows_parquet(table, f)  # the project's own Parquet settings
        rows += table.num_rows
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pipeline", type=Path)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    pipe = load_pipeline(args.pipeline, args.data)
    t0 = time.perf_counter()
    rows = build(pipe, args.data, args.out)
    seconds = time.perf_counter() - t0
    n = sum(1 for r in pipe.available() if r.source == "published")
    print(json.dumps({"seconds": seconds, "rows": rows, "recordings": n}))


if __name__ == "__main__":
    main()
