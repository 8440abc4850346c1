"""``morpinet-data``: the command line.

Argument parsing, progress and printing live here, no logic: every verb calls one
function of :mod:`morpinet_data.api`. Exit codes: 0 ok; 1 a domain error (bad input),
printed as one line ``error: ...`` with no traceback and no output file left behind;
2 a usage error (typer/click). ``-v``/``-q`` may stand anywhere on the line.
"""

from __future__ import annotations

import gc
import json
import logging
import os
import re
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from morpinet_data import __version__
from morpinet_data.cli.boundary import BoundaryGroup, guard
from morpinet_data.errors import need_file

# Before torch loads: OpenMP threads that wait sleep instead of spinning, so a
# multi-threaded torch run does not steal the core its peer needs on a busy machine.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# Before numpy loads: its OpenBLAS runs on one thread. Every numpy product here is a
# dot of vectors or a small matrix; with more, OpenBLAS's idle threads spin after each
# call (3% of the dataset build's CPU on 2 cores, beside its worker threads). The sums
# are the same bits either way (the paper dataset.json is identical with 1, 2, 4, 8).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

PipelineArg = Annotated[
    Path, typer.Argument(help="A pipeline definition, e.g. pipelines/paper.yaml.")
]
DataOpt = Annotated[
    Path | None,
    typer.Option(
        "--data", help="The public dataset root that published sources and $DATA/ paths use."
    ),
]
BuildOpt = Annotated[
    Path, typer.Option("--build", help="The build folder (mcap/, datasets/, models/).")
]
_GLOBAL_FLAGS = ("-v", "--verbose", "-q", "--quiet")


class _AnywhereFlags(BoundaryGroup):
    """Moves ``-v``/``-q`` (anywhere before ``--``) in front of the verb, where the root reads them."""

    def parse_args(self, ctx: typer.Context, args: list[str]) -> list[str]:  # type: ignore[override]
        cut = args.index("--") if "--" in args else len(args)
        head, tail = args[:cut], args[cut:]
        flags = [a for a in head if a in _GLOBAL_FLAGS]
        rest = [a for a in head if a not in _GLOBAL_FLAGS]
        return super().parse_args(ctx, [*flags, *rest, *tail])


def _jobs(help_text: str) -> Any:
    """The ``--jobs/-j`` option (at least 1) with its verb's own help."""
    return typer.Option("--jobs", "-j", min=1, help=help_text)


EngineOpt = Annotated[
    str,
    typer.Option(
        "--engine",
        envvar="MORPINET_ENGINE",
        help="local (--jobs workers on this machine) or ray (one Ray task per recording; "
        "RAY_ADDRESS names a cluster, else a local Ray of --jobs CPUs). Needs the scale extra.",
    ),
]

