"""Windowed training sets: synced MCAP -> Parquet windows + ``dataset.json``.

Window ``k`` spans RTK epochs ``k .. k + 2`` (``windows.samples / 12`` epochs):
IMU samples ``12 k .. 12 k + 24`` (0.2 s) and the ground truth between the RTK
positions of epochs ``k`` and ``k + 2``:

* ``dist_m``: horizontal distance, metres;
* ``heading_rad``: ``atan2(dN, dE)`` in ``[0, 2 pi)``, the angle from East toward
  North (the publisher's convention; *not* a compass heading);
* ``dheading_rad``: change of ``heading_rad`` from the previous window of the
  same segment, wrapped to ``(-pi, pi]``; NaN for a segment's first window.

Windows never cross a recording boundary, a rejected span (RTK outage, float
fix, IMU gap) or a static span: for a recording synced from raw files only
epochs in its motion span count; a published recording is all motion. Stride is
1 epoch (12 samples overlap) for train/val, 2 epochs (no overlap) otherwise.

Cleaning (train and val only) as the publisher meant it: each recording's first
window, windows whose ``|dheading_rad|`` exceeds 0.5 rad and their neighbours,
windows longer than 0.5 m. The publisher's code drops two fixed positions of the
concatenated set instead of each recording's first window; we do what was
meant. Dropped windows stay in the Parquet with their reason in ``flags``
(``flags == 0`` is the clean set; :func:`~morpinet_data.dataset.loading.load_split`
filters on it by default).

Every complete window is kept: the publisher's loop silently drops each
recording's final window; its first ``M - 3`` windows (stride 1) are ours exactly.
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from morpinet_data.core.arrow import from_numpy, repeat_string
from morpinet_data.core.arrow import table as arrow_table
from morpinet_data.core.atomic import atomic_output, check_output_paths, swap_in_folder
from morpinet_data.core.memory import keep_freed_memory
from morpinet_data.dataset.card import dataset_card, train_statistics, window_columns, write_readme
from morpinet_data.dataset.handoff import synced_for_windows
from morpinet_data.dataset.loading import SplitTensors, load_split  # re-exported: their home before
from morpinet_data.dataset.pipeline import CleaningConfig, Pipeline, Recording, WindowConfig
from morpinet_data.dataset.window_format import (  # re-exported: their home before
    CHANNELS,
    DATASET_SCHEMA_VERSION,
    FLAG_DISTANCE,
    FLAG_FIRST,
    FLAG_GT_INTERPOLATED,
    FLAG_HEADING,
    FLAG_NEIGHBOUR,
    FLAGS,
    GT_INTERPOLATED,
    WINDOW_SCHEMA,
)
from morpinet_data.errors import MorpinetError
from morpinet_data.ingest.published import SAMPLES_PER_EPOCH, load_published, synced_is_current
from morpinet_data.mcap.synced import SyncedRecording
from morpinet_data.paths import DATASET_CARD, BuildLayout
from morpinet_data.records import DatasetCard, JSONObject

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
    "SplitTensors",
    "build_dataset",
    "gnss_measured",
    "load_split",
    "recording_windows",
    "synced_mcap_path",
    "window_table",
    "write_windows_parquet",
]

log = logging.getLogger(__name__)


def synced_mcap_path(rec: Recording, build: Path) -> Path:
    """Where the Makefile puts a recording's synced MCAP (:mod:`morpinet_data.paths`)."""
    return BuildLayout(Path(build)).synced_mcap(rec.name, published=rec.source == "published")


def _missing_synced(rec: Recording, mcap: Path, build: Path) -> str:
    """The error for a recording whose synced MCAP is not built yet, with how to build it."""
    if rec.source == "published":
        how = "windows --import-published imports it, as make dataset does"
    else:
        raw = BuildLayout(Path(build)).raw_mcap(rec.name)
        how = f"morpinet-data ingest ... --out {raw}, then morpinet-data sync {raw} --out {mcap}"
    return f"synced MCAP of recording {rec.name!r} not found ({how}; or make dataset)"


