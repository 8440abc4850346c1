"""Typed records of every JSON document morpinet-data writes.

Each document is a frozen dataclass with ``to_dict`` / ``to_json`` / ``write`` and
``from_dict`` / ``from_json`` / ``read``, and a JSON Schema shipped in the package
(``morpinet_data/schemas/<SCHEMA>.json``): writing and reading both validate
against it, so a document on disk always parses back into the same record.

=====================  ===============================  ==============================
record                 file                             schema
=====================  ===============================  ==============================
:class:`SyncReport`    ``reports/sync/<rec>.json``      ``record.sync_report``
:class:`DatasetCard`   ``datasets/<p>/dataset.json``    ``record.dataset``
:class:`ModelCard`     ``models/<p>/model.json``        ``record.model``
:class:`Metrics`       ``reports/<p>/metrics.json``     ``record.metrics``
:class:`Checkpoint`    (``train`` checkpoint metadata)  ``record.checkpoint``
=====================  ===============================  ==============================

Nested parts whose shape is open (a pipeline's settings, per-method metrics keyed by
method name) are typed as :data:`JSONObject` (a recursive JSON type, never ``Any``).
Units are in the field names (``_m``, ``_s``, ``_ns``, ``_hz``) as everywhere else.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import ClassVar, TypeAlias, TypeVar, Union

from morpinet_data.core.timebase import ClockModel, Span  # the sync report's clocks and spans
from morpinet_data.errors import InputFormatError, SchemaError

__all__ = [
    "JSON",
    "Checkpoint",
    "DatasetCard",
    "JSONObject",
    "Metrics",
    "ModelCard",
    "Record",
    "SplitCounts",
    "SyncReport",
    "validate_document",
]

JSON: TypeAlias = str | int | float | bool | list["JSON"] | dict[str, "JSON"] | None
JSONObject: TypeAlias = dict[str, JSON]

R = TypeVar("R", bound="Record")


@cache
def _validator(schema: str) -> object:
    import jsonschema

    from morpinet_data.core.schema_files import load_schema

    # The shipped schemas are checked against the meta-schema by the tests
    # (test_every_shipped_schema_is_valid...), not again in every process.
    return jsonschema.Draft202012Validator(load_schema(schema))


def validate_document(schema: str, doc: object) -> list[str]:
    """Every problem of ``doc`` against the package schema ``schema`` (empty: valid)."""
    v = _validator(schema)
    errors = sorted(v.iter_errors(doc), key=lambda e: [str(p) for p in e.absolute_path])  # type: ignore[attr-defined]
    return [f"{'/'.join(str(p) for p in e.absolute_path) or '<root>'}: {e.message}" for e in errors]


def _to_json_value(value: object) -> JSON:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _to_json_value(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _to_json_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_to_json_value(v) for v in value]
    if value is None or isinstance(value, str | bool | int | float):
        return value
    raise TypeError(f"not JSON: {type(value).__name__}")


def _from_json_value(tp: object, value: object) -> object:
    """Convert a parsed JSON value into the annotated type ``tp`` (dataclasses, lists, ...)."""
    origin = typing.get_origin(tp)
    if tp is JSON or tp is JSONObject or tp is object:
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise TypeError(f"{tp.__name__}: expected an object")
        hints = typing.get_type_hints(tp)
        kwargs = {
            f.name: _from_json_value(hints[f.name], value[f.name])
            for f in dataclasses.fields(tp)
            if f.name in value
        }
        return tp(**kwargs)
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        return _from_json_value(rest[0], value) if len(rest) == 1 else value
    if origin is list:
        (item,) = typing.get_args(tp)
        return [_from_json_value(item, v) for v in typing.cast(list[object], value)]
    if origin is tuple:
        item = typing.get_args(tp)[0]
        return tuple(_from_json_value(item, v) for v in typing.cast(list[object], value))
    if origin is dict:
        _, item = typing.get_args(tp)
        return {
            k: _from_json_value(item, v) for k, v in typing.cast(dict[str, object], value).items()
        }
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


class Record:
    """Base of the typed documents: JSON in and out, validated against ``SCHEMA``."""

    SCHEMA: ClassVar[str]

    def to_dict(self) -> JSONObject:
        """The document as plain JSON values (field order kept)."""
        doc = _to_json_value(self)
        assert isinstance(doc, dict)
        return doc

    def validate(self) -> None:
        """Raise :class:`SchemaError` unless the document matches its JSON Schema."""
        problems = validate_document(self.SCHEMA, self.to_dict())
        if problems:
            raise SchemaError(f"{type(self).__name__} ({self.SCHEMA})", problems)

    def to_json(self) -> str:
        """Indented JSON text with a final newline (the on-disk form)."""
        self.validate()
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def write(self, path: Path) -> Path:
        """Validate and write atomically to ``path``; returns ``path``."""
        from morpinet_data.core.atomic import atomic_output

        text = self.to_json().encode()
        with atomic_output(Path(path)) as f:
            f.write(text)
        return Path(path)

    @classmethod
    def from_dict(cls: type[R], doc: object, source: str = "<document>") -> R:
        """Parse a JSON value (validated against the schema first)."""
        problems = validate_document(cls.SCHEMA, doc)
        if problems:
            raise SchemaError(f"{source}: {cls.__name__} ({cls.SCHEMA})", problems)
        out = _from_json_value(cls, doc)
        assert isinstance(out, cls)
        return out

    @classmethod
    def from_json(cls: type[R], text: str | bytes, source: str = "<document>") -> R:
        """Parse JSON text."""
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputFormatError(source, exc.lineno, f"not JSON ({exc.msg})") from None
        except UnicodeDecodeError as exc:  # bytes json.loads takes for UTF-16/32 and cannot decode
            raise InputFormatError(source, None, f"not JSON text ({exc.reason})") from None
        return cls.from_dict(doc, source)

    @classmethod
    def read(cls: type[R], path: Path) -> R:
        """Read and parse a document from ``path``."""
        p = Path(path)
        try:
            text = p.read_bytes()
        except OSError as exc:
            raise InputFormatError(p, None, f"cannot read ({exc.strerror})") from None
        return cls.from_json(text, str(p))


# ---------------------------------------------------------------------------
# sync


@dataclass(frozen=True)
class NedOrigin:
    """The NED origin: output epoch, its UTC ns and WGS84 position (deg, deg, m)."""

    epoch: int
    utc_ns: int
    latitude_deg: float
    longitude_deg: float
    height_m: float
    kind: str
    library: str


@dataclass(frozen=True)
class SyncReport(Record):
    """``sync --report``: every clock number, the spans and the grid policy of one sync."""

    SCHEMA: ClassVar[str] = "record.sync_report"

    recording: str
    imu_alignment: str
    reference_imu: str
    inter_imu: dict[str, JSONObject]
    clocks: dict[str, ClockModel]
    grid_policy: JSONObject
    epochs: int
    start_ns: int
    ned_origin: NedOrigin
    spans: list[Span]
    warnings: list[str]
    config: JSONObject


# ---------------------------------------------------------------------------
# dataset


@dataclass(frozen=True)
class SplitCounts:
    """Windows and rows (one per IMU and window) of one split, before/after cleaning."""

    recordings: list[str]
    windows_before: int
    windows_after: int
    rows_before: int
    rows_after: int
    covered_s_before: float
    covered_s_after: float
    gt_interpolated_windows: int = 0
    """Windows whose GT comes from GNSS positions interpolated onto the 10 Hz grid."""


@dataclass(frozen=True)
class DatasetCard(Record):
    """``dataset.json``: what a dataset folder holds and how it was made.

    ``features`` (dtype, shape, names, units per Parquet column), ``rates`` (IMU and
    RTK Hz), ``stats`` (per channel and ``dist_m``: mean, std, min, max, quantiles of
    the training split's clean windows) and ``files`` (sha256 of each Parquet file)
    are written by :mod:`morpinet_data.dataset.card`.
    """

    SCHEMA: ClassVar[str] = "record.dataset"

    schema_version: str
    tool: str
    tool_version: str
    pipeline: JSONObject
    window: JSONObject
    units: dict[str, str]
    frames: dict[str, str]
    conventions: dict[str, str]
    cleaning: JSONObject
    splits: dict[str, SplitCounts]
    recordings: list[JSONObject]
    missing: list[JSONObject]
    normalization: JSONObject
    features: dict[str, JSONObject] = field(default_factory=dict)
    rates: dict[str, float] = field(default_factory=dict)
    stats: JSONObject = field(default_factory=dict)
    files: dict[str, JSONObject] = field(default_factory=dict)


# ---------------------------------------------------------------------------
# model


@dataclass(frozen=True)
class ModelCard(Record):
    """``model.json``: architecture, hyper-parameters, data, selection and curve of a D-Net."""

    SCHEMA: ClassVar[str] = "record.model"

    schema_version: str
    tool: str
    tool_version: str
    architecture: JSONObject
    hyper_parameters: JSONObject
    seed: int
    dataset: JSONObject
    selected_epoch: int
    validation: dict[str, float]
    training_seconds: float
    weights_sha256: str
    curve: list[dict[str, float]]
    evaluation: JSONObject | None = None
    """How ``evaluate`` runs this model unless told otherwise (e.g. ``gyro_bias``)."""
    engine: JSONObject | None = None
    """How it was trained when not in this process (Ray Train: kind, workers, backend)."""
    numerics: JSONObject | None = None
    """The numerical path it was trained on (pinned or native, the kernels in force, the
    CPU model: :class:`morpinet_data.model.numerics.NumericsState`)."""

    def to_dict(self) -> JSONObject:
        """The document; ``evaluation``, ``engine`` and ``numerics`` only when set."""
        doc = super().to_dict()
        for key in ("evaluation", "engine", "numerics"):
            if doc.get(key) is None:
                doc.pop(key, None)
        return doc


@dataclass(frozen=True)
class Checkpoint(Record):
    """What ``train`` records beside each epoch's checkpoint (``checkpoint.json``).

    ``config_sha256`` ties the checkpoint to its training configuration and dataset:
    ``--resume`` refuses a checkpoint of another run.
    """

    SCHEMA: ClassVar[str] = "record.checkpoint"

    schema_version: str
    epochs_done: int
    epochs_total: int
    config_sha256: str
    dataset_json_sha256: str
    checkpoint_sha256: str


# ---------------------------------------------------------------------------
# metrics


@dataclass(frozen=True)
class Metrics(Record):
    """``metrics.json``: every method's errors per recording, trajectory and overall (m)."""

    SCHEMA: ClassVar[str] = "record.metrics"

    schema_version: str
    tool: str
    tool_version: str
    pipeline: JSONObject
    model: JSONObject
    config: JSONObject
    morpi_gain: JSONObject
    recordings: dict[str, JSONObject]
    trajectories: dict[str, JSONObject]
    overall: dict[str, JSONObject]
    straight: JSONObject
    reference: JSONObject
    seconds: float
    dataset: JSONObject | None = None
    gyro_bias_rps: JSONObject | None = None
    """Per-IMU gyro z bias (rad/s) removed before the heading filter, and its source."""
    protocols: JSONObject | None = None
    """MoRPINet, MoRPI and D-Net overall under both protocols (``honest``, ``publisher``)."""

    def prmse_m(self, method: str) -> float | None:
        """The overall PRMSE of ``method`` (m), if evaluated."""
        v = self.overall.get(method, {}).get("prmse_m")
        return float(v) if isinstance(v, int | float) else None
