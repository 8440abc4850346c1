"""The Python API: one function per stage, each writing all of its outputs.

The command line (:mod:`morpinet_data.cli.app`) only parses arguments, calls these and
prints; the benchmarks and tests call the same functions::

    from pathlib import Path
    from morpinet_data import api

    raw = api.ingest(["data/sample/raw_imu_g_4.csv.gz", ("5", Path("data/sample/raw_imu_g_5.csv.gz"))],
                     Path("data/sample/rtk_g.nmea.gz"), Path("build/mcap/raw/g.mcap"), recording="g")
    synced = api.sync(raw.out, Path("build/mcap/synced/g.mcap"), report=Path("build/reports/sync/g.json"))
    ds = api.windows(Path("pipelines/sample.yaml"))                  # -> build/datasets/sample
    res = api.evaluate(Path("pipelines/sample.yaml"), model_dir=Path("models/paper"))
    print(res.metrics.prmse_m("MoRPINet"))                          # m

Every function raises :class:`~morpinet_data.errors.MorpinetError` for bad input
(the CLI prints it as one ``error:`` line) and leaves no half-written file behind.
``progress`` callbacks get ``(done, total, text)``; the CLI turns them into a bar on a
terminal and into one log line per step (or per N epochs) otherwise.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from morpinet_data.core.memory import keep_freed_memory
from morpinet_data.core.paths_guard import check_distinct
from morpinet_data.errors import MorpinetError, need_file
from morpinet_data.paths import MODEL_CARD, ONNX, REPORT_MD, WEIGHTS, BuildLayout, slug
from morpinet_data.records import JSON, DatasetCard, JSONObject, Metrics, ModelCard, SyncReport

if TYPE_CHECKING:
    from morpinet_data.dataset.pipeline import Pipeline
    from morpinet_data.evaluation.stream import NavigateResult
    from morpinet_data.export.bag import BagExport
    from morpinet_data.ingest.dot_csv import DotExport
    from morpinet_data.ingest.rtk import RtkFixes
    from morpinet_data.model.dnet import DNet
    from morpinet_data.model.train import TrainConfig, TrainResult
    from morpinet_data.scale.engine import Engine
    from morpinet_data.sync.align import SyncConfig

__all__ = [
    "EvaluateResult",
    "ImportResult",
    "IngestResult",
    "LoadedModel",
    "ProgressFn",
    "SyncOutcome",
    "TrainOutcome",
    "WindowsResult",
    "evaluate",
    "export_bag",
    "export_onnx",
    "import_published",
    "ingest",
    "ingest_bag",
    "ingest_sync",
    "load_model",
    "navigate",
    "plan",
    "sync",
    "train",
    "windows",
]

log = logging.getLogger(__name__)

ProgressFn = Callable[[int, int, str], None]
"""``progress(done, total, text)``: ``done`` of ``total`` steps (files, recordings, epochs)."""


def _tick(progress: ProgressFn | None, done: int, total: int, text: str) -> None:
    if progress is not None:
        progress(done, total, text)


def _need_out(path: Path, suffix: str) -> None:
    if Path(path).suffix != suffix:
        raise MorpinetError(f"output must end in {suffix}", path=path)
    if Path(path).is_dir():
        raise MorpinetError("is a directory", path=path)


def _need_torch(verb: str) -> None:
    try:
        import torch  # noqa: F401
    except ImportError:
        raise MorpinetError(
            f"{verb} needs torch, which is not installed: pip install torch==2.13.0 "
            "(the CPU wheel), or pip install 'morpinet-data[torch]'"
        ) from None


def _engine(kind: str, jobs: int) -> Engine | None:
    """``None`` for the default local path, else the engine (ray: checked installed first)."""
    from morpinet_data.scale.engine import ENGINES, Engine, require_ray

    if kind not in ENGINES:
        raise MorpinetError(f"--engine {kind!r}: expected {' or '.join(ENGINES)}")
    if kind == "local":
        return None
    require_ray()  # before any work
    return Engine(kind, jobs)


def _pipeline(pipeline: Path | Pipeline, data: Path | None, check_sources: bool = True) -> Pipeline:
    from morpinet_data.dataset.pipeline import as_pipeline

    return as_pipeline(pipeline, data, check_sources)


# ---------------------------------------------------------------------------
# ingest, sync, import


@dataclass(frozen=True)
class IngestResult:
    """A written raw MCAP and what was read into it (row accounting in each report)."""

    out: Path
    exports: list[DotExport]
    fixes: RtkFixes


def ingest(
    imu: Sequence[Path | str | tuple[str | None, Path]],
    rtk: Path,
    out: Path,
    recording: str | None = None,
    date: str | None = None,
    progress: ProgressFn | None = None,
) -> IngestResult:
    """Raw DOT exports (one per IMU; ``(id, path)`` to name the id) + an RTK log -> raw MCAP.

    The IMU id defaults to the file stem's trailing ``_<n>``; ``date`` (YYYY-MM-DD) is
    for NMEA logs with GGA but no RMC/ZDA. ``recording`` defaults to ``out``'s stem.
    """
    import re

    from morpinet_data.ingest.dot_csv import read_dot_csv
    from morpinet_data.ingest.rtk import read_rtk_log
    from morpinet_data.mcap.raw import EncodedExport, EncodedFixes, encode_export, encode_fixes
    from morpinet_data.scale.raw_ingest import write_encoded_raw_mcap

    specs = [s if isinstance(s, tuple) else (None, Path(s)) for s in imu]
    if not specs:
        raise MorpinetError("ingest needs at least one IMU export")
    for _, p in specs:
        need_file(p, "IMU export")
    need_file(Path(rtk), "RTK log")
    _need_out(Path(out), ".mcap")
    if date is not None and not re.fullmatch(r"\d{4}-\d{2}-\d{2}", date):
        raise MorpinetError(f"--date {date!r}: expected YYYY-MM-DD", path=rtk)
    check_distinct(
        [*(("the IMU export", p) for _, p in specs), ("the RTK log", rtk)], [("--out", out)]
    )
    # The IMU ids come from the names: checked before any file is parsed.
    from morpinet_data.ingest.dot_csv import imu_id_from_path

    ids = [str(i) if i is not None else imu_id_from_path(Path(p)) for i, p in specs]
    for k, (imu_id, (_, path)) in enumerate(zip(ids, specs, strict=True)):
        if imu_id in ids[:k]:
            first = specs[ids.index(imu_id)][1]
            raise MorpinetError(
                f"two exports have the same IMU id {imu_id!r} ({first} and {path}); "
                "name them as ID=PATH",
                path=path,
            )
    specs = [(i, Path(p)) for i, (_, p) in zip(ids, specs, strict=True)]
    from concurrent.futures import ThreadPoolExecutor

    from morpinet_data.core.cpus import usable_cpus

    total = len(specs) + 2

    def read_export(path: Path, imu_id: str | None) -> EncodedExport[DotExport]:
        return encode_export(read_dot_csv(path, imu_id=imu_id))

    def read_fixes() -> EncodedFixes[RtkFixes]:
        return encode_fixes(read_rtk_log(Path(rtk), date=date))

    # Every export and the RTK log are read at once in threads (the parsers run in
    # polars and numpy, without the GIL), each encoded into its messages in the thread
    # that parsed it, as soon as it is parsed; results and the first error come in the
    # order of the inputs, so messages do not depend on timing.
    with ThreadPoolExecutor(max_workers=usable_cpus(len(specs) + 1)) as pool:
        rtk_job = pool.submit(read_fixes)
        jobs = [pool.submit(read_export, Path(p), i) for i, p in specs]
        encoded = []
        for i, ((_, path), job) in enumerate(zip(specs, jobs, strict=True)):
            _tick(progress, i, total, f"reading {Path(path).name}")
            encoded.append(job.result())
        _tick(progress, len(specs), total, f"reading {Path(rtk).name}")
        rtk_encoded = rtk_job.result()
    exports, fixes = [e.export for e in encoded], rtk_encoded.fixes
    _tick(progress, len(specs) + 1, total, f"writing {Path(out).name}")
    write_encoded_raw_mcap(Path(out), recording or Path(out).stem, encoded, rtk_encoded)
    _tick(progress, total, total, "done")
    return IngestResult(out=Path(out), exports=exports, fixes=fixes)


def ingest_bag(
    bag: Path,
    out: Path,
    imu: dict[str, str] | None = None,
    gnss: str | None = None,
    mounts: dict[str, str] | None = None,
    recording: str | None = None,
    date: str | None = None,
    progress: ProgressFn | None = None,
    min_imu_hz: float | None = None,
) -> IngestResult:
    """A ROS 2 bag (rosbag2 folder, or a bare ``.mcap`` / ``.db3``) -> raw MCAP.

    The same raw contract as :func:`ingest` (``sync`` and every later stage run
    unchanged). ``imu``: id -> ``sensor_msgs/msg/Imu`` topic (default: every Imu
    topic); ``gnss``: the NavSatFix or ``nmea_msgs/msg/Sentence`` topic (default: the
    one there is); ``mounts``: id -> mounting (``flu`` default, ``frd``,
    ``upside-down``, ``rpy:R,P,Y`` degrees, ``xyzw:X,Y,Z,W``); ``date``: for GGA-only
    NMEA sentences; ``min_imu_hz``: the IMU rate floor (default 60 Hz, what D-Net's
    window needs). Sample time: ``header.stamp`` (see :mod:`morpinet_data.ingest.ros2`,
    which also says how other rates are resampled). Needs the ``ros`` extra.
    """
    from dataclasses import replace

    from morpinet_data.core.digest import file_record
    from morpinet_data.ingest.ros2 import read_bag, require_rosbags
    from morpinet_data.mcap.raw import encode_export, encode_fixes
    from morpinet_data.scale.raw_ingest import write_encoded_raw_mcap

    require_rosbags("ingest --bag")
    if not Path(bag).exists():
        raise MorpinetError("bag not found", path=bag)
    _need_out(Path(out), ".mcap")
    whole = [("the bag folder", bag)] if Path(bag).is_dir() else []
    check_distinct([] if whole else [("the bag", bag)], [("--out", out)], trees=whole)
    if date is not None:
        import re

        if not re.fullmatch(r"\d{4}-\d{2}-\d{2}", date):
            raise MorpinetError(f"--date {date!r}: expected YYYY-MM-DD", path=bag)
    _tick(progress, 0, 3, f"reading {Path(bag).name}")
    floor = {} if min_imu_hz is None else {"min_imu_hz": float(min_imu_hz)}
    rec = read_bag(Path(bag), imu=imu, gnss=gnss, mounts=mounts, date=date, **floor)
    _tick(progress, 1, 3, "encoding")
    files = [*rec.files, *([Path(bag) / "metadata.yaml"] if Path(bag).is_dir() else [])]
    bag_files = [file_record(f) for f in files]
    base = {**bag_files[0], "bag": str(bag)}
    encoded = []
    for k, e in enumerate(rec.exports):
        topic = e.preamble.get("Topic", "")
        extra = {"bag_files": bag_files} if k == 0 else {}
        encoded.append(replace(encode_export(e), record={**base, "topic": topic, **extra}))
    gnss_topic = str(getattr(rec.fixes.report, "ros", {}).get("topic", ""))
    rtk = replace(encode_fixes(rec.fixes), record={**base, "topic": gnss_topic})
    _tick(progress, 2, 3, f"writing {Path(out).name}")
    write_encoded_raw_mcap(Path(out), recording or Path(out).stem, encoded, rtk)
    _tick(progress, 3, 3, "done")
    return IngestResult(out=Path(out), exports=rec.exports, fixes=rec.fixes)


def export_bag(source: Path, out: Path, storage: str = "mcap") -> BagExport:
    """A synced or results MCAP -> a rosbag2 folder of standard ROS 2 types
    (``sensor_msgs/msg/Imu`` in REP-103, NavSatFix, PoseStamped, TFMessage; see
    :mod:`morpinet_data.export.bag`). ``storage``: ``mcap`` or ``sqlite3``. Needs the
    ``ros`` extra."""
    from morpinet_data.export.bag import export_bag as write_bag

    need_file(Path(source), "MCAP file")
    check_distinct([("the MCAP", source)], [], folders=[("--out", out)])
    return write_bag(Path(source), Path(out), storage)


@dataclass(frozen=True)
class SyncOutcome:
    """A written synced MCAP, its typed report, and the optional report/plot files."""

    out: Path
    report: SyncReport
    report_path: Path | None = None
    plot_path: Path | None = None


def sync(
    raw: Path,
    out: Path,
    report: Path | None = None,
    plot: Path | None = None,
    config: SyncConfig | None = None,
    progress: ProgressFn | None = None,
) -> SyncOutcome:
    """Raw MCAP -> synced MCAP (UTC, body frame, NED) from the signals alone.

    ``report``: also write the :class:`~morpinet_data.records.SyncReport` JSON;
    ``plot``: also write the evidence PNG.
    """
    from morpinet_data.core.atomic import check_output_paths
    from morpinet_data.mcap.raw import read_raw
    from morpinet_data.sync.align import synchronize, write_sync_result

    need_file(Path(raw), "raw MCAP")
    _need_out(Path(out), ".mcap")
    if report is not None and Path(report).suffix != ".json":
        raise MorpinetError("--report must end in .json", path=report)
    if plot is not None and Path(plot).suffix != ".png":
        raise MorpinetError("--plot must end in .png", path=plot)
    check_output_paths(Path(out), report, plot)  # every output writable before any is written
    check_distinct(
        [("the raw MCAP", raw)], [("--out", out), ("--report", report), ("--plot", plot)]
    )
    _tick(progress, 0, 4, "reading")
    rec = read_raw(Path(raw))
    _tick(progress, 1, 4, "aligning clocks")
    result = synchronize(rec, config)
    typed = SyncReport.from_dict(result.report, "sync report")
    _tick(progress, 2, 4, f"writing {Path(out).name}")
    write_sync_result(Path(out), rec, result)
    _tick(progress, 3, 4, "report")
    if report is not None:
        typed.write(Path(report))
    if plot is not None:
        from morpinet_data.sync.plots import plot_sync

        plot_sync(result, Path(plot))
    _tick(progress, 4, 4, "done")
    return SyncOutcome(Path(out), typed, report, plot)


@dataclass(frozen=True)
class ImportResult:
    """The synced MCAPs of an import: every target, and which were (re)written."""

    targets: list[Path]
    imported: list[str]
    skipped: list[str] = field(default_factory=list)


def ingest_sync(
    manifest: Path,
    out_dir: str | Path,
    jobs: int = 1,
    engine: str = "local",
    progress: ProgressFn | None = None,
    force: bool = False,
) -> list[dict[str, Any]]:
    """Ingest and sync every raw recording of a manifest (:mod:`morpinet_data.scale.manifest`),
    one task per recording on ``engine``; ``out_dir`` a folder or a pyarrow.fs URI
    (``raw/``, ``synced/``, ``sync/``, ``done/`` under it). Returns one summary per
    recording. A recording already made from the same inputs (by content) and version
    is skipped (``"skipped": True`` in its summary) unless ``force``."""
    from morpinet_data.scale.engine import Engine
    from morpinet_data.scale.manifest import ingest_sync_jobs, ingest_sync_manifest, load_manifest

    need_file(Path(manifest), "manifest")
    eng = _engine(engine, jobs) or Engine("local", jobs)
    recs = load_manifest(Path(manifest))
    planned = ingest_sync_jobs(recs, out_dir)
    check_distinct(
        [("the manifest", manifest)]
        + [(f"{j.args.name}'s {k}", u) for j in planned for k, u in j.inputs.items()],
        [(f"{j.args.name}'s {k}", u) for j in planned for k, u in j.outputs.items()],
    )
    count = [0]

    def one_done(r: dict[str, Any]) -> None:
        count[0] += 1
        _tick(progress, count[0], len(recs), f"ingest-sync {r['name']}")

    _tick(progress, 0, len(recs), "ingest-sync")
    return ingest_sync_manifest(recs, out_dir, eng, one_done, force=force)


@keep_freed_memory()
def import_published(
    root: Path,
    recordings: Sequence[str],
    out: Path | None = None,
    out_dir: Path | None = None,
    jobs: int = 1,
    force: bool = False,
    progress: ProgressFn | None = None,
    engine: str = "local",
) -> ImportResult:
    """Published trajectories (all their IMUs) -> synced MCAPs.

    Exactly one of ``out`` (one recording) or ``out_dir`` (``<slug>.mcap`` each; those
    newer than their arrays are skipped unless ``force``). ``jobs`` worker threads
    (``engine="ray"``: one Ray task per trajectory, see :mod:`morpinet_data.scale.engine`).
    """
    from morpinet_data.dataset.handoff import import_published_job
    from morpinet_data.ingest.published import load_published, synced_is_current

    eng = _engine(engine, jobs)
    root = Path(root)
    if not root.is_dir():
        raise MorpinetError("dataset folder not found", path=root)
    if (out is None) == (out_dir is None):
        raise MorpinetError("give exactly one of --out (one recording) or --out-dir")
    if out is not None:
        if len(recordings) != 1:
            raise MorpinetError("--out takes one --recording; use --out-dir for several")
        _need_out(Path(out), ".mcap")
        targets = [(recordings[0], Path(out))]
    else:
        assert out_dir is not None
        targets = [(r, Path(out_dir) / f"{slug(r)}.mcap") for r in recordings]
    todo: list[tuple[str, str, str]] = []
    size: dict[str, int] = {}
    skipped = []
    arrays: list[tuple[str, Path]] = []
    for name, target in targets:
        traj = load_published(root, name, check_values=False)  # shapes, before any work
        size[name] = sum(p.stat().st_size for p in traj.files)
        arrays.extend((f"the published array of {name}", p) for p in traj.files)
        if out_dir is not None and not force and synced_is_current(traj.files, target):
            skipped.append(name)
            continue
        todo.append((str(root), name, str(target)))
    outputs = [("--out" if out is not None else f"--out-dir's {n}.mcap", t) for n, t in targets]
    check_distinct(arrays, outputs)
    done: list[str] = []
    _tick(progress, 0, len(todo), "import")
    if eng is not None:

        def one_done(name: str) -> None:
            done.append(name)
            _tick(progress, len(done), len(todo), f"imported {name}")

        eng.map(import_published_job, sorted(todo, key=lambda t: -size[t[1]]), one_done)
    elif jobs > 1 and len(todo) > 1:
        from concurrent.futures import ThreadPoolExecutor

        # Threads, not processes: the import's work (polars encoding, Arrow gathers,
        # zstd, CRCs, hashing) runs without the GIL, and a spawned worker would spend
        # more CPU importing the package than it saves. Each worker compresses its own
        # chunks: the workers already fill the cores.
        from functools import partial

        todo.sort(key=lambda t: -size[t[1]])  # largest first: workers finish together
        one = partial(import_published_job, compress_threads=1)
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            for name in pool.map(one, todo):
                done.append(name)
                _tick(progress, len(done), len(todo), f"imported {name}")
    else:
        for job in todo:
            import_published_job(job)
            done.append(job[1])
            _tick(progress, len(done), len(todo), f"imported {job[1]}")
    return ImportResult(targets=[t for _, t in targets], imported=done, skipped=skipped)


# ---------------------------------------------------------------------------
# datasets


@dataclass(frozen=True)
class WindowsResult:
    """A written dataset folder and its typed card."""

    out: Path
    card: DatasetCard

    @property
    def card_path(self) -> Path:
        """``dataset.json``."""
        return self.out / "dataset.json"


def windows(
    pipeline: Path | Pipeline,
    data: Path | None = None,
    build: Path = Path("build"),
    out: Path | None = None,
    jobs: int = 1,
    progress: ProgressFn | None = None,
    engine: str = "local",
    import_published: bool = False,
) -> WindowsResult:
    """Window every recording of a pipeline: ``windows/<rec>.parquet``, ``dataset.json``,
    ``README.md`` in ``out`` (default ``BUILD/datasets/<pipeline>``).

    ``import_published``: import the published recordings whose synced MCAP is missing
    or older than its arrays first, in the same workers (see :func:`build_dataset`).
    """
    from morpinet_data.dataset.windows import build_dataset

    eng = _engine(engine, jobs)
    pipe = _pipeline(pipeline, data)
    target = Path(out) if out is not None else BuildLayout(Path(build)).dataset_dir(pipe.name)
    from morpinet_data.dataset.windows import synced_mcap_path

    check_distinct(
        [("the pipeline", pipe.path)]
        + [
            (f"the synced MCAP of {r.name!r}", synced_mcap_path(r, Path(build)))
            for r in pipe.available()
        ]
        + ([("the dataset root", pipe.data_root)] if import_published else []),
        [],
        folders=[("--out" if out is not None else "the dataset folder", target)],
    )
    total = len(pipe.available())
    count = [0]

    def step(name: str) -> None:
        count[0] += 1
        _tick(progress, count[0], total, f"windows {name}")

    _tick(progress, 0, total, f"windows {pipe.name}")
    card = build_dataset(
        pipe,
        Path(build),
        target,
        jobs=jobs,
        progress=step,
        engine=eng,
        import_published=import_published,
    )
    return WindowsResult(target, card)


def plan(
    pipeline: Path | Pipeline,
    data: Path | None = None,
    stamps: Path | None = None,
    project: Path | None = None,
) -> str:
    """The make rules that build a pipeline's dataset; ``stamps``: also write its stamps."""
    from morpinet_data.dataset.plan import plan_text

    return plan_text(pipeline, data, stamps, (project or Path.cwd()).resolve())