app = typer.Typer(
    name="morpinet-data",
    cls=_AnywhereFlags,
    help=(
        "Field recordings of a snake-driving robot (Movella DOT IMUs + RTK GNSS) to "
        "Foxglove-viewable MCAP, Parquet training sets and MoRPINet navigation results."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain click help: flags without a type column
)
# soft_wrap: a line is never broken at the console's width (80 columns when piped): a
# path on stdout is read by scripts, and a warning or error stays one line.
err = Console(stderr=True, soft_wrap=True)  # progress and summaries (silenced by -q)
_errors = Console(stderr=True, soft_wrap=True)  # errors and warnings (always)
out = Console(soft_wrap=True)


def _fail(message: str) -> None:
    _errors.print(f"error: {message}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(1)


@contextmanager
def _domain_errors() -> Iterator[None]:
    with guard():
        yield


def _note(text: str) -> None:
    err.print(text, markup=False, highlight=False)


def _warn(text: str) -> None:
    _errors.print(f"warning: {text}", markup=False, highlight=False)


def _hms(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class _Reporter:
    """Progress on stderr: a bar with ETA on a terminal; otherwise one line every
    ``every`` steps (and at the last) with elapsed time and ETA, for long work
    (``lines``: training) or with -v (per file); nothing with -q."""

    def __init__(self, label: str, every: int = 1, lines: bool = False) -> None:
        self.label, self.every = label, max(1, every)
        self.lines = lines or logging.getLogger().isEnabledFor(logging.INFO)
        self.t0 = time.perf_counter()
        self.first: int | None = None
        self.bar: Progress | None = None
        self.task = TaskID(0)

    def __enter__(self) -> _Reporter:
        if err.is_terminal and not err.quiet:
            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=err,
                transient=True,
            )
            self.bar.__enter__()
            self.task = self.bar.add_task(self.label, total=None)
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.bar is not None:
            self.bar.__exit__(et, ev, tb)

    def __call__(self, done: int, total: int, text: str) -> None:
        if self.bar is not None:
            self.bar.update(
                self.task, completed=done, total=total, description=f"{self.label}: {text}"
            )
            return
        if err.quiet or not self.lines:
            return
        if self.first is None:
            self.first, self.t0 = done, time.perf_counter()
        if done == self.first or (done % self.every and done != total):
            return
        elapsed = time.perf_counter() - self.t0
        rate = elapsed / (done - self.first)
        pct = f" ({100 * done / total:.0f}%)" if total else ""
        _note(
            f"{self.label}: {done}/{total}{pct}, elapsed {_hms(elapsed)}, "
            f"ETA {_hms(rate * (total - done))}: {text}"
        )


def _version(value: bool) -> None:
    if value:
        out.print(f"morpinet-data {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
    verbose: Annotated[
        bool,
        typer.Option(
            "--verbose", "-v", help="Log warnings and details to stderr (anywhere on the line)."
        ),
    ] = False,
    quiet: Annotated[
        bool,
        typer.Option(
            "--quiet", "-q", help="No progress and no summaries; errors and warnings only."
        ),
    ] = False,
    debug: Annotated[
        bool,
        typer.Option(
            "--debug", help="On an error, also print the traceback (or MORPINET_DEBUG=1)."
        ),
    ] = False,
) -> None:
    if verbose and quiet:  # a usage error (exit 2), as every other bad combination of flags
        raise typer.BadParameter("give at most one of them", param_hint="-v/--verbose, -q/--quiet")
    err.quiet = quiet
    logging.basicConfig(
        level=logging.INFO if verbose else logging.ERROR,
        format="%(levelname)s %(name)s: %(message)s",
    )


def _parse_imu(spec: str) -> tuple[str | None, Path]:
    m = re.fullmatch(r"([A-Za-z0-9]+)=(.+)", spec)
    if m and not Path(spec).exists():
        return m.group(1), Path(m.group(2))
    return None, Path(spec)


def _parse_pairs(specs: list[str] | None, option: str) -> dict[str, str]:
    """``ID=VALUE`` options as a dict (a usage error for any other form)."""
    out: dict[str, str] = {}
    for spec in specs or []:
        m = re.fullmatch(r"([A-Za-z0-9]+)=(.+)", spec)
        if not m:
            raise typer.BadParameter(f"{spec!r}: expected ID=VALUE", param_hint=option)
        out[m.group(1)] = m.group(2)
    return out


@app.command()
def ingest(
    out_path: Annotated[Path, typer.Option("--out", help="The raw MCAP to write (.mcap).")],
    imu: Annotated[
        list[str] | None,
        typer.Option(
            "--imu",
            help="A Movella DOT CSV export (.csv or .csv.gz), as [ID=]PATH. The IMU id is ID, "
            "else the file stem's trailing _<n> (raw_imu_g_4.csv -> 4). Repeat for each sensor. "
            "With --bag: ID=TOPIC, a sensor_msgs/msg/Imu topic (default: every Imu topic).",
        ),
    ] = None,
    rtk: Annotated[
        Path | None,
        typer.Option(
            "--rtk",
            help="The RTK receiver's log: NMEA 0183 (GGA + RMC/ZDA), RTKLIB .pos or Javad GREIS "
            "(.jps); gzip is read too.",
        ),
    ] = None,
    bag: Annotated[
        Path | None,
        typer.Option(
            "--bag",
            help="A ROS 2 recording instead of --imu files and --rtk: a rosbag2 folder "
            "(metadata.yaml + .mcap or .db3) or a bare .mcap/.db3. Needs the ros extra.",
        ),
    ] = None,
    gnss: Annotated[
        str | None,
        typer.Option(
            "--gnss",
            help="With --bag: the sensor_msgs/msg/NavSatFix or nmea_msgs/msg/Sentence topic "
            "(default: the one there is).",
        ),
    ] = None,
    mount: Annotated[
        list[str] | None,
        typer.Option(
            "--mount",
            help="With --bag: ID=MOUNT, how an IMU is mounted: flu (REP-103, the default), frd, "
            "upside-down, rpy:R,P,Y (degrees) or xyzw:X,Y,Z,W (the IMU frame in base_link).",
        ),
    ] = None,
    min_imu_rate: Annotated[
        float | None,
        typer.Option(
            "--min-imu-rate",
            help="With --bag: the IMU rate floor in Hz (default 60, what D-Net's 24-sample "
            "window needs); lower it only for a raw MCAP to sync or inspect.",
        ),
    ] = None,
    recording: Annotated[
        str | None,
        typer.Option(
            "--recording",
            help="Recording name stored in metadata; default: the output file's stem.",
        ),
    ] = None,
    date: Annotated[
        str | None,
        typer.Option(
            "--date", help="UTC date YYYY-MM-DD for NMEA logs with GGA but no RMC/ZDA sentence."
        ),
    ] = None,
) -> None:
    """Read raw DOT exports and an RTK log, or a ROS 2 bag, into one raw MCAP (device
    clocks, sensor frame)."""
    from morpinet_data import api

    if bag is None:
        if not imu or rtk is None:
            raise typer.BadParameter("give --imu files and --rtk, or --bag", param_hint="--imu")
        for name, given in (("--gnss", gnss), ("--mount", mount), ("--min-imu-rate", min_imu_rate)):
            if given:
                raise typer.BadParameter(f"{name} is for --bag", param_hint=name)
    elif rtk is not None:
        raise typer.BadParameter(
            "--rtk is for DOT exports; a bag's GNSS is --gnss TOPIC", param_hint="--rtk"
        )
    else:
        for spec in imu or []:
            value = spec.split("=", 1)[-1]
            if value.lower().endswith((".csv", ".csv.gz")) or Path(value).is_file():
                raise typer.BadParameter(
                    f"{spec!r}: with --bag, --imu names a topic (ID=TOPIC, e.g. "
                    "4=/imu/4/data); DOT exports are ingested without --bag",
                    param_hint="--imu",
                )
    with _domain_errors(), _Reporter("ingest") as progress:
        if bag is not None:
            res = api.ingest_bag(
                bag,
                out_path,
                imu=_parse_pairs(imu, "--imu") or None,
                gnss=gnss,
                mounts=_parse_pairs(mount, "--mount") or None,
                recording=recording,
                date=date,
                progress=progress,
                min_imu_hz=min_imu_rate,
            )
        else:
            assert rtk is not None  # checked above
            res = api.ingest(
                [_parse_imu(s) for s in imu or []],
                rtk,
                out_path,
                recording,
                date,
                progress=progress,
            )
    for e in res.exports:
        r = e.report
        extra = f", {len(r.gaps)} gap(s)" if r.gaps else ""
        ros = getattr(r, "ros", None)
        if isinstance(ros, dict):
            lag = ros["log_minus_header_ns"]
            _note(
                f"imu {e.imu_id}: {ros['topic']} {r.rows_read} messages at {ros['rate_hz']:.3f} Hz "
                f"-> {r.rows_kept} samples ({ros['resampling']['method'].split(':')[0]}){extra}; "
                f"sample time {ros['sample_time']}, log - header {lag['min'] / 1e6:.3f} / "
                f"{lag['median'] / 1e6:.3f} / {lag['max'] / 1e6:.3f} ms (min / median / max)"
            )
        else:
            _note(
                f"imu {e.imu_id}: {r.rows_kept} samples kept of {r.rows_read} rows "
                f"({r.dropped_startup_zero} start-up, {r.dropped_truncated_final} truncated{extra})"
            )
        for w in r.warnings:
            _warn(f"{e.path}: {w}")
    ros = getattr(res.fixes.report, "ros", None)
    if isinstance(ros, dict) and "status_counts" in ros:
        _note(
            f"gnss: {ros['topic']} {ros['messages']} fixes at {ros['rate_hz']:.3f} Hz -> "
            f"{res.fixes.report.epochs} epochs ({ros['interpolated_epochs']} interpolated), "
            f"{ros['dropped_no_fix']} without a fix dropped"
        )
    else:
        _note(f"rtk: {res.fixes.report.epochs} epochs ({res.fixes.time_source})")
    for w in res.fixes.report.warnings:
        _warn(f"{res.fixes.path}: {w}")
    out.print(str(res.out), markup=False, highlight=False)


@app.command("export-bag")
def export_bag(
    source: Annotated[
        Path, typer.Argument(help="A synced MCAP (sync, import-published) or a results MCAP.")
    ],
    out_dir: Annotated[Path, typer.Option("--out", help="The rosbag2 folder to write.")],
    storage: Annotated[
        str, typer.Option("--storage", help="mcap (default) or sqlite3 (.db3).")
    ] = "mcap",
) -> None:
    """Write a synced or results MCAP as a ROS 2 bag of standard message types."""
    from morpinet_data import api
    from morpinet_data.export.bag import STORAGES

    if storage not in STORAGES:
        raise typer.BadParameter(
            f"{storage!r}: expected {' or '.join(STORAGES)}", param_hint="--storage"
        )
    with _domain_errors():
        res = api.export_bag(source, out_dir, storage)
    for topic, n in res.counts.items():
        _note(f"{topic}: {n} {res.types[topic]}")
    out.print(str(res.out), markup=False, highlight=False)


@app.command("import-published")
def import_published(
    root: Annotated[
        Path,
        typer.Option("--root", help="The public MoRPINet dataset (folder with dataset/syncdata)."),
    ],
    recording: Annotated[
        list[str],
        typer.Option(
            "--recording",
            help="Trajectory letter (e.g. g) or a gain crop (morpi_train/j). "
            "Repeat for several (then use --out-dir).",
        ),
    ],
    out_path: Annotated[
        Path | None,
        typer.Option("--out", help="The synced MCAP to write (.mcap), for one recording."),
    ] = None,
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out-dir",
            help="Write <recording>.mcap here for each recording (morpi_train/j -> "
            "morpi_train_j.mcap), skipping those newer than their arrays.",
        ),
    ] = None,
    jobs: Annotated[
        int, _jobs("Worker threads with --out-dir (the import runs without the GIL).")
    ] = 1,
    engine: EngineOpt = "local",
) -> None:
    """Import published trajectories (all their IMUs) straight into the synced contract."""
    from morpinet_data import api

    with _domain_errors(), _Reporter("import") as progress:
        res = api.import_published(
            root,
            recording,
            out=out_path,
            out_dir=out_dir,
            jobs=jobs,
            progress=progress,
            engine=engine,
        )
    skipped = len(res.skipped)
    _note(
        f"imported {len(res.imported)} trajectory(ies)"
        + (f", {skipped} up to date" if skipped else "")
    )
    for t in res.targets:
        out.print(str(t), markup=False, highlight=False)


