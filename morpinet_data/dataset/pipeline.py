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

import yaml

from morpinet_data.core.modes import EvalProtocol, GyroBiasSource, HeadingFilter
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


Pos = tuple[int, int]
_Path = tuple[str | int, ...]


def _field(path: _Path) -> str:
    """``("recordings", 3, "split")`` -> ``recordings[3].split``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _positions(root: yaml.Node | None) -> tuple[dict[_Path, Pos], list[str]]:
    """1-based (line, col) of every value, and of every key (``("key", *path)``), of
    the composed document ``root``.

    Also returns the mapping keys given twice (YAML keeps the last silently), as
    problems.
    """
    pos: dict[_Path, Pos] = {}
    dups: list[str] = []

    def walk(node: yaml.Node, path: _Path, depth: int) -> None:
        pos.setdefault(path, (node.start_mark.line + 1, node.start_mark.column + 1))
        if depth > 64:
            return
        if isinstance(node, yaml.MappingNode):
            seen: set[str] = set()
            for k, v in node.value:
                key = str(k.value) if isinstance(k, yaml.ScalarNode) else repr(k.value)[:40]
                mark = (k.start_mark.line + 1, k.start_mark.column + 1)
                if key in seen:
                    dups.append(f"{mark[0]}:{mark[1]}: {_field((*path, key))}: key given twice")
                seen.add(key)
                pos.setdefault(("key", *path, key), mark)
                walk(v, (*path, key), depth + 1)
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                walk(v, (*path, i), depth + 1)

    if root is not None:
        walk(root, (), 0)
    return pos, dups


def _at(pos: dict[_Path, Pos], path: _Path, key: bool = False) -> str:
    """``LINE:COL: `` of ``path`` (of its key with ``key``), else of the nearest parent."""
    if key and ("key", *path) in pos:
        line, col = pos[("key", *path)]
        return f"{line}:{col}: "
    p = tuple(str(x) if not isinstance(x, int) else x for x in path)
    while p not in pos and p:
        p = p[:-1]
    if p in pos:
        line, col = pos[p]
        return f"{line}:{col}: "
    return ""


def _json_type(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    if value is None:
        return "nothing (null)"
    return f"a {type(value).__name__}"


_EXPECT = {
    "integer": "an integer",
    "number": "a number",
    "string": "a string",
    "boolean": "a boolean (true or false)",
    "object": "a mapping",
    "array": "a list",
}
_BOUNDS = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}


def _short(value: Any) -> str:
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."


def _schema_problem(err: Any, pos: dict[_Path, Pos]) -> str:
    """One line ``LINE:COL: FIELD: found ..., expected ...`` for a jsonschema error."""
    path: _Path = tuple(str(p) if not isinstance(p, int) else p for p in err.absolute_path)
    v, value, arg = err.validator, err.instance, err.validator_value
    leaf = str(path[-1]) if path and isinstance(path[-1], str) else "value"
    name = _field(path)
    if v == "additionalProperties":
        props = err.schema.get("properties", {})
        extra = [str(k) for k in value if k not in props]
        where = _at(pos, (*path, extra[0]), key=True) if extra else _at(pos, path)
        keys = ", ".join(repr(k) for k in extra)
        head = f"{name}: " if path else ""
        return f"{where}{head}unknown key {keys} (expected one of {', '.join(sorted(props))})"
    where = _at(pos, path)
    if v == "required":
        missing = [k for k in arg if k not in value]
        return f"{where}{name}: missing required key {', '.join(map(repr, missing))}"
    if v == "type":
        want = " or ".join(_EXPECT.get(t, t) for t in ([arg] if isinstance(arg, str) else arg))
        hint = ""
        if isinstance(value, str) and "number" in str(arg):
            try:
                float(value)
                hint = " (YAML reads 1e-6 as text: write 1.0e-6)"
            except ValueError:
                pass
        if isinstance(value, float) and "integer" in str(arg) and value.is_integer():
            hint = f" (write {int(value)}, without a decimal point)"
        return f"{where}{name}: found {_json_type(value)} {_short(value)}, expected {want}{hint}"
    if v == "enum":
        opts = ", ".join(str(o) for o in arg)
        return f"{where}{name}: unknown {leaf} {_short(value)} (expected one of {opts})"
    if v == "const":
        why = err.schema.get("description", "")
        return f"{where}{name}: found {_short(value)}, expected {arg!r}" + (
            f": {why}" if why else ""
        )
    if v in _BOUNDS:
        return f"{where}{name}: found {_short(value)}, expected a value {_BOUNDS[v]} {arg}"
    if v == "pattern":
        return f"{where}{name}: found {_short(value)}, expected text matching {arg}"
    if v in ("minItems", "minProperties"):
        return f"{where}{name}: found {len(value)} entries, expected at least {arg}"
    if v == "minLength":
        return f"{where}{name}: found an empty string, expected a non-empty one"
    return f"{where}{name}: {' '.join(str(err.message).split())}"


def _validator() -> Any:
    """Draft 2020-12 validator of ``schemas/pipeline.json``; an integer must be an int.

    (JSON Schema counts 24.0 as an integer; Python code indexing with it does not.)
    """
    import jsonschema

    from morpinet_data.core.schema_files import load_schema

    base = jsonschema.Draft202012Validator
    checker = base.TYPE_CHECKER.redefine(
        "integer", lambda _c, x: isinstance(x, int) and not isinstance(x, bool)
    )
    cls = jsonschema.validators.extend(base, type_checker=checker)
    return cls(load_schema("pipeline"))


_PRIORITY = {"type": 0, "additionalProperties": 1, "required": 1, "enum": 2, "const": 2}


def _schema_problems(doc: Any, pos: dict[_Path, Pos]) -> list[str]:
    """Every schema problem, one per field (the most telling one), in file order."""
    best: dict[_Path, Any] = {}
    for err in _validator().iter_errors(doc):
        key: _Path = tuple(err.absolute_path)
        if err.validator in ("additionalProperties", "required"):
            key = (*key, f"#{err.validator}")
        prev = best.get(key)
        if prev is None or _PRIORITY.get(err.validator, 3) < _PRIORITY.get(prev.validator, 3):
            best[key] = err
    items = []
    for e in best.values():
        p = tuple(str(x) if not isinstance(x, int) else x for x in e.absolute_path)
        items.append((pos.get(p, (0, 0)), _schema_problem(e, pos)))
    return [text for _, text in sorted(items, key=lambda t: t[0])]


class _Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that keeps a timestamp which is no real date or time as its text
    (``2024-13-01``), so the field's own check names its line, column and value."""