# ---------------------------------------------------------------------------
# models


@dataclass(frozen=True)
class TrainOutcome:
    """A written model folder, its typed card and the training result."""

    out: Path
    card: ModelCard
    result: TrainResult
    config: TrainConfig


def train(
    pipeline: Path | Pipeline,
    dataset: Path | None = None,
    build: Path = Path("build"),
    out: Path | None = None,
    epochs: int | None = None,
    validation: str | None = None,
    seed: int | None = None,
    resume: bool = False,
    progress: ProgressFn | None = None,
    engine: str = "local",
    workers: int = 2,
) -> TrainOutcome:
    """Train D-Net on a pipeline's training split -> ``weights.pt``, ``model.json``,
    ``curve.csv``, ``curve.png`` in ``out`` (default ``BUILD/models/<pipeline>``).

    Every epoch checkpoints into ``out``; ``resume`` continues a killed run from there
    (the same final weights as an uninterrupted run). ``engine="ray"``: Ray Train, DDP
    over gloo on ``workers`` CPU workers (:mod:`morpinet_data.model.train_ray`; no resume).
    """
    _need_torch("train")
    if engine == "ray" and resume:
        raise MorpinetError("--resume is for local training; Ray training starts afresh")
    eng = _engine(engine, workers)
    from morpinet_data.model.train import TrainConfig, save_model, train_dnet

    if validation is not None and validation not in ("paper", "by-recording"):
        raise MorpinetError(f"--validation {validation!r}: expected paper or by-recording")
    pipe = _pipeline(pipeline, None, check_sources=False)
    try:
        cfg = TrainConfig.from_pipeline(
            pipe.training, epochs=epochs, validation=validation, seed=seed
        )
    except ValueError as exc:
        raise MorpinetError(f"training: {exc}", path=pipe.path) from None
    layout = BuildLayout(Path(build))
    ds = Path(dataset) if dataset is not None else layout.dataset_dir(pipe.name)
    target = Path(out) if out is not None else layout.model_dir(pipe.name)
    if not (ds / "dataset.json").exists():
        raise MorpinetError(f"no dataset.json (run make dataset PIPELINE={pipe.name})", path=ds)
    DatasetCard.read(ds / "dataset.json")  # a broken card fails before any output is written

    def tick(epoch: int, row: dict[str, float]) -> None:
        _tick(
            progress,
            epoch,
            cfg.epochs,
            f"L1 {row['train_l1_m']:.4f} m, val {row['val_l1_m']:.4f} m, lr {row['lr']:.2g}",
        )

    if eng is not None:
        from morpinet_data.model.train_ray import save_ray_model, train_dnet_ray

        result = train_dnet_ray(ds, cfg, workers)
        card = save_ray_model(result, cfg, ds, target, workers)
    else:
        result = train_dnet(ds, cfg, progress=tick, checkpoint_dir=target, resume=resume)
        card = save_model(result, cfg, ds, target)
    return TrainOutcome(target, card, result, cfg)