@app.command()
def windows(
    pipeline: PipelineArg,
    data: DataOpt = None,
    build: BuildOpt = Path("build"),
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Dataset folder to write (default: BUILD/datasets/<pipeline name>)."
        ),
    ] = None,
    jobs: Annotated[
        int,
        _jobs("Worker threads, a recording each (decoding, zstd and Parquet run without the GIL)."),
    ] = 1,
    engine: EngineOpt = "local",
    import_published: Annotated[
        bool,
        typer.Option(
            "--import-published",
            help="First import each published recording whose synced MCAP is missing or "
            "older than its arrays (as import-published --out-dir does, MCAP and hand-off "
            "included), in the same worker, and window it from what was just written: one "
            "process for both stages (make dataset uses it).",
        ),
    ] = False,
) -> None:
    """Window every recording of a pipeline into Parquet (windows/<rec>.parquet), dataset.json
    and README.md (a dataset card that Hugging Face datasets reads)."""
    from morpinet_data import api

    with _domain_errors(), _Reporter("windows") as progress:
        res = api.windows(
            pipeline,
            data,
            build,
            out_dir,
            jobs,
            progress=progress,
            engine=engine,
            import_published=import_published,
        )
    for split, sp in res.card.splits.items():
        _note(
            f"{split}: {sp.windows_after} of {sp.windows_before} windows kept "
            f"({', '.join(sp.recordings)})"
        )
    for m in res.card.missing:
        _note(f"missing: {m['name']} ({m['reason']})")
    out.print(str(res.card_path), markup=False, highlight=False)


