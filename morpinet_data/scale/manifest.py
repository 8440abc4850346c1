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
(a folder or a URI): ``raw/<name>.mcap``, ``synced/<name>.mcap``,
``sync/<name>.json`` (the sync report) and ``done/<name>.json`` (the stamp: the
sha256 of the inputs' content and the tool version, and the summary), one set, all
or none. The engine fetches and publishes the files. A run started again skips the
recordings whose stamp matches (not by file existence or times); ``force`` redoes all.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import re
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from morpinet_data import __version__
from morpinet_data.errors import MorpinetError, PipelineError
from morpinet_data.scale.engine import Engine, Job, is_uri, join_uri, run_job, uri_exists

__all__ = [
    "ManifestRecording",
    "ingest_sync_manifest",
    "ingest_sync_stage",
    "input_key",
    "load_manifest",
]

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
    from morpinet_data.dataset.pipeline_yaml import read_yaml_document

    path = Path(path)
    _, doc, pos, problems = read_yaml_document(path)  # problems: keys given twice

    def at(*keys: str | int) -> str:  # "LINE:COL: " of a node, where the YAML gives it
        return "{}:{}: ".format(*pos[keys]) if keys in pos else ""

    if not isinstance(doc, dict) or not isinstance(doc.get("recordings"), list):
        raise PipelineError(path, ["expected a mapping with a 'recordings' list"])
    out: list[ManifestRecording] = []
    seen: set[str] = set()
    files_of: dict[str, tuple[int, str]] = {}  # output file name -> (entry, its name)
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
        elif name.replace("/", "_") in files_of:  # raw/<slug>.mcap, synced/..., sync/...
            j, other = files_of[name.replace("/", "_")]
            problems.append(
                f"{at('recordings', i)}{where}: name {name!r} and recordings[{j}] {other!r} "
                f"(line {pos.get(('recordings', j), ('?',))[0]}) "
                f"write one file ({name.replace('/', '_')}.mcap); expected names that map "
                "to files of their own"
            )
        seen.add(name)
        files_of.setdefault(name.replace("/", "_"), (i, name))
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
        elif isinstance(date, str):  # YAML keeps a date that is no real day as text
            try:
                dt.date.fromisoformat(date)
            except ValueError as exc:
                problems.append(
                    f"{at('recordings', i, 'date')}recordings[{i}].date: found {date!r}, "
                    f"expected a real date YYYY-MM-DD ({exc})"
                )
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
    from dataclasses import replace

    from morpinet_data.core.atomic import atomic_output, output_set
    from morpinet_data.ingest import read_dot_csv, read_rtk_log
    from morpinet_data.mcap.raw import read_raw
    from morpinet_data.scale.raw_ingest import write_raw_mcap
    from morpinet_data.sync.align import SyncConfig, synchronize, write_sync_result

    key = input_key(rec, {k: str(paths[k]) for k in [*(f"imu:{i}" for i in rec.imu), "rtk"]})
    exports = [read_dot_csv(paths[f"imu:{i}"], imu_id=i) for i in rec.imu]
    fixes = read_rtk_log(paths["rtk"], date=rec.date)
    # The outputs are one set: a failed sync leaves no raw MCAP (nor any other); the
    # stamp, last, says which inputs and version made them (a rerun skips the set).
    targets = [paths["raw"], paths["synced"], paths["report"], paths["stamp"]]
    with output_set(targets) as outs:
        write_raw_mcap(outs.path(paths["raw"]), rec.name, exports, fixes)
        raw = read_raw(outs.path(paths["raw"]))
        result = synchronize(raw, SyncConfig())
        # In place before the synced MCAP is written, which records the raw file's path
        # (taken back if a later write fails).
        outs.publish(paths["raw"])
        write_sync_result(outs.path(paths["synced"]), replace(raw, path=paths["raw"]), result)
        with atomic_output(outs.path(paths["report"])) as f:
            f.write((json.dumps(result.report, indent=2) + "\n").encode())
        summary = {
            "name": rec.name,
            "raw_bytes": paths["raw"].stat().st_size,
            "synced_bytes": outs.path(paths["synced"]).stat().st_size,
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
        with atomic_output(outs.path(paths["stamp"])) as f:
            f.write((json.dumps({"key": key, "summary": summary}, indent=2) + "\n").encode())
    return summary


def _sha256_of(uri: str) -> str:
    """sha256 of a local file or of a URI's bytes (streamed through pyarrow.fs)."""
    from pyarrow import fs

    from morpinet_data.core.digest import sha256_file

    if not is_uri(uri):
        return sha256_file(Path(uri))
    h = hashlib.sha256()
    try:
        filesystem, path = fs.FileSystem.from_uri(uri)
        with filesystem.open_input_stream(path) as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except (OSError, ValueError) as exc:
        raise MorpinetError(f"cannot read ({exc})", path=uri) from None
    return h.hexdigest()


def input_key(rec: ManifestRecording, files: dict[str, str]) -> str:
    """sha256 of what decides a recording's outputs: the tool version, the name, the
    date and the content (sha256) of every input, not the files' names or times."""
    doc = {
        "version": __version__,
        "name": rec.name,
        "date": rec.date,
        "inputs": {k: _sha256_of(v) for k, v in sorted(files.items())},
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _done_before(job: Job[ManifestRecording]) -> dict[str, Any] | None:
    """The summary of a previous run that made this recording's outputs from the same
    inputs and version (its stamp's key matches and every output is there), else None."""
    stamp = job.outputs["stamp"]
    if not uri_exists(stamp):
        return None
    from pyarrow import fs

    try:
        if is_uri(stamp):
            filesystem, path = fs.FileSystem.from_uri(stamp)
            with filesystem.open_input_stream(path) as f:
                doc = json.loads(f.read())
        else:
            doc = json.loads(Path(stamp).read_text())
    except (OSError, ValueError):
        return None  # unreadable: the recording is redone
    if not isinstance(doc, dict) or not isinstance(doc.get("summary"), dict):
        return None
    if not all(uri_exists(u) for u in job.outputs.values()):
        return None
    if doc.get("key") != input_key(job.args, dict(job.inputs)):
        return None
    return dict(doc["summary"])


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
                "stamp": join_uri(base, "done", f"{r.slug}.json"),
            },
        )
        for r in recs
    ]


def ingest_sync_manifest(
    recs: list[ManifestRecording],
    out: str | Path,
    engine: Engine,
    progress: Any = None,
    force: bool = False,
) -> list[dict[str, Any]]:
    """Ingest and sync every recording of a manifest on ``engine`` (see the module docstring).

    A recording whose outputs a previous run made from the same inputs (by content)
    and the same version is skipped (its summary has ``"skipped": True``) unless
    ``force``: a killed or failed fleet run started again does only what is left.
    """
    jobs = ingest_sync_jobs(recs, out)
    done: dict[int, dict[str, Any]] = {}
    for k, job in enumerate(jobs):
        before = None if force else _done_before(job)
        if before is not None:
            done[k] = {**before, "skipped": True}
            if progress:
                progress(done[k])
    todo = [job for k, job in enumerate(jobs) if k not in done]
    made = iter(engine.map(partial(run_job, ingest_sync_stage), todo, progress))
    return [done[k] if k in done else next(made) for k in range(len(jobs))]