def _timestamp(loader: _Loader, node: yaml.ScalarNode) -> Any:
    try:
        return loader.construct_yaml_timestamp(node)
    except (ValueError, OverflowError):
        return str(node.value)


_Loader.add_constructor("tag:yaml.org,2002:timestamp", _timestamp)


def read_yaml_document(path: Path) -> tuple[bytes, Any, dict[_Path, Pos], list[str]]:
    """The file's bytes, its document, positions and duplicated-key problems.

    Raises:
        PipelineError: the file cannot be read, is not UTF-8 or not YAML (with line
            and column where the parser gives them).
    """
    try:
        raw_text = path.read_bytes()
    except OSError as exc:
        raise PipelineError(path, [f"cannot read ({exc.strerror})"]) from None
    try:
        text = raw_text.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw_text[: exc.start].count(b"\n") + 1
        col = exc.start - (raw_text.rfind(b"\n", 0, exc.start) + 1) + 1
        raise PipelineError(
            path,
            [f"{line}:{col}: found byte 0x{raw_text[exc.start]:02x}, expected UTF-8 text"],
        ) from None
    try:
        # Parsed once: the positions come from the composed nodes, the document is
        # constructed from the same nodes (what yaml.safe_load does after composing).
        loader = _Loader(text)
        try:
            root = loader.get_single_node()
            pos, dups = _positions(root)
            doc = loader.construct_document(root) if root is not None else None
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{mark.line + 1}:{mark.column + 1}: " if mark is not None else ""
        what = " ".join(f"{exc.context or ''} {exc.problem or ''}".split()) or "syntax error"
        raise PipelineError(path, [f"{where}not valid YAML: {what}"]) from None
    except yaml.YAMLError as exc:
        raise PipelineError(path, [f"not valid YAML: {' '.join(str(exc).split())}"]) from None
    except (RecursionError, ValueError, TypeError, OverflowError) as exc:
        # PyYAML's constructors raise these on odd scalars (e.g. a timestamp out of range).
        raise PipelineError(
            path, [f"not valid YAML: {type(exc).__name__}: {' '.join(str(exc).split())[:120]}"]
        ) from None
    return raw_text, doc, pos, dups