@app.command()
def plan(
    pipeline: PipelineArg,
    data: DataOpt = None,
    stamps: Annotated[
        Path | None,
        typer.Option(
            "--stamps",
            help="Also write <name>.dataset.sha256 and <name>.training.sha256 here "
            "(rewritten only when they change: the Makefile's prerequisites).",
        ),
    ] = None,
) -> None:
    """Print the Makefile rules that build a pipeline's dataset (the Makefile includes them)."""
    from morpinet_data import api

    with _domain_errors():
        text = api.plan(pipeline, data, stamps)
    sys.stdout.write(text)


@app.command()
def sync(
    raw: Annotated[Path, typer.Argument(help="A raw MCAP written by `ingest`.")],
    out_path: Annotated[Path, typer.Option("--out", help="The synced MCAP to write (.mcap).")],
    report: Annotated[
        Path | None,
        typer.Option(
            "--report",
            help="Also write the sync report (clock models, spans, grid policy) as JSON here.",
        ),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Also write a PNG: yaw rate vs RTK course rate after alignment, the "
            "correlation curves and the spans.",
        ),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force", help="Write the output even when the sync confidence is below the threshold."
        ),
    ] = False,
    per_sensor: Annotated[
        bool,
        typer.Option(
            "--per-sensor", help="Align each IMU on its own, even when they share SampleTimeFine."
        ),
    ] = False,
    min_confidence: Annotated[
        float,
        typer.Option(
            "--min-confidence",
            min=0.0,
            max=1.0,
            help="Least correlation of course rate and the fitted yaw-rate model to accept.",
        ),
    ] = 0.6,
) -> None:
    """Synchronize raw DOT IMUs and RTK from their signals into the synced contract (UTC, body, NED)."""
    from morpinet_data import api
    from morpinet_data.sync.align import SyncConfig

    cfg = SyncConfig(force=force, per_sensor=per_sensor, min_confidence=min_confidence)
    with _domain_errors(), _Reporter("sync") as progress:
        res = api.sync(raw, out_path, report, plot, cfg, progress=progress)
    for w in res.report.warnings:
        _warn(w)
    for imu_id, c in res.report.clocks.items():
        _note(
            f"imu {imu_id}: offset {c.offset_ns / 1e9:.6f} s, lead l {c.lever_m:.3f} m, correlation "
            f"{c.correlation:.3f}, confidence {c.confidence:.2f} ({c.method})"
        )
    out.print(str(res.out), markup=False, highlight=False)


