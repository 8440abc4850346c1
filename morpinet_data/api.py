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

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from morpinet_data.core.memory import keep_freed_memory
from morpinet_data.core.paths_guard import check_distinct, need_output
from morpinet_data.errors import MorpinetError, need_file
from morpinet_data.paths import MODEL_CARD, ONNX, REPORT_MD, WEIGHTS, BuildLayout, slug
from morpinet_data.records import DatasetCard, JSONObject, Metrics, ModelCard, SyncReport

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

ProgressFn = Callable[[int, int, str], None]
"""``progress(done, total, text)``: ``done`` of ``total`` steps (files, recordings, epochs)."""


def _tick(progress: ProgressFn | None, done: int, total: int, text: str) -> None:
    if progress is not None:
        progress(done, total, text)


def _ticker(progress: ProgressFn | None) -> ProgressFn:
    """``progress`` itself, or one that does nothing."""
    return progress if progress is not None else (lambda done, total, text: None)


def _counter(progress: ProgressFn | None, total: int, verb: str) -> Callable[[str], None]:
    """``step(name)``: one more of ``total`` done, reported as ``"VERB NAME"``."""
    count = [0]

    def step(name: str) -> None:
        count[0] += 1
        _tick(progress, count[0], total, f"{verb} {name}")

    return step


