"""Pipeline definitions (``pipelines/<name>.yaml``): recordings, splits, windows, cleaning.

A pipeline names its recordings, the source of each (a published trajectory of
the public dataset, raw DOT exports plus an RTK log to ingest and sync, or a ROS 2
bag to ingest with ``ingest --bag`` and sync), the
split each belongs to, the window parameters, the training-set cleaning rules
and, for later stages, training and evaluation settings. It is validated whole on
load against its JSON Schema ``schemas/pipeline.json`` (``training:`` and
``evaluation:`` included; integers must be ints, booleans booleans), then for
what a schema cannot say (recordings listed twice, missing files, real dates).
Every problem is reported at once in one
:class:`~morpinet_data.errors.PipelineError`, each as ``LINE:COL: FIELD: found
..., expected ...`` with its YAML position; YAML syntax errors are one such
problem. The typed window, cleaning, training and evaluation configs are built
at load (``Pipeline.training_config``, ``Pipeline.evaluation_config``).
The YAML reading with positions and the schema problems are
:mod:`morpinet_data.dataset.pipeline_yaml`'s.

Paths: ``$DATA/...`` is the public dataset root given at run time (Makefile
``DATA``); other relative paths are relative to the project root (the folder
holding ``pipelines/``).
"""

from __future__ import annotations

import datetime as dt
import hashlib
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, TypeVar

from morpinet_data.core.modes import EvalProtocol, GyroBiasSource, HeadingFilter
from morpinet_data.dataset.pipeline_yaml import (
    Positions,
    json_type,
    locate,
    read_yaml_document,
    schema_problems,
)
from morpinet_data.errors import MorpinetError, PipelineError, need_file
from morpinet_data.ingest.published_layout import (
    SAMPLES_PER_EPOCH,
    published_files,
    published_layout,
)
from morpinet_data.model.config import TrainConfig

__all__ = [
    "PROTOCOLS",
    "SPLITS",
    "BagSource",
    "CleaningConfig",
    "EvalConfig",
    "Pipeline",
    "RawSource",
    "Recording",
    "WindowConfig",
    "as_pipeline",
    "load_pipeline",
    "read_yaml_document",
]

SPLITS = ("train", "val", "test", "ins", "morpi_gain", "unused")


@dataclass(frozen=True)
class RawSource:
    """Raw files of one recording: DOT exports (id -> path) and the RTK log."""

    imu: dict[str, Path]
    rtk: Path
    date: str | None = None


@dataclass(frozen=True)
class BagSource:
    """A ROS 2 bag of one recording and how to read it (``ingest --bag``'s options).

    Attributes:
        bag: a rosbag2 folder or a bare ``.mcap`` / ``.db3``.
        files: what make depends on: the folder's ``metadata.yaml`` and storage files
            (a folder's time does not change when a file in it is rewritten), or the file.
        imu: IMU id -> ``sensor_msgs/msg/Imu`` topic (empty: every Imu topic).
        gnss: the GNSS topic (None: the one there is).
        mount: IMU id -> mounting text (``--mount``; default ``flu``).
        min_imu_rate: the IMU rate floor in Hz (None: the default 60).
        date: ``YYYY-MM-DD`` for GGA-only NMEA sentences.
    """

    bag: Path
    files: tuple[Path, ...] = ()
    imu: dict[str, str] = field(default_factory=dict)
    gnss: str | None = None
    mount: dict[str, str] = field(default_factory=dict)
    min_imu_rate: float | None = None
    date: str | None = None


_BAG_SUFFIXES = (".mcap", ".db3")
_BAG_ONLY = ("bag", "gnss", "mount", "min_imu_rate")


def _bag_files(bag: Path) -> tuple[Path, ...]:
    if bag.is_dir():
        return tuple(sorted(p for p in bag.iterdir() if p.suffix in _BAG_SUFFIXES)) + (
            (bag / "metadata.yaml",) if (bag / "metadata.yaml").exists() else ()
        )
    return (bag,)