@app.command()
def train(
    pipeline: PipelineArg,
    dataset: Annotated[
        Path | None,
        typer.Option("--dataset", help="Dataset folder (default: BUILD/datasets/<pipeline name>)."),
    ] = None,
    build: BuildOpt = Path("build"),
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Model folder to write (default: BUILD/models/<pipeline name>)."
        ),
    ] = None,
    epochs: Annotated[
        int | None, typer.Option("--epochs", min=1, help="Override the number of epochs.")
    ] = None,
    validation: Annotated[
        str | None,
        typer.Option(
            "--validation",
            help="paper (random 90/10 of the windows) or by-recording (held-out recordings).",
        ),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Override the seed.")] = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue from the checkpoint in the model folder (written every epoch): the "
            "same final weights as an uninterrupted run.",
        ),
    ] = False,
    log_every: Annotated[
        int,
        typer.Option(
            "--log-every", min=1, help="Without a terminal: one progress line every N epochs."
        ),
    ] = 10,
    engine: Annotated[
        str,
        typer.Option(
            "--engine",
            help="local (this process) or ray (Ray Train, DDP over gloo on --workers CPU "
            "workers; RAY_ADDRESS names a cluster). Needs the scale extra for ray.",
        ),
    ] = "local",
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Ray Train workers with --engine ray.")
    ] = 2,
) -> None:
    """Train D-Net on the pipeline's training split: weights.pt, model.json, curve.csv, curve.png."""
    from morpinet_data import api

    with _domain_errors(), _Reporter("train", every=log_every, lines=True) as progress:
        res = api.train(
            pipeline,
            dataset,
            build,
            out_dir,
            epochs,
            validation,
            seed,
            resume,
            progress=progress,
            engine=engine,
            workers=workers,
        )
    resumed = f" (resumed after epoch {res.result.resumed_from})" if res.result.resumed_from else ""
    _note(
        f"trained {res.config.epochs} epochs in {res.result.seconds:.0f} s{resumed}; selected "
        f"epoch {res.card.selected_epoch}, validation L1 {res.card.validation['val_l1_m']:.4f} m "
        f"({res.config.validation})"
    )
    out.print(str(res.out / "model.json"), markup=False, highlight=False)