def _engine(kind: str, jobs: int) -> Engine | None:
    """``None`` for the default local path, else the engine (ray: checked installed first)."""
    from morpinet_data.scale.engine import engine_for

    return engine_for(kind, jobs)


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
    from morpinet_data.scale.raw_ingest import write_encoded_raw_mcap
    from morpinet_data.scale.raw_inputs import check_dot_inputs, read_encoded_inputs

    named = check_dot_inputs(imu, rtk, out, date)  # before any parsing
    total = len(named) + 2
    encoded, rtk_encoded = read_encoded_inputs(named, Path(rtk), date, _ticker(progress))
    _tick(progress, len(named) + 1, total, f"writing {Path(out).name}")
    write_encoded_raw_mcap(Path(out), recording or Path(out).stem, encoded, rtk_encoded)
    _tick(progress, total, total, "done")
    return IngestResult(out=Path(out), exports=[e.export for e in encoded], fixes=rtk_encoded.fixes)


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
    from morpinet_data.ingest.ros2 import read_bag, require_rosbags
    from morpinet_data.scale.raw_ingest import write_encoded_raw_mcap
    from morpinet_data.scale.raw_inputs import check_date, encode_bag

    require_rosbags("ingest --bag")
    if not Path(bag).exists():
        raise MorpinetError("bag not found", path=bag)
    need_output(Path(out), ".mcap")
    whole = [("the bag folder", bag)] if Path(bag).is_dir() else []
    check_distinct([] if whole else [("the bag", bag)], [("--out", out)], trees=whole)
    check_date(date, bag)
    _tick(progress, 0, 3, f"reading {Path(bag).name}")
    floor = {} if min_imu_hz is None else {"min_imu_hz": float(min_imu_hz)}
    rec = read_bag(Path(bag), imu=imu, gnss=gnss, mounts=mounts, date=date, **floor)
    _tick(progress, 1, 3, "encoding")
    encoded, rtk = encode_bag(Path(bag), rec)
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
    from morpinet_data.sync.outputs import sync_recording

    need_file(Path(raw), "raw MCAP")
    need_output(Path(out), ".mcap")
    if report is not None and Path(report).suffix != ".json":
        raise MorpinetError("--report must end in .json", path=report)
    if plot is not None and Path(plot).suffix != ".png":
        raise MorpinetError("--plot must end in .png", path=plot)
    check_output_paths(Path(out), report, plot)  # every output writable before any is written
    check_distinct(
        [("the raw MCAP", raw)], [("--out", out), ("--report", report), ("--plot", plot)]
    )
    typed = sync_recording(Path(raw), Path(out), report, plot, config, _ticker(progress))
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
    step = _counter(progress, len(recs), "ingest-sync")
    _tick(progress, 0, len(recs), "ingest-sync")
    return ingest_sync_manifest(recs, out_dir, eng, lambda r: step(r["name"]), force=force)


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
    from morpinet_data.scale.imports import plan_imports, run_imports

    eng = _engine(engine, jobs)
    root = Path(root)
    if not root.is_dir():
        raise MorpinetError("dataset folder not found", path=root)
    if (out is None) == (out_dir is None):
        raise MorpinetError("give exactly one of --out (one recording) or --out-dir")
    if out is not None:
        if len(recordings) != 1:
            raise MorpinetError("--out takes one --recording; use --out-dir for several")
        need_output(Path(out), ".mcap")
        targets = [(recordings[0], Path(out))]
    else:
        assert out_dir is not None
        targets = [(r, Path(out_dir) / f"{slug(r)}.mcap") for r in recordings]
    planned = plan_imports(root, targets, skip_current=out_dir is not None and not force)
    outputs = [("--out" if out is not None else f"--out-dir's {n}.mcap", t) for n, t in targets]
    check_distinct(planned.arrays, outputs)
    _tick(progress, 0, len(planned.todo), "import")
    done = run_imports(planned, jobs, eng, _ticker(progress))
    return ImportResult(targets=[t for _, t in targets], imported=done, skipped=planned.skipped)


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
    from morpinet_data.dataset.build_paths import check_build_paths

    check_build_paths(pipe, Path(build), target, out is not None, import_published)
    total = len(pipe.available())
    _tick(progress, 0, total, f"windows {pipe.name}")
    card = build_dataset(
        pipe,
        Path(build),
        target,
        jobs=jobs,
        progress=_counter(progress, total, "windows"),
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
    from morpinet_data.model.runs import fit, need_torch, train_config

    need_torch("train")
    if engine == "ray" and resume:
        raise MorpinetError("--resume is for local training; Ray training starts afresh")
    eng = _engine(engine, workers)
    pipe = _pipeline(pipeline, None, check_sources=False)
    cfg = train_config(pipe, epochs, validation, seed)
    layout = BuildLayout(Path(build))
    ds = Path(dataset) if dataset is not None else layout.dataset_dir(pipe.name)
    target = Path(out) if out is not None else layout.model_dir(pipe.name)
    if not (ds / "dataset.json").exists():
        raise MorpinetError(f"no dataset.json (run make dataset PIPELINE={pipe.name})", path=ds)
    DatasetCard.read(ds / "dataset.json")  # a broken card fails before any output is written
    ray_workers = workers if eng is not None else None
    result, card = fit(ds, cfg, target, ray_workers, resume, _ticker(progress))
    return TrainOutcome(target, card, result, cfg)


@dataclass(frozen=True)
class LoadedModel:
    """A D-Net in eval mode and where it came from (for ``metrics.json``)."""

    model: DNet
    info: JSONObject


def load_model(model_dir: Path | None = None, weights: Path | None = None) -> LoadedModel:
    """A model folder from ``train`` (``weights.pt`` + ``model.json``) or a bare state_dict."""
    from morpinet_data.core.digest import sha256_file
    from morpinet_data.model.runs import card_info, need_torch

    if (model_dir is None) == (weights is None):
        raise MorpinetError(
            "give exactly one of --model DIR (weights.pt + model.json) or --weights FILE.pth"
        )
    path = Path(weights) if weights is not None else Path(str(model_dir)) / WEIGHTS
    need_file(path, "weights file")
    need_torch("loading D-Net")
    from morpinet_data.model.dnet import load_state_dict_file

    info: JSONObject = {"source": str(path), "weights_sha256": sha256_file(path)}
    if model_dir is not None:
        info.update(card_info(Path(model_dir)))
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
    from morpinet_data.core.digest import sha256_file
    from morpinet_data.evaluation.evaluate import evaluate as run_evaluation
    from morpinet_data.evaluation.options import check_modes, eval_config
    from morpinet_data.evaluation.report_folder import check_report_paths, write_report_folder

    check_modes(heading, protocol, gyro_bias)
    loaded = load_model(model_dir, weights)
    import torch

    torch.set_num_threads(1)  # small batches: one thread, steady on a busy machine
    pipe = _pipeline(pipeline, data)
    card_eval = loaded.info.get("evaluation")
    cfg = eval_config(pipe, heading, lookahead, protocol, gyro_bias, card_eval)
    layout = BuildLayout(Path(build))
    target = Path(out) if out is not None else layout.report_dir(pipe.name)
    card_path = None if model_dir is None else Path(model_dir) / MODEL_CARD
    check_report_paths(pipe, Path(build), target, str(loaded.info["source"]), card_path)
    total = len(pipe.by_split("test")) + len(pipe.by_split("ins"))
    step = _counter(progress, total, "evaluate")
    doc, tracks = run_evaluation(
        pipe, Path(build), loaded.model, dict(loaded.info), cfg, progress=step
    )
    card = layout.dataset_card(pipe.name)
    if card.exists():
        doc["dataset"] = {"path": str(card), "sha256": sha256_file(card)}
    metrics = Metrics.from_dict(doc, "metrics")
    plots = write_report_folder(target, pipe, Path(build), metrics, tracks)
    return EvaluateResult(target, metrics, target / REPORT_MD, plots)


def navigate(synced: Path, model_dir: Path, out: Path, backend: str = "auto") -> NavigateResult:
    """Stream a synced MCAP through MoRPINet as the robot would (causal heading, one D-Net
    window each 0.2 s) -> a pose-stream MCAP (``nav/stream.py``). ``backend``: ``auto``
    (ONNX Runtime when ``MODEL/dnet.onnx`` exists and onnxruntime is installed), ``onnx``
    or ``torch``."""
    from morpinet_data.evaluation.stream import dnet_predictor
    from morpinet_data.evaluation.stream import navigate as run_navigator

    need_file(Path(synced), "synced MCAP")
    need_output(Path(out), ".mcap")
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