@dataclass(frozen=True)
class LoadedModel:
    """A D-Net in eval mode and where it came from (for ``metrics.json``)."""

    model: DNet
    info: JSONObject


def load_model(model_dir: Path | None = None, weights: Path | None = None) -> LoadedModel:
    """A model folder from ``train`` (``weights.pt`` + ``model.json``) or a bare state_dict."""
    from morpinet_data.core.digest import sha256_file

    if (model_dir is None) == (weights is None):
        raise MorpinetError(
            "give exactly one of --model DIR (weights.pt + model.json) or --weights FILE.pth"
        )
    path = Path(weights) if weights is not None else Path(str(model_dir)) / WEIGHTS
    need_file(path, "weights file")
    _need_torch("loading D-Net")
    from morpinet_data.model.dnet import load_state_dict_file

    info: JSONObject = {"source": str(path), "weights_sha256": sha256_file(path)}
    if model_dir is not None and (Path(model_dir) / MODEL_CARD).exists():
        card = ModelCard.read(Path(model_dir) / MODEL_CARD)
        pipeline = card.dataset.get("pipeline")
        val: JSON = dict(card.validation)
        info.update(
            model_json=str(Path(model_dir) / MODEL_CARD),
            dataset_json_sha256=card.dataset.get("dataset_json_sha256"),
            trained_on=pipeline.get("name") if isinstance(pipeline, dict) else None,
            validation=val,
            selected_epoch=card.selected_epoch,
            evaluation=dict(card.evaluation or {}),
        )
    return LoadedModel(load_state_dict_file(path), info)