@dataclass(frozen=True)
class Recording:
    """One recording of a pipeline.

    Attributes:
        name: unique name, e.g. ``h``, ``morpi_train/j`` or ``g``.
        source: ``"published"``, ``"raw"`` or ``"bag"``.
        split: one of :data:`SPLITS`.
        optional: a missing source is recorded and skipped instead of an error.
        note: free text (why optional, provenance).
        raw: the raw files when ``source == "raw"``.
        bag: the bag and its reading options when ``source == "bag"``.
        missing: why the recording cannot be built here (optional ones only).
    """

    name: str
    source: str
    split: str
    optional: bool = False
    note: str = ""
    raw: RawSource | None = None
    missing: str | None = None
    bag: BagSource | None = None

    @property
    def slug(self) -> str:
        """File-name form of the name (``morpi_train/j`` -> ``morpi_train_j``)."""
        return self.name.replace("/", "_")


@dataclass(frozen=True)
class WindowConfig:
    """Windows of ``samples`` IMU samples, strides in epochs.

    ``samples`` is 24 (2 RTK epochs), the only length supported: D-Net's input, the
    window Parquet schema and the evaluation geometry are fixed at it.
    """

    samples: int = 24
    train_stride_epochs: int = 1
    test_stride_epochs: int = 2

    def __post_init__(self) -> None:
        if isinstance(self.samples, bool) or self.samples != 2 * SAMPLES_PER_EPOCH:
            # D-Net's input, the window Parquet schema (144 values) and the evaluation
            # geometry are fixed at 2 RTK epochs: other lengths are refused, not half-run.
            raise ValueError(
                f"windows.samples {self.samples!r}: expected {2 * SAMPLES_PER_EPOCH} "
                "(2 RTK epochs; D-Net and the window schema are fixed at 24 samples)"
            )
        if self.train_stride_epochs < 1 or self.test_stride_epochs < 1:
            raise ValueError("window strides must be >= 1 epoch")

    @property
    def epochs(self) -> int:
        """RTK epochs a window spans (GT distance between epoch k and k + epochs)."""
        return self.samples // SAMPLES_PER_EPOCH

    def stride_for(self, split: str) -> int:
        """Stride in epochs: overlapping for train/val, non-overlapping otherwise."""
        return self.train_stride_epochs if split in ("train", "val") else self.test_stride_epochs


@dataclass(frozen=True)
class CleaningConfig:
    """Training-set cleaning (train and val splits only), as in the publisher's protocol."""

    drop_first_window: bool = True
    max_heading_change_rad: float = 0.5
    drop_neighbours: bool = True
    max_distance_m: float = 0.5

    def __post_init__(self) -> None:
        if self.max_heading_change_rad <= 0 or self.max_distance_m <= 0:
            raise ValueError("cleaning thresholds must be positive")