@app.command()
def evaluate(
    pipeline: PipelineArg,
    model_dir: Annotated[
        Path | None,
        typer.Option("--model", help="A model folder from `train` (weights.pt, model.json)."),
    ] = None,
    weights: Annotated[
        Path | None,
        typer.Option(
            "--weights", help="A bare D-Net state_dict, e.g. the published Dnet_weights.pth."
        ),
    ] = None,
    data: DataOpt = None,
    build: BuildOpt = Path("build"),
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", help="Report folder (default: BUILD/reports/<pipeline name>)."),
    ] = None,
    heading: Annotated[
        str | None, typer.Option("--heading", help="Heading filter: fusion (default) or madgwick.")
    ] = None,
    lookahead: Annotated[
        int | None,
        typer.Option(
            "--lookahead",
            min=0,
            max=1,
            help="1: heading of window i from window i+1 (the publisher's); 0: causal.",
        ),
    ] = None,
    protocol: Annotated[
        str | None,
        typer.Option(
            "--protocol",
            help="honest (default) or publisher: the publisher's evaluation quirk for quirk "
            "(a compatibility mode to compare with its figures).",
        ),
    ] = None,
    gyro_bias: Annotated[
        str | None,
        typer.Option(
            "--gyro-bias",
            help="none or training (default: the model card's evaluation.gyro_bias, else "
            "none): remove each IMU's gyro z bias, estimated on the train split, before the "
            "heading filter (honest protocol).",
        ),
    ] = None,
) -> None:
    """Evaluate MoRPINet, MoRPI-A/G and INS-2D/3D: metrics.json, report.md and trajectory PNGs."""
    from morpinet_data import api

    with _domain_errors(), _Reporter("evaluate") as progress:
        res = api.evaluate(
            pipeline,
            model_dir,
            weights,
            data,
            build,
            out_dir,
            heading,
            lookahead,
            progress,
            protocol=protocol,
            gyro_bias=gyro_bias,
        )
    ov = res.metrics.overall
    for m in ("MoRPINet", "MoRPI-A", "MoRPI-G", "INS-2D", "INS-3D"):
        if m in ov:
            _note(f"{m:9s} PRMSE {ov[m]['prmse_m']:8.3f} m  PMAE {ov[m]['pmae_m']:8.3f} m")
    d = ov["dnet"]
    _note(f"D-Net     DRMSE {d['drmse_m']:.4f} m  DMAE {d['dmae_m']:.4f} m")
    out.print(str(res.report), markup=False, highlight=False)