def _recording(
    i: int,
    r: dict[str, Any],
    pos: dict[_Path, Pos],
    project: Path,
    data: Path | None,
    check_sources: bool,
    problems: list[str],
    unpublished: dict[str, list[tuple[int, str]]],
) -> Recording:
    """One recording, after the schema said its types are right (checks files, dates)."""
    rname = str(r["name"])
    where = f"{_at(pos, ('recordings', i))}recording {rname!r}"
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
                f"{_at(pos, ('recordings', i, 'date'))}recordings[{i}].date: found "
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
                f"{_at(pos, ('recordings', i, given[0]), key=True)}recordings[{i}]: "
                f"{', '.join(given)} for source bag only (this one is {source})"
            )
    elif "rtk" in r:
        problems.append(
            f"{_at(pos, ('recordings', i, 'rtk'), key=True)}recordings[{i}].rtk: for source "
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
        where = _at(pos, ())
        raise PipelineError(
            path, [f"{where}found {_json_type(doc)}, expected a mapping at the top level"]
        )
    recs_doc: list[Any] = doc["recordings"] if isinstance(doc.get("recordings"), list) else []
    for r in recs_doc:
        if isinstance(r, dict) and isinstance(r.get("date"), dt.date):
            r["date"] = r["date"].isoformat()  # an unquoted YAML date is a date, not text
    problems += _schema_problems(doc, pos)
    schema_ok = not problems
    project = (
        path.resolve().parent.parent if path.resolve().parent.name == "pipelines" else Path.cwd()
    )
    data = Path(data_root) if data_root else None
    recordings: list[Recording] = []
    unpublished: dict[str, list[tuple[int, str]]] = {}
    seen: set[str] = set()
    for i, r in enumerate(recs_doc):
        if not isinstance(r, dict) or not isinstance(r.get("name"), str) or not r.get("name"):
            continue  # the schema said why
        if r["name"] in seen:
            problems.append(f"{_at(pos, ('recordings', i))}recording {r['name']!r}: listed twice")
        seen.add(r["name"])
        recordings.append(
            _recording(i, r, pos, project, data, check_sources, problems, unpublished)
        )
    for text, recs in unpublished.items():
        if len(recs) == 1:
            problems.append(
                f"{_at(pos, ('recordings', recs[0][0]))}recording {recs[0][1]!r}: {text}"
            )
        else:
            names = ", ".join(n for _, n in recs[:5]) + (", ..." if len(recs) > 5 else "")
            problems.append(f"{len(recs)} published recordings ({names}): {text}")
    windows, cleaning = WindowConfig(), CleaningConfig()
    built: dict[str, Any] = {}
    if schema_ok:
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
                problems.append(f"{_at(pos, (key,))}{key}: {' '.join(str(exc).split())}")
    need_root = [r.name for r in recordings if r.source == "published" and not r.optional]
    if check_sources and data is None and need_root:
        problems.append(
            f"{len(need_root)} published recording(s) ({', '.join(need_root[:5])}"
            f"{', ...' if len(need_root) > 5 else ''}) need the public dataset root: "
            "pass --data DIR (make: DATA=...)"
        )
    if check_sources and recordings and not [r for r in recordings if r.missing is None]:
        problems.append("no recording can be built here")
    if problems:
        raise PipelineError(path, problems)
    return Pipeline(
        path=path,
        name=str(doc.get("name")),
        description=str(doc.get("description", "")).strip(),
        recordings=recordings,
        windows=built.get("windows", windows),
        cleaning=built.get("cleaning", cleaning),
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
