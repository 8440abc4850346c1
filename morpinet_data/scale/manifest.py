"""Raw recordings listed in a manifest -> raw and synced MCAP (``ingest-sync``).

A manifest (YAML or JSON) lists raw recordings: the
DOT exports of each IMU and the RTK log, as local paths (relative to the
manifest's folder), ``file://`` URIs or any ``pyarrow.fs`` URI (``s3://...``)::

    recordings:
      - name: g
        imu: {"4": data/sample/raw_imu_g_4.csv.gz, "5": s3://fleet/g/raw_imu_g_5.csv.gz}
        rtk: data/sample/rtk_g.nmea.gz
        date: 2024-03-01          # optional: NMEA logs with GGA only

One recording is one task (:func:`ingest_sync_stage`, an
:class:`~morpinet_data.scale.engine.Job` stage): ingest (the same readers and writer as
``ingest``), then sync (the same defaults as ``sync``), writing under ``OUT``
(a folder or a URI): ``raw/<name>.mcap``, ``synced/<name>.mcap`` and
``sync/<name>.json`` (the sync report). The engine fetches and publishes the files.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from morpinet_data.errors import PipelineError
from morpinet_data.scale.engine import Engine, Job, is_uri, join_uri, run_job

__all__ = ["ManifestRecording", "ingest_sync_manifest", "ingest_sync_stage", "load_manifest"]

_KEYS = {"name", "imu", "rtk", "date"}


@dataclass(frozen=True)
class ManifestRecording:
    """One raw recording of a manifest: IMU id -> export path/URI, RTK log path/URI."""

    name: str
    imu: dict[str, str]
    rtk: str
    date: str | None = None

    @property
    def slug(self) -> str:
        """File-name form of the name."""
        return self.name.replace("/", "_")


def _place(text: str, base: Path) -> str:
    return text if is_uri(text) or Path(text).is_absolute() else str((base / text).resolve())


def load_manifest(path: Path) -> list[ManifestRecording]:
    """Read and check a manifest; every problem is reported at once.

    Raises:
        PipelineError: not a mapping with ``recordings``, unknown keys, a
            duplicate name, no IMU, a bad date, or a local file that does not exist.
    """
    from morpinet_data.dataset.pipeline import read_yaml_document

    path = Path(path)
    _, doc, _, problems = read_yaml_document(path)  # problems: keys given twice
    if not isinstance(doc, dict) or not isinstance(doc.get("recordings"), list):
        raise PipelineError(path, ["expected a mapping with a 'recordings' list"])
    out: list[ManifestRecording] = []
    seen: set[str] = set()
    for i, r in enumerate(doc["recordings"]):
        where = f"recordings[{i}]"
        if not isinstance(r, dict):
            problems.append(f"{where}: expected a mapping")
            continue
        bad = sorted(set(r) - _KEYS)
        if bad:
            problems.append(f"{where}: unknown key(s) {', '.join(bad)}")
        name = str(r.get("name", ""))
        if not re.fullmatch(r"[A-Za-z0-9_./-]+", name):
            problems.append(f"{where}: name {name!r}: expected letters, digits, _ . / -")
        elif name in seen:
            problems.append(f"{where}: duplicate name {name!r}")
        seen.add(name)
        imu = r.get("imu")
        if not isinstance(imu, dict) or not imu:
            problems.append(f"{where}: imu: expected a mapping of IMU id -> file")
            imu = {}
        rtk = r.get("rtk")
        if not isinstance(rtk, str):
            problems.append(f"{where}: rtk: expected a file")
            rtk = ""
        date = r.get("date")
        if date is not None and not re.fullmatch(r"\d{4}-\d{2}-\d{2}", str(date)):
            problems.append(f"{where}: date {date!r}: expected YYYY-MM-DD")
        files = {str(k): _place(str(v), path.parent) for k, v in imu.items()}
        rtk_file = _place(rtk, path.parent) if rtk else ""
        for f in [*files.values(), rtk_file]:
            if f and not is_uri(f) and not Path(f).is_file():
                problems.append(f"{where}: {f}: file not found")
        out.append(ManifestRecording(name, files, rtk_file, None if date is None else str(date)))
    if problems:
        raise PipelineError(path, problems)
    return out


def ingest_sync_stage(rec: ManifestRecording, paths: Any) -> dict[str, Any]:
    """Ingest then sync one recording (a :class:`~morpinet_data.scale.engine.Job` stage).

    ``paths``: local ``imu:<id>`` and ``rtk`` inputs, ``raw``, ``synced`` and
    ``report`` outputs. Returns the recording's clock summary (offset s,
    correlation, confidence per IMU) and sizes.
    """
    from morpinet_data.core.atomic import atomic_output
    from morpinet_data.ingest import read_dot_csv, read_rtk_log
    from morpinet_data.mcap.contracts import read_raw, write_raw_mcap
    from morpinet_data.sync.align import SyncConfig, synchronize, write_sync_result

    exports = [read_dot_csv(paths[f"imu:{i}"], imu_id=i) for i in rec.imu]
    fixes = read_rtk_log(paths["rtk"], date=rec.date)
    write_raw_mcap(paths["raw"], rec.name, exports, fixes)
    raw = read_raw(paths["raw"])
    result = synchronize(raw, SyncConfig())
    write_sync_result(paths["synced"], raw, result)
    with atomic_output(paths["report"]) as f:
        f.write((json.dumps(result.report, indent=2) + "\n").encode())
    return {
        "name": rec.name,
        "raw_bytes": paths["raw"].stat().st_size,
        "synced_bytes": paths["synced"].stat().st_size,
        "clocks": {
            i: {
                "offset_s": c.offset_ns / 1e9,
                "correlation": c.correlation,
                "confidence": c.confidence,
                "method": c.method,
            }
            for i, c in result.clocks.items()
        },
    }


def ingest_sync_jobs(
    recs: list[ManifestRecording], out: str | Path
) -> list[Job[ManifestRecording]]:
    """One :class:`Job` per recording, outputs under ``out`` (path or URI)."""
    base = str(out) if is_uri(out) else str(Path(out).absolute())
    return [
        Job(
            args=r,
            inputs={**{f"imu:{i}": p for i, p in r.imu.items()}, "rtk": r.rtk},
            outputs={
                "raw": join_uri(base, "raw", f"{r.slug}.mcap"),
                "synced": join_uri(base, "synced", f"{r.slug}.mcap"),
                "report": join_uri(base, "sync", f"{r.slug}.json"),
            },
        )
        for r in recs
    ]


def ingest_sync_manifest(
    recs: list[ManifestRecording],
    out: str | Path,
    engine: Engine,
    progress: Any = None,
) -> list[dict[str, Any]]:
    """Ingest and sync every recording of a manifest on ``engine`` (see the module docstring)."""
    return engine.map(partial(run_job, ingest_sync_stage), ingest_sync_jobs(recs, out), progress)