# The evaluation protocols: see morpinet_data.evaluation.evaluate's module docstring.
PROTOCOLS = tuple(EvalProtocol)
_Mode = TypeVar("_Mode", bound=StrEnum)


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation settings (a pipeline's ``evaluation:`` section overrides them)."""

    # A mode given as its string (YAML, CLI) becomes its member in __post_init__.
    protocol: EvalProtocol = EvalProtocol.HONEST  # see morpinet_data.evaluation.evaluate
    heading: HeadingFilter = HeadingFilter.FUSION
    # "training": each IMU's gyro z bias from the training split (nav.calibration) is
    # removed before the heading filter (honest protocol only); "none": raw gyro.
    gyro_bias: GyroBiasSource = GyroBiasSource.NONE
    lookahead_windows: int = 1
    level_samples: int = 24
    ins_static_s: float = 3.0
    morpi_gain: dict[str, float] = field(default_factory=dict)
    rate_hz: float = 120.0

    def __post_init__(self) -> None:
        heading = self._mode("heading", HeadingFilter)
        if self.lookahead_windows not in (0, 1):
            raise ValueError("lookahead_windows must be 0 or 1")
        gyro_bias = self._mode("gyro_bias", GyroBiasSource)
        if self.protocol == EvalProtocol.PUBLISHER and gyro_bias is not GyroBiasSource.NONE:
            raise ValueError("protocol publisher: gyro_bias must be none")
        protocol = self._mode("protocol", EvalProtocol)
        publisher_heading = (HeadingFilter.FUSION, 1)
        if (
            protocol is EvalProtocol.PUBLISHER
            and (heading, self.lookahead_windows) != publisher_heading
        ):
            raise ValueError("protocol publisher: the publisher's heading is fusion, look-ahead 1")

    def _mode(self, name: str, kind: type[_Mode]) -> _Mode:
        """Field ``name`` as a member of ``kind`` (set on the frozen record); ValueError if none."""
        value = getattr(self, name)
        try:
            member = kind(value)
        except ValueError:
            raise ValueError(f"{name} {value!r}: expected {' or '.join(kind)}") from None
        object.__setattr__(self, name, member)
        return member

    @classmethod
    def from_pipeline(cls, section: dict[str, Any], **overrides: Any) -> EvalConfig:
        """From a pipeline's ``evaluation:`` mapping plus explicit overrides."""
        known = set(cls.__dataclass_fields__)
        bad = sorted(set(section) - known)
        if bad:
            raise MorpinetError(f"evaluation: unknown key(s) {', '.join(bad)}")
        return cls(**{**section, **{k: v for k, v in overrides.items() if v is not None}})


@dataclass(frozen=True)
class Pipeline:
    """A validated pipeline definition."""

    path: Path
    name: str
    description: str
    recordings: list[Recording]
    windows: WindowConfig
    cleaning: CleaningConfig
    training: dict[str, Any] = field(default_factory=dict)
    evaluation: dict[str, Any] = field(default_factory=dict)
    sha256: str = ""
    dataset_sha256: str = ""
    training_sha256: str = ""
    data_root: Path | None = None
    training_config: TrainConfig | None = None  # built from ``training:`` at load
    evaluation_config: EvalConfig | None = None  # built from ``evaluation:`` at load

    def available(self) -> list[Recording]:
        """Recordings to build: present here and not in the ``unused`` split."""
        return [r for r in self.recordings if r.missing is None and r.split != "unused"]

    def by_split(self, split: str) -> list[Recording]:
        """Available recordings of one split."""
        return [r for r in self.available() if r.split == split]


def _resolve(text: str, project: Path, data: Path | None, problems: list[str], where: str) -> Path:
    if text.startswith("$DATA/"):
        if data is None:
            problems.append(f"{where}: {text} needs the dataset root (DATA=...)")
            return Path(text)
        return data / text[len("$DATA/") :]
    p = Path(text)
    return p if p.is_absolute() else project / p


def _published_missing(name: str, data: Path | None) -> str | None:
    if data is None:
        return "no dataset root given (DATA=...)"
    try:
        rtk, imus = published_files(data, name)
    except MorpinetError as exc:
        return str(exc)
    if not rtk.exists():
        return f"{rtk} not found"
    if not imus:
        return f"no IMU files for {name} ({rtk.parent.parent / published_layout(name)[1]}) in this copy"
    return None


def _recording(
    i: int,
    r: dict[str, Any],
    pos: Positions,
    project: Path,
    data: Path | None,
    check_sources: bool,
    problems: list[str],
    unpublished: dict[str, list[tuple[int, str]]],
) -> Recording:
    """One recording, after the schema said its types are right (checks files, dates)."""
    rname = str(r["name"])
    where = f"{locate(pos, ('recordings', i))}recording {rname!r}"
    source = r.get("source")
    optional = r.get("optional", False) is True
    missing: str | None = None
    raw_src: RawSource | None = None
    bag_src: BagSource | None = None
    date = r.get("date") if isinstance(r.get("date"), str) else None
    if date is not None:
        try:
            dt.date.fromisoformat(date)
        except ValueError:
            problems.append(
                f"{locate(pos, ('recordings', i, 'date'))}recordings[{i}].date: found "
                f"{date!r}, expected a real date YYYY-MM-DD"
            )
    if source == "published":
        missing = _published_missing(rname, data)
    elif source == "raw":
        imu_doc, rtk_doc = r.get("imu"), r.get("rtk")
        imus: dict[str, Path] = {}
        if isinstance(imu_doc, dict):
            for imu_id, p in imu_doc.items():
                if isinstance(p, str):
                    imus[str(imu_id)] = _resolve(p, project, data, problems, where)
        rtk = Path("")
        if isinstance(rtk_doc, str):
            rtk = _resolve(rtk_doc, project, data, problems, where)
            gone = [str(p) for p in [*imus.values(), rtk] if not p.exists()]
            if gone:
                missing = f"missing file(s) {', '.join(gone)}"
        raw_src = RawSource(imu=imus, rtk=rtk, date=date)
    elif source == "bag":
        bag_src, missing = _bag_source(r, where, project, data, date, problems)
    if source != "bag":
        given = [k for k in _BAG_ONLY if k in r]
        if given:
            problems.append(
                f"{locate(pos, ('recordings', i, given[0]), key=True)}recordings[{i}]: "
                f"{', '.join(given)} for source bag only (this one is {source})"
            )
    elif "rtk" in r:
        problems.append(
            f"{locate(pos, ('recordings', i, 'rtk'), key=True)}recordings[{i}].rtk: for source "
            "raw only; a bag's GNSS is gnss: TOPIC (default: the one there is)"
        )
    if missing and not optional and check_sources and source == "published":
        if data is not None:  # grouped by text: a wrong root is one problem, not 19
            unpublished.setdefault(missing, []).append((i, rname))
    elif missing and not optional and check_sources:
        problems.append(f"{where}: {missing}")
    return Recording(
        name=rname,
        source=str(source),
        split=str(r.get("split")),
        optional=optional,
        note=str(r.get("note", "")),
        raw=raw_src,
        missing=missing if optional else None,
        bag=bag_src,
    )


def _bag_source(
    r: dict[str, Any],
    where: str,
    project: Path,
    data: Path | None,
    date: str | None,
    problems: list[str],
) -> tuple[BagSource | None, str | None]:
    """A bag recording's source (the schema checked the types) and why it is missing."""
    if not isinstance(r.get("bag"), str):
        return None, None
    bag = _resolve(r["bag"], project, data, problems, where)
    missing = None
    if not bag.exists():
        missing = f"bag {bag} not found"
    elif bag.is_dir() and not (bag / "metadata.yaml").exists():
        missing = f"bag {bag}: no metadata.yaml (not a rosbag2 folder)"
    elif not bag.is_dir() and bag.suffix not in _BAG_SUFFIXES:
        missing = f"bag {bag}: expected a rosbag2 folder, .mcap or .db3"
    imu, mount = r.get("imu") or {}, r.get("mount") or {}
    rate = r.get("min_imu_rate")
    src = BagSource(
        bag=bag,
        files=_bag_files(bag) if missing is None else (),
        imu={str(k): str(v) for k, v in imu.items()},
        gnss=str(r["gnss"]) if isinstance(r.get("gnss"), str) else None,
        mount={str(k): str(v) for k, v in mount.items()},
        min_imu_rate=float(rate) if isinstance(rate, (int, float)) else None,
        date=date,
    )
    return src, missing


def _recordings(
    recs_doc: list[Any],
    pos: Positions,
    project: Path,
    data: Path | None,
    check_sources: bool,
    problems: list[str],
) -> list[Recording]:
    """Every named recording of ``recordings:``; their problems appended to ``problems``
    (published sources missing for one reason grouped: a wrong root is one problem)."""
    recordings: list[Recording] = []
    unpublished: dict[str, list[tuple[int, str]]] = {}
    seen: set[str] = set()
    for i, r in enumerate(recs_doc):
        if not isinstance(r, dict) or not isinstance(r.get("name"), str) or not r.get("name"):
            continue  # the schema said why
        if r["name"] in seen:
            problems.append(
                f"{locate(pos, ('recordings', i))}recording {r['name']!r}: listed twice"
            )
        seen.add(r["name"])
        recordings.append(
            _recording(i, r, pos, project, data, check_sources, problems, unpublished)
        )
    for text, recs in unpublished.items():
        if len(recs) == 1:
            problems.append(
                f"{locate(pos, ('recordings', recs[0][0]))}recording {recs[0][1]!r}: {text}"
            )
        else:
            names = ", ".join(n for _, n in recs[:5]) + (", ..." if len(recs) > 5 else "")
            problems.append(f"{len(recs)} published recordings ({names}): {text}")
    return recordings


def _sections(doc: dict[str, Any], pos: Positions, problems: list[str]) -> dict[str, Any]:
    """The typed window, cleaning, training and evaluation configs of a schema-valid
    document, by section; a section a config refuses is a problem, not an entry."""
    built: dict[str, Any] = {}
    for key, cls in (
        ("windows", WindowConfig),
        ("cleaning", CleaningConfig),
        ("training", TrainConfig),
        ("evaluation", EvalConfig),
    ):
        sec = dict(doc.get(key) or {})
        if key == "training" and "val_recordings" in sec:
            sec["val_recordings"] = tuple(sec["val_recordings"])
        try:
            built[key] = cls(**sec)
        except (TypeError, ValueError) as exc:
            problems.append(f"{locate(pos, (key,))}{key}: {' '.join(str(exc).split())}")
    return built


def _source_problems(recordings: list[Recording], data: Path | None) -> list[str]:
    """What keeps the recordings from being built here: no dataset root for the
    published ones, or none at all that can be built."""
    problems = []
    need_root = [r.name for r in recordings if r.source == "published" and not r.optional]
    if data is None and need_root:
        problems.append(
            f"{len(need_root)} published recording(s) ({', '.join(need_root[:5])}"
            f"{', ...' if len(need_root) > 5 else ''}) need the public dataset root: "
            "pass --data DIR (make: DATA=...)"
        )
    if recordings and not [r for r in recordings if r.missing is None]:
        problems.append("no recording can be built here")
    return problems


def load_pipeline(
    path: Path, data_root: Path | None = None, check_sources: bool = True
) -> Pipeline:
    """Load and validate ``path``; every problem is reported in one error.

    The whole document is checked against ``schemas/pipeline.json`` (types,
    ranges, unknown keys, ``training:`` and ``evaluation:`` included), then what a
    schema cannot say (recordings listed twice, missing files, real dates). Each
    problem reads ``LINE:COL: FIELD: found ..., expected ...``. The window,
    cleaning, training and evaluation configs are built here, so a bad value never
    reaches a later stage.

    Args:
        path: the pipeline YAML.
        data_root: the public dataset root that ``$DATA/`` and published sources use.
        check_sources: report missing sources (off for stages that read only the
            built dataset, such as training).

    Raises:
        PipelineError: every problem found, each with its position and field.
    """
    path = Path(path)
    raw_text, doc, pos, problems = read_yaml_document(path)
    if not isinstance(doc, dict):
        where = locate(pos, ())
        raise PipelineError(
            path, [f"{where}found {json_type(doc)}, expected a mapping at the top level"]
        )
    recs_doc: list[Any] = doc["recordings"] if isinstance(doc.get("recordings"), list) else []
    for r in recs_doc:
        if isinstance(r, dict) and isinstance(r.get("date"), dt.date):
            r["date"] = r["date"].isoformat()  # an unquoted YAML date is a date, not text
    problems += schema_problems(doc, pos)
    schema_ok = not problems
    project = (
        path.resolve().parent.parent if path.resolve().parent.name == "pipelines" else Path.cwd()
    )
    data = Path(data_root) if data_root else None
    recordings = _recordings(recs_doc, pos, project, data, check_sources, problems)
    built = _sections(doc, pos, problems) if schema_ok else {}
    if check_sources:
        problems += _source_problems(recordings, data)
    if problems:
        raise PipelineError(path, problems)
    return Pipeline(
        path=path,
        name=str(doc.get("name")),
        description=str(doc.get("description", "")).strip(),
        recordings=recordings,
        windows=built.get("windows", WindowConfig()),
        cleaning=built.get("cleaning", CleaningConfig()),
        training=dict(doc.get("training") or {}),
        evaluation=dict(doc.get("evaluation") or {}),
        sha256=hashlib.sha256(raw_text).hexdigest(),
        dataset_sha256=_section_hash(
            doc, ("schema_version", "name", "recordings", "windows", "cleaning")
        ),
        training_sha256=_section_hash(doc, ("training",)),
        data_root=data,
        training_config=built.get("training"),
        evaluation_config=built.get("evaluation"),
    )


def as_pipeline(
    pipeline: Path | Pipeline, data_root: Path | None = None, check_sources: bool = True
) -> Pipeline:
    """``pipeline`` itself, or the pipeline file it names loaded (:func:`load_pipeline`;
    a missing file is one error naming it, an empty ``data_root`` is none): how every
    verb takes its pipeline argument."""
    if isinstance(pipeline, Pipeline):
        return pipeline
    need_file(Path(pipeline), "pipeline file")
    return load_pipeline(
        Path(pipeline),
        data_root=data_root if data_root and str(data_root) else None,
        check_sources=check_sources,
    )


def _section_hash(doc: dict[str, Any], keys: tuple[str, ...]) -> str:
    """sha256 of some top-level sections (canonical JSON).

    ``dataset_sha256`` covers what decides the dataset (recordings, windows,
    cleaning): editing the training or evaluation settings leaves it, the dataset
    card and the model cards citing it unchanged; the Makefile rebuilds from these.
    """
    import json

    part = {k: doc.get(k) for k in keys}
    return hashlib.sha256(json.dumps(part, sort_keys=True, default=str).encode()).hexdigest()