def usable_epochs(synced: SyncedRecording) -> npt.NDArray[np.bool_]:
    """(M,) epochs inside a motion span and outside every rejected span.

    A synced MCAP without a ``sync_report`` (the published import) is all motion.
    """
    m = synced.epoch_ns.size
    report = synced.metadata.get("sync_report")
    if not report:
        return ~synced.interpolated
    spans = json.loads(report.get("spans", "[]"))
    ok = np.zeros(m, dtype=bool)
    for s in spans:
        if s["kind"] == "motion":
            ok[s["start_epoch"] : s["end_epoch"]] = True
    for s in spans:
        if s["kind"] == "rejected":
            ok[s["start_epoch"] : s["end_epoch"]] = False
    return ok & ~synced.interpolated


def gnss_measured(synced: SyncedRecording) -> npt.NDArray[np.bool_] | None:
    """(M,) epochs that carry a measured GNSS fix, or None when none is interpolated.

    Ingest of a bag whose GNSS is below 10 Hz lists the measured epochs
    (``ingest_report.rtk.gnss_measured_utc_ns``, :mod:`morpinet_data.ingest.ros2`);
    ``sync`` keeps the raw file's ingest report, and its epochs are the raw fixes' times
    (matched here within 5 ms, the grid's tolerance).
    """
    text = synced.metadata.get("ingest_report", {}).get("rtk")
    if not text:
        return None
    doc = json.loads(text)
    if not isinstance(doc, dict) or not doc.get("gnss_interpolated"):
        return None
    measured = np.asarray(doc.get("gnss_measured_utc_ns", []), dtype=np.int64)
    t = synced.epoch_ns
    if measured.size == 0:
        return np.zeros(t.size, dtype=bool)
    j = np.clip(np.searchsorted(measured, t), 1, max(measured.size - 1, 1))
    near = np.minimum(
        np.abs(measured[np.minimum(j, measured.size - 1)] - t), np.abs(measured[j - 1] - t)
    )
    return np.asarray(near <= 5_000_000, dtype=bool)