@dataclass(frozen=True)
class EvaluateResult:
    """A written report folder: typed metrics, ``report.md`` and the trajectory PNGs."""

    out: Path
    metrics: Metrics
    report: Path
    plots: list[Path]


def evaluate(
    pipeline: Path | Pipeline,
    model_dir: Path | None = None,
    weights: Path | None = None,
    data: Path | None = None,
    build: Path = Path("build"),
    out: Path | None = None,
    heading: str | None = None,
    lookahead: int | None = None,
    progress: ProgressFn | None = None,
    protocol: str | None = None,
    gyro_bias: str | None = None,
) -> EvaluateResult:
    """MoRPINet, MoRPI-A/G and INS-2D/3D on a pipeline's test and ``ins`` recordings ->
    ``metrics.json``, ``report.md`` and one PNG per test recording in ``out`` (default
    ``BUILD/reports/<pipeline>``) and one results MCAP per test recording.

    ``protocol``: ``honest`` (default) or ``publisher`` (the publisher's evaluation,
    quirk for quirk, for comparison with its figures). ``gyro_bias``: ``none`` or
    ``training`` (each IMU's gyro z bias estimated on the train split, removed before
    the heading filter); default: the pipeline's, else the model card's
    ``evaluation.gyro_bias`` under the honest protocol, else ``none``.
    """
    from morpinet_data.core.atomic import staged_outputs
    from morpinet_data.core.digest import sha256_file
    from morpinet_data.core.modes import EvalProtocol, GyroBiasSource, HeadingFilter
    from morpinet_data.dataset.windows import synced_mcap_path
    from morpinet_data.evaluation.evaluate import EvalConfig
    from morpinet_data.evaluation.evaluate import evaluate as run_evaluation
    from morpinet_data.evaluation.report import plot_tracks, write_report
    from morpinet_data.evaluation.results_mcap import write_results_mcap

    if heading is not None and heading not in tuple(HeadingFilter):
        raise MorpinetError(f"--heading {heading!r}: expected fusion or madgwick")
    if protocol is not None and protocol not in tuple(EvalProtocol):
        raise MorpinetError(f"--protocol {protocol!r}: expected honest or publisher")
    if gyro_bias is not None and gyro_bias not in tuple(GyroBiasSource):
        raise MorpinetError(f"--gyro-bias {gyro_bias!r}: expected none or training")
    loaded = load_model(model_dir, weights)
    import torch

    torch.set_num_threads(1)  # small batches: one thread, steady on a busy machine
    pipe = _pipeline(pipeline, data)
    card_eval = loaded.info.get("evaluation")
    if (
        gyro_bias is None
        and "gyro_bias" not in pipe.evaluation
        and (protocol or pipe.evaluation.get("protocol", EvalProtocol.HONEST))
        == EvalProtocol.HONEST
        and isinstance(card_eval, dict)
        and pipe.by_split("train")  # the calibration is estimated on the train split
    ):
        card_bias = card_eval.get("gyro_bias")
        gyro_bias = card_bias if isinstance(card_bias, str) else None  # the card's calibration
    try:
        cfg = EvalConfig.from_pipeline(
            pipe.evaluation,
            heading=heading,
            lookahead_windows=lookahead,
            protocol=protocol,
            gyro_bias=gyro_bias,
        )
    except ValueError as exc:
        raise MorpinetError(f"evaluation: {exc}", path=pipe.path) from None
    layout = BuildLayout(Path(build))
    target = Path(out) if out is not None else layout.report_dir(pipe.name)
    evaluated = [*pipe.by_split("test"), *pipe.by_split("ins")]
    reads: list[tuple[str, str | Path | None]] = [
        ("the pipeline", pipe.path),
        ("the weights", str(loaded.info["source"])),
        ("the model card", None if model_dir is None else Path(model_dir) / MODEL_CARD),
        ("the dataset card", layout.dataset_card(pipe.name)),
    ]
    check_distinct(
        reads
        + [(f"the synced MCAP of {r.name!r}", synced_mcap_path(r, Path(build))) for r in evaluated],
        [(f"the report's {n}", target / n) for n in ("metrics.json", REPORT_MD)]
        + [(f"the plot of {r.name!r}", target / f"{slug(r.name)}.png") for r in evaluated]
        + [
            (f"the results MCAP of {r.name!r}", target / f"{r.slug}.mcap")
            for r in pipe.by_split("test")
        ],
    )
    total = len(pipe.by_split("test")) + len(pipe.by_split("ins"))
    count = [0]

    def step(name: str) -> None:
        count[0] += 1
        _tick(progress, count[0], total, f"evaluate {name}")

    doc, tracks = run_evaluation(
        pipe, Path(build), loaded.model, dict(loaded.info), cfg, progress=step
    )
    card = layout.dataset_card(pipe.name)
    if card.exists():
        doc["dataset"] = {"path": str(card), "sha256": sha256_file(card)}
    metrics = Metrics.from_dict(doc, "metrics")
    plots = [target / f"{slug(name)}.png" for name in tracks]
    # Every output of the report folder as one set: none is left when a later one fails.
    with staged_outputs(target, last=(REPORT_MD, "metrics.json")) as staging:
        for name, png in zip(tracks, plots, strict=True):
            plot_tracks(name, tracks[name], staging / png.name)
        for rec in pipe.by_split("test"):
            if rec.name in tracks:
                write_results_mcap(
                    staging / f"{rec.slug}.mcap",
                    rec.name,
                    tracks[rec.name],
                    synced_mcap_path(rec, Path(build)),
                    pipe.name,
                )
        metrics.write(staging / "metrics.json")
        write_report(metrics, staging / REPORT_MD, [p.name for p in plots])
    return EvaluateResult(target, metrics, target / REPORT_MD, plots)


