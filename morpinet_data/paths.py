"""The build tree: every path under ``BUILD`` is spelled here, and only here.

::

    BUILD/
      mcap/raw/<rec>.mcap                   ingest
      mcap/synced/<rec>.mcap                sync
      mcap/synced/published/<rec>.mcap      import-published
      reports/sync/<rec>.json, .png         sync --report / --plot
      pipelines/<name>.mk                   plan (the Makefile includes it)
      pipelines/<name>.dataset.sha256       plan --stamps
      pipelines/<name>.training.sha256
      datasets/<name>/windows/<rec>.parquet windows
      datasets/<name>/dataset.json, README.md
      models/<name>/weights.pt, model.json, curve.csv, curve.png, dnet.onnx,
                    checkpoint.pt, checkpoint.json (while training)
      reports/<name>/metrics.json, report.md, <rec>.png
      bench/bench.json                      make bench

``BuildLayout(Path("$(BUILD)"))`` gives the same paths as make variables, for the
rules :mod:`morpinet_data.dataset.plan` generates. ``<rec>`` is a recording's slug (its
name with ``/`` replaced by ``_``: ``morpi_train/j`` -> ``morpi_train_j``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "CHECKPOINT",
    "CHECKPOINT_META",
    "CURVE_CSV",
    "CURVE_PNG",
    "DATASET_CARD",
    "DATASET_README",
    "METRICS",
    "MODEL_CARD",
    "ONNX",
    "REPORT_MD",
    "WEIGHTS",
    "WINDOWS_DIR",
    "BuildLayout",
    "slug",
    "windows_file",
]

# Files inside a dataset folder
DATASET_CARD = "dataset.json"
DATASET_README = "README.md"
WINDOWS_DIR = "windows"
# Files inside a model folder
WEIGHTS = "weights.pt"
MODEL_CARD = "model.json"
CURVE_CSV = "curve.csv"
CURVE_PNG = "curve.png"
ONNX = "dnet.onnx"
CHECKPOINT = "checkpoint.pt"
CHECKPOINT_META = "checkpoint.json"
# Files inside a report folder
METRICS = "metrics.json"
REPORT_MD = "report.md"


def slug(recording: str) -> str:
    """A recording name as a file stem (``morpi_train/j`` -> ``morpi_train_j``)."""
    return recording.replace("/", "_")


@dataclass(frozen=True)
class BuildLayout:
    """Paths under one build root (``build`` by default; ``$(BUILD)`` in make rules)."""

    root: Path = Path("build")

    # --- MCAP -------------------------------------------------------------------
    @property
    def raw_dir(self) -> Path:
        """Raw MCAPs (``ingest``)."""
        return self.root / "mcap" / "raw"

    @property
    def synced_dir(self) -> Path:
        """Synced MCAPs from raw recordings (``sync``)."""
        return self.root / "mcap" / "synced"

    @property
    def published_dir(self) -> Path:
        """Synced MCAPs imported from the published arrays (``import-published``)."""
        return self.root / "mcap" / "synced" / "published"

    def raw_mcap(self, recording: str) -> Path:
        """The raw MCAP of a raw recording."""
        return self.raw_dir / f"{slug(recording)}.mcap"

    def synced_mcap(self, recording: str, published: bool) -> Path:
        """The synced MCAP of a recording (``published``: imported, else synced from raw)."""
        folder = self.published_dir if published else self.synced_dir
        return folder / f"{slug(recording)}.mcap"

    # --- sync evidence --------------------------------------------------------------
    @property
    def sync_reports_dir(self) -> Path:
        """Sync reports and plots."""
        return self.root / "reports" / "sync"

    def sync_report(self, recording: str) -> Path:
        """``sync --report`` JSON of a recording."""
        return self.sync_reports_dir / f"{slug(recording)}.json"

    def sync_plot(self, recording: str) -> Path:
        """``sync --plot`` PNG of a recording."""
        return self.sync_reports_dir / f"{slug(recording)}.png"

    # --- pipelines ----------------------------------------------------------------
    @property
    def pipelines_dir(self) -> Path:
        """Generated make fragments and the definition stamps."""
        return self.root / "pipelines"

    def plan_fragment(self, pipeline: str) -> Path:
        """The make rules of a pipeline (``plan``)."""
        return self.pipelines_dir / f"{pipeline}.mk"

    def stamp(self, pipeline: str, kind: str) -> Path:
        """``<pipeline>.<kind>.sha256`` (kind: dataset or training)."""
        return self.pipelines_dir / f"{pipeline}.{kind}.sha256"

    # --- datasets, models, reports ------------------------------------------------------
    def dataset_dir(self, pipeline: str) -> Path:
        """A pipeline's dataset folder (``windows``)."""
        return self.root / "datasets" / pipeline

    def dataset_card(self, pipeline: str) -> Path:
        """A pipeline's ``dataset.json``."""
        return self.dataset_dir(pipeline) / DATASET_CARD

    def model_dir(self, pipeline: str) -> Path:
        """A pipeline's trained model folder (``train``)."""
        return self.root / "models" / pipeline

    def report_dir(self, pipeline: str) -> Path:
        """A pipeline's evaluation report folder (``evaluate``)."""
        return self.root / "reports" / pipeline

    def metrics(self, pipeline: str) -> Path:
        """A pipeline's ``metrics.json``."""
        return self.report_dir(pipeline) / METRICS

    @property
    def bench_json(self) -> Path:
        """``make bench`` output."""
        return self.root / "bench" / "bench.json"


def windows_file(dataset_dir: Path, recording: str) -> Path:
    """The Parquet file of one recording inside a dataset folder."""
    return Path(dataset_dir) / WINDOWS_DIR / f"{slug(recording)}.parquet"