def _window_starts(
    usable: npt.NDArray[np.bool_], span_epochs: int, stride: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """Window start epochs and whether each starts a new segment."""
    m = np.concatenate([[False], usable, [False]]).astype(np.int8)
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    ks: list[npt.NDArray[np.int64]] = []
    firsts: list[npt.NDArray[np.bool_]] = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        k = np.arange(a, b - span_epochs, stride, dtype=np.int64)  # k + span <= b - 1
        if k.size:
            ks.append(k)
            f = np.zeros(k.size, dtype=bool)
            f[0] = True
            firsts.append(f)
    if not ks:
        return np.zeros(0, np.int64), np.zeros(0, bool)
    return np.concatenate(ks), np.concatenate(firsts)


@dataclass(frozen=True)
class RecordingWindows:
    """Windows of one recording (shared by all its IMUs)."""

    start_epoch: npt.NDArray[np.int64]
    start_ns: npt.NDArray[np.int64]
    dist_m: npt.NDArray[np.float64]
    heading_rad: npt.NDArray[np.float64]
    dheading_rad: npt.NDArray[np.float64]
    flags: npt.NDArray[np.int32]


def recording_windows(
    synced: SyncedRecording, split: str, win: WindowConfig, clean: CleaningConfig
) -> RecordingWindows:
    """Window starts, GT targets and cleaning flags of one synced recording."""
    e = win.epochs
    k, first_of_segment = _window_starts(usable_epochs(synced), e, win.stride_for(split))
    d = synced.ned_m[k + e, :2] - synced.ned_m[k, :2]
    dist = np.hypot(d[:, 0], d[:, 1])
    heading = np.mod(np.arctan2(d[:, 0], d[:, 1]), 2 * np.pi)
    dhead = np.full(k.size, np.nan)
    if k.size > 1:
        dhead[1:] = np.mod(np.diff(heading) + np.pi, 2 * np.pi) - np.pi
    dhead[first_of_segment] = np.nan
    flags = np.zeros(k.size, dtype=np.int32)
    if split in ("train", "val") and k.size:
        if clean.drop_first_window:
            flags[0] |= FLAG_FIRST
        jump = np.nan_to_num(np.abs(dhead)) > clean.max_heading_change_rad
        flags[jump] |= FLAG_HEADING
        if clean.drop_neighbours:
            nb = np.zeros(k.size, dtype=bool)
            nb[:-1] |= jump[1:]
            nb[1:] |= jump[:-1]
            flags[nb & ~jump] |= FLAG_NEIGHBOUR
        flags[dist > clean.max_distance_m] |= FLAG_DISTANCE
    measured = gnss_measured(synced)
    if measured is not None and k.size:
        flags[~(measured[k] & measured[k + e])] |= FLAG_GT_INTERPOLATED
    return RecordingWindows(
        start_epoch=k,
        start_ns=synced.epoch_ns[k],
        dist_m=dist,
        heading_rad=heading,
        dheading_rad=dhead,
        flags=flags,
    )


def window_table(
    rec: Recording, synced: SyncedRecording, w: RecordingWindows, win: WindowConfig
) -> pa.Table:
    """Arrow table of one recording's windows, one row per (IMU, window)."""
    n = w.start_epoch.size
    idx = (SAMPLES_PER_EPOCH * w.start_epoch)[:, None] + np.arange(win.samples)
    parts = []
    for imu_id in sorted(synced.imu, key=lambda s: (len(s), s)):
        x = synced.imu[imu_id].astype(np.float32)[idx]  # (n, 24, 6)
        flat = np.ascontiguousarray(x.transpose(0, 2, 1)).reshape(-1)
        samples = pa.FixedSizeListArray.from_arrays(from_numpy(flat), 6 * win.samples)
        dh = from_numpy(w.dheading_rad, mask=np.isnan(w.dheading_rad))
        parts.append(
            arrow_table(
                [
                    repeat_string(rec.name, n),
                    repeat_string(imu_id, n),
                    repeat_string(rec.split, n),
                    from_numpy(np.arange(n, dtype=np.int32)),
                    from_numpy(w.start_epoch.astype(np.int32)),
                    from_numpy(w.start_ns.astype(np.int64)),
                    samples,
                    from_numpy(w.dist_m),
                    from_numpy(w.heading_rad),
                    dh,
                    from_numpy(w.flags),
                ],
                WINDOW_SCHEMA,
            )
        )
    return pa.concat_tables(parts) if parts else WINDOW_SCHEMA.empty_table()


def _covered_s(start_epoch: npt.NDArray[np.int64], span: int) -> float:
    if start_epoch.size == 0:
        return 0.0
    covered = np.unique((start_epoch[:, None] + np.arange(span)).ravel())
    return round(covered.size * 0.1, 3)


def write_windows_parquet(table: pa.Table, f: Any) -> None:
    """Write one recording's windows table to the open file ``f`` as Parquet.

    zstd at its fast level -3: most of the bytes are float32 samples, which zstd
    barely shrinks (level 1: 7.93 MB for r's 27 k windows; -3: 8.44 MB, in 0.57x
    the time). Dictionary-encoded ``recording``, ``imu``, ``split``; column statistics.
    """
    pq.write_table(
        table,
        f,
        compression="zstd",
        compression_level=-3,
        use_dictionary=["recording", "imu", "split"],
        write_statistics=True,
    )


_Job = tuple[Recording, str, str, Pipeline, str | None]  # rec, MCAP, Parquet, pipeline, import root


def _one_recording(args: _Job, compress_threads: int | None = None) -> dict[str, Any]:
    """Window one recording into its Parquet file (worker entry point).

    With an import root, the published recording is first imported to its synced
    MCAP (and hand-off) here, and windowed from what was just written
    (``compress_threads``: the writer's, see :func:`morpinet_data.mcap.writer.write_mcap`).
    """
    rec, mcap_s, out_s, pipe, import_root = args
    mcap, out = Path(mcap_s), Path(out_s)
    synced: SyncedRecording | None = None
    if import_root is not None:  # the arrays just written, and the writer's hash
        from morpinet_data.dataset.handoff import import_published_one

        digest, synced = import_published_one(Path(import_root), rec.name, mcap, compress_threads)
    if synced is None:
        # The import's hand-off of the arrays it wrote to exactly these MCAP bytes, else
        # the MCAP's messages (see morpinet_data.dataset.handoff); digest: the MCAP's sha256.
        synced, digest = synced_for_windows(mcap)
    w = recording_windows(synced, rec.split, pipe.windows, pipe.cleaning)
    table = window_table(rec, synced, w, pipe.windows)
    with atomic_output(out) as f:
        write_windows_parquet(table, f)
    samples = synced.imu
    first = next(iter(samples.values()))
    clean = w.flags == 0
    sums, sumsq, count = _clean_sample_sums(samples, w.start_epoch[clean], pipe.windows.samples)
    return {
        "name": rec.name,
        "split": rec.split,
        "source": rec.source,
        "note": rec.note,
        "imus": sorted(samples, key=lambda s: (len(s), s)),
        "mcap": mcap.name,
        "mcap_sha256": digest,
        "epochs": int(synced.epoch_ns.size),
        "imu_samples": int(first.shape[0]),
        "parquet": out.name,
        "stride_epochs": pipe.windows.stride_for(rec.split),
        "windows_before": int(w.flags.size),
        "windows_after": int(clean.sum()),
        "rows_before": int(w.flags.size * len(samples)),
        "rows_after": int(clean.sum() * len(samples)),
        "covered_s_before": _covered_s(w.start_epoch, pipe.windows.epochs),
        "covered_s_after": _covered_s(w.start_epoch[clean], pipe.windows.epochs),
        "dropped": {FLAGS[b]: int(((w.flags & b) > 0).sum()) for b in FLAGS},
        "gt_interpolated_windows": int(((w.flags & FLAG_GT_INTERPOLATED) > 0).sum()),
        "_sum": sums.tolist(),
        "_sumsq": sumsq.tolist(),
        "_n": count,
        "_columns": window_columns(table, rec.split),  # the card's statistics (card_extras)
    }


def _clean_sample_sums(
    samples: dict[str, npt.NDArray[np.float64]],
    clean_start_epoch: npt.NDArray[np.int64],
    window_samples: int,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], int]:
    """Per-channel sums and sums of squares (6,) over the clean windows' samples of every
    IMU (a sample counts once per clean window covering it), and their count, for the
    training-split normalization: O(samples)."""
    first = next(iter(samples.values()))
    cover = np.zeros(first.shape[0] + 1, dtype=np.int64)
    np.add.at(cover, SAMPLES_PER_EPOCH * clean_start_epoch, 1)
    np.add.at(cover, SAMPLES_PER_EPOCH * clean_start_epoch + window_samples, -1)
    weight = np.cumsum(cover[:-1]).astype(np.float64)
    sums = np.zeros(6)
    sumsq = np.zeros(6)
    for a in samples.values():
        sums += weight @ a
        sumsq += weight @ (a * a)
    return sums, sumsq, int(weight.sum()) * len(samples)