def navigate(synced: Path, model_dir: Path, out: Path, backend: str = "auto") -> NavigateResult:
    """Stream a synced MCAP through MoRPINet as the robot would (causal heading, one D-Net
    window each 0.2 s) -> a pose-stream MCAP (``nav/stream.py``). ``backend``: ``auto``
    (ONNX Runtime when ``MODEL/dnet.onnx`` exists and onnxruntime is installed), ``onnx``
    or ``torch``."""
    from morpinet_data.evaluation.stream import dnet_predictor
    from morpinet_data.evaluation.stream import navigate as run_navigator

    need_file(Path(synced), "synced MCAP")
    _need_out(Path(out), ".mcap")
    if not Path(model_dir).is_dir():
        raise MorpinetError("model folder not found", path=model_dir)
    if backend not in ("auto", "onnx", "torch"):
        raise MorpinetError(f"backend {backend!r}: expected auto, onnx or torch")
    check_distinct(
        [("the synced MCAP", synced)]
        + [(f"the model's {n}", Path(model_dir) / n) for n in (WEIGHTS, MODEL_CARD, ONNX)],
        [("--out", out)],
    )
    predict, chosen = dnet_predictor(Path(model_dir), backend)
    if chosen == "torch":
        import torch

        torch.set_num_threads(1)  # one window at a time: threads only add overhead
    return run_navigator(Path(synced), Path(out), predict, chosen)


def export_onnx(
    model_dir: Path | None = None, weights: Path | None = None, out: Path | None = None
) -> Path:
    """D-Net -> ONNX (input ``imu`` (batch, 6, 24) float32 -> ``distance_m`` (batch, 1));
    default ``MODEL/dnet.onnx``. Needs the ``onnx`` extra."""
    target = Path(out) if out is not None else Path(model_dir or ".") / ONNX
    if target.suffix != ".onnx":
        raise MorpinetError("output must end in .onnx", path=target)
    loaded = load_model(model_dir, weights)
    check_distinct(
        [
            ("the weights", str(loaded.info["source"])),
            ("the model card", None if model_dir is None else Path(model_dir) / MODEL_CARD),
        ],
        [("--out", target)],
    )
    try:
        import onnx  # noqa: F401
    except ImportError:
        raise MorpinetError(
            "export-onnx needs onnx, which is not installed: pip install 'morpinet-data[onnx]'"
        ) from None
    from morpinet_data.model.onnx import export_dnet

    export_dnet(loaded.model, target)
    return target