@app.command()
def navigate(
    synced: Annotated[Path, typer.Argument(help="A synced MCAP (from sync or import-published).")],
    model_dir: Annotated[
        Path, typer.Option("--model", help="A model folder (weights.pt; dnet.onnx if exported).")
    ],
    out_path: Annotated[Path, typer.Option("--out", help="The pose-stream MCAP to write (.mcap).")],
    onnx: Annotated[
        bool | None,
        typer.Option(
            "--onnx/--torch",
            help="D-Net on ONNX Runtime (MODEL/dnet.onnx) or torch; default: ONNX when "
            "dnet.onnx exists and onnxruntime is installed.",
        ),
    ] = None,
) -> None:
    """Stream a synced MCAP message by message through MoRPINet (causal heading, one D-Net
    window each 0.2 s) and write the pose stream; prints per-window latency and peak memory."""
    from morpinet_data import api

    backend = "auto" if onnx is None else ("onnx" if onnx else "torch")
    with _domain_errors():
        result = api.navigate(synced, model_dir, out_path, backend)
    lat = result.latency_summary()
    windows = sum(result.windows.values())
    err.print(
        f"{windows} windows ({', '.join(f'imu {i}: {n}' for i, n in result.windows.items())}), "
        f"D-Net on {result.backend}; latency per window p50 {lat['p50_us']:.0f} us, "
        f"p99 {lat['p99_us']:.0f} us, max {lat['max_us']:.0f} us; heading filter "
        f"{result.sample_us_mean:.1f} us per sample; peak memory {result.peak_rss_mb:.0f} MB "
        f"(process RSS); {result.messages} messages in {result.seconds:.1f} s",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    out.print(str(out_path), markup=False, highlight=False)


@app.command("export-onnx")
def export_onnx(
    model_dir: Annotated[
        Path | None, typer.Option("--model", help="A model folder from `train`.")
    ] = None,
    weights: Annotated[
        Path | None, typer.Option("--weights", help="A bare D-Net state_dict.")
    ] = None,
    out_path: Annotated[
        Path | None, typer.Option("--out", help="The .onnx to write (default: MODEL/dnet.onnx).")
    ] = None,
) -> None:
    """Export D-Net to ONNX (input 'imu' (batch, 6, 24) float32 -> output 'distance_m' (batch, 1))."""
    from morpinet_data import api

    with _domain_errors():
        target = api.export_onnx(model_dir, weights, out_path)
    out.print(str(target), markup=False, highlight=False)


@app.command()
def inspect(
    file: Annotated[
        Path, typer.Argument(help="An MCAP file written by morpinet-data (or any MCAP).")
    ],
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON document instead of tables.")
    ] = False,
) -> None:
    """Channels, message counts, rates, time span, gaps and metadata of an MCAP file."""
    from morpinet_data.cli.inspect import inspect_mcap

    with _domain_errors():
        need_file(file, "MCAP file")
        info = inspect_mcap(file)
    if as_json:
        sys.stdout.write(json.dumps(info, indent=2) + "\n")
        return
    table = Table(
        title=f"{file} ({info['size_bytes'] / 1e6:.2f} MB, {info['message_count']} messages)"
    )
    for col in ("topic", "schema", "messages", "rate Hz", "span s", "gaps", "clock/frame"):
        table.add_column(col)
    for topic, c in info["channels"].items():
        rate = c.get("rate_hz")
        meta = c["metadata"]
        table.add_row(
            topic,
            c["schema"],
            str(c["messages"]),
            f"{rate:.2f}" if rate else "-",
            f"{c.get('duration_s', 0):.2f}",
            str(c.get("gap_count", 0)),
            meta.get("clock", meta.get("frame", "")),
        )
    out.print(table)
    for name, rec in info["metadata"].items():
        out.print(f"[bold]metadata {name}[/bold]")
        for k, v in rec.items():
            text = v if isinstance(v, str) else json.dumps(v)
            out.print(
                f"  {k}: {text[:300]}{'...' if len(text) > 300 else ''}",
                markup=False,
                highlight=False,
            )


@app.command("ingest-sync")
def ingest_sync(
    manifest: Annotated[
        Path,
        typer.Argument(help="A YAML/JSON manifest of raw recordings (imu: {ID: file}, rtk: file)."),
    ],
    out_dir: Annotated[
        str,
        typer.Option(
            "--out-dir",
            help="Folder or pyarrow.fs URI (file://, s3://...) for raw/, synced/ and sync/.",
        ),
    ],
    jobs: Annotated[int, _jobs("Worker processes.")] = 1,
    engine: EngineOpt = "local",
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Redo every recording, also those whose outputs a previous run made from "
            "the same inputs (by content) and version (done/<name>.json).",
        ),
    ] = False,
) -> None:
    """Ingest and sync every raw recording of a manifest, one task per recording."""
    from morpinet_data import api

    with _domain_errors(), _Reporter("ingest-sync") as progress:
        done = api.ingest_sync(manifest, out_dir, jobs, engine, progress=progress, force=force)
    for r in done:
        if r.get("skipped"):
            _note(f"{r['name']}: up to date (the same inputs and version), skipped")
        for imu_id, c in r["clocks"].items():
            _note(
                f"{r['name']} imu {imu_id}: offset {c['offset_s']:.6f} s, correlation "
                f"{c['correlation']:.3f}, confidence {c['confidence']:.2f} ({c['method']})"
            )
    out.print(str(out_dir), markup=False, highlight=False)


def main() -> None:
    """Console-script entry point.

    The command ends in ``SystemExit`` (click's standalone mode): the process is about
    to end, and what is left are the interpreter's and the libraries' objects (~70 k:
    modules, functions, types). They are frozen (``gc.freeze``), so the collector's
    passes over them while the interpreter shuts down are skipped: its exit 0.24 ->
    0.06 s per CLI process (each make rule is one). atexit handlers, stream flushing
    and the freeing of every object no cycle holds still run.
    """
    try:
        app()
    except SystemExit:
        gc.freeze()
        raise


if __name__ == "__main__":
    main()