class _TrainStatistics:
    """The card's training statistics (:func:`train_statistics`), started in a thread
    as soon as the last training recording is windowed: their sorts run while the
    other splits are still imported and windowed, not after every recording.

    ``train``: the training recordings' names in the pipeline's order. The tables
    are taken in that order whatever order they come in, so the statistics are
    those of one pass over the finished dataset, bit for bit.
    """

    def __init__(self, train: Sequence[str], samples: int) -> None:
        self.train, self.samples = list(train), samples
        self.columns: dict[str, Any] = {}
        self.pool = ThreadPoolExecutor(max_workers=1)
        self.future: Future[JSONObject] | None = None

    def add(self, res: dict[str, Any]) -> None:
        """One recording's result (any split), as it comes."""
        if res["name"] in self.train:
            self.columns[res["name"]] = res["_columns"]
            if len(self.columns) == len(self.train):
                self.future = self.pool.submit(train_statistics, self._tables(), self.samples)

    def _tables(self) -> list[Any]:
        return [self.columns[n] for n in self.train if n in self.columns]

    def result(self) -> JSONObject:
        """The statistics; computed here, from the tables that came, if they never started
        (a pipeline without a training split)."""
        if self.future is None:
            return train_statistics(self._tables(), self.samples)
        return self.future.result()


@keep_freed_memory()
def build_dataset(
    pipe: Pipeline,
    build: Path,
    out: Path,
    jobs: int = 1,
    progress: Any = None,
    engine: Any = None,
    import_published: bool = False,
) -> DatasetCard:
    """Window every available recording of ``pipe`` and write ``dataset.json``.

    Inputs are the synced MCAPs the Makefile built (:func:`synced_mcap_path`).
    ``import_published``: first import, in the same worker, each published
    recording whose synced MCAP is missing or older than its arrays (the rule of
    ``import-published --out-dir``; MCAP and hand-off are written as it writes
    them) and window it from what was just written: one process for both stages,
    no second hash or read of the MCAP (``make dataset``).
    Outputs: ``out/windows/<recording>.parquet``, ``out/dataset.json`` (a
    :class:`~morpinet_data.records.DatasetCard`) and ``out/README.md`` (the Hugging
    Face dataset card), written atomically and deterministically (same inputs,
    same bytes).

    ``jobs``: recordings are windowed in ``jobs`` threads (the hand-off, the CDR
    decoding, hashing, windowing and the Parquet writer run without the GIL).
    ``engine`` (a :class:`morpinet_data.scale.engine.Engine`) maps the per-recording stage
    on the local pool or Ray instead.

    Raises:
        MorpinetError: a synced MCAP is missing or breaks the contract.
    """
    build, out = Path(build), Path(out)
    recs = pipe.available()
    # Build in a staging folder and swap it in at the end: a failure leaves the
    # previous dataset (or nothing) behind, never a mix.
    check_output_paths(out, folder=True)  # a file in the way: one error naming the output
    stage = out.parent / f".{out.name}.partial"
    if stage.exists():
        shutil.rmtree(stage)
    # (A published recording is available only with a dataset root: pipe.data_root.)
    jobs_list = _plan_jobs(pipe, recs, build, stage, pipe.data_root if import_published else None)
    (stage / "windows").mkdir(parents=True)
    early = _TrainStatistics([r.name for r in recs if r.split == "train"], pipe.windows.samples)

    def done(res: dict[str, Any]) -> None:  # each result as it comes, on any engine
        early.add(res)
        if progress:
            progress(res["name"])

    try:
        results = _run_jobs(jobs_list, jobs, engine, done)
        order = {r.name: i for i, r in enumerate(recs)}
        results.sort(key=lambda r: order[r["name"]])
        card = dataset_card(stage, pipe, results, early.result())
        card.write(stage / DATASET_CARD)
        write_readme(stage, card)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    finally:
        early.pool.shutdown(cancel_futures=True)
    swap_in_folder(stage, out)
    return card


def _plan_jobs(
    pipe: Pipeline, recs: Sequence[Recording], build: Path, stage: Path, data_root: Path | None
) -> list[_Job]:
    """One job per recording, largest input first (so the workers, threads or Ray tasks,
    finish together); its Parquet goes to ``stage/windows/``.

    With ``data_root``, a published recording whose synced MCAP is missing or older than
    its arrays is imported by its job (the arrays' shapes checked here, before any work).

    Raises:
        MorpinetError: a recording's synced MCAP is missing (and not imported).
    """
    jobs_list: list[_Job] = []
    size: dict[str, int] = {}  # bytes of each job's input (the arrays it imports, or its MCAP)
    for r in recs:
        mcap = synced_mcap_path(r, build)
        root = None
        if data_root is not None and r.source == "published":
            # As import-published does: shapes checked before any work (a broken array
            # fails here, before another recording's MCAP is written), then the import
            # is due only where the MCAP is missing or older than the arrays.
            traj = load_published(data_root, r.name, check_values=False)
            if not synced_is_current(traj.files, mcap):
                root = str(data_root)
                size[r.name] = sum(p.stat().st_size for p in traj.files)
        if root is None:
            if not mcap.exists():
                raise MorpinetError(_missing_synced(r, mcap, build), path=mcap)
            size[r.name] = mcap.stat().st_size
        parquet = str(stage / "windows" / f"{r.slug}.parquet")
        jobs_list.append((r, str(mcap), parquet, pipe, root))
    # The results are put back in the pipeline's order by build_dataset.
    jobs_list.sort(key=lambda j: -size[j[0].name])
    return jobs_list


def _run_jobs(
    jobs_list: list[_Job],
    jobs: int,
    engine: Any,
    done: Callable[[dict[str, Any]], None],
) -> list[dict[str, Any]]:
    """Each job's :func:`_one_recording` result, in the jobs' order; ``done`` of each as
    it comes. ``engine``: one task per recording; else ``jobs`` threads."""
    if engine is not None:
        results: list[dict[str, Any]] = engine.map(_one_recording, jobs_list, done)
        return results
    # Threads cost nothing to start (a spawned process re-imports everything:
    # with the MCAPs in CDR, 3.3-3.7 s against 2.3 s for the paper's 18 MCAPs
    # without hand-offs). With several, each compresses its own MCAP's chunks
    # (they fill the cores already: more threads would only take turns).
    one = partial(
        _one_recording,
        compress_threads=1 if jobs > 1 and len(jobs_list) > 1 else None,
    )
    results = []
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as threads:
        for res in threads.map(one, jobs_list):
            results.append(res)
            done(res)
    return results
