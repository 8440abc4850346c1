"""One recording's inputs for the raw MCAP, read and encoded at once.

The DOT exports and the RTK log are parsed in threads, each encoded into its messages
in the thread that parsed it (:func:`read_encoded_inputs`); a ROS 2 bag's exports and
fixes are encoded with the bag's file records (:func:`encode_bag`). What the API's
``ingest`` and ``ingest_bag`` run before :func:`~morpinet_data.scale.raw_ingest.write_encoded_raw_mcap`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from morpinet_data.core.cpus import usable_cpus
from morpinet_data.core.digest import file_record
from morpinet_data.core.paths_guard import check_distinct, need_output
from morpinet_data.errors import MorpinetError, need_file
from morpinet_data.ingest.dot_csv import DotExport, imu_id_from_path, read_dot_csv
from morpinet_data.ingest.rtk import RtkFixes, read_rtk_log
from morpinet_data.mcap.raw import EncodedExport, EncodedFixes, encode_export, encode_fixes

if TYPE_CHECKING:
    from morpinet_data.ingest.ros2 import BagRecording

__all__ = ["check_date", "check_dot_inputs", "encode_bag", "imu_specs", "read_encoded_inputs"]

Tick = Callable[[int, int, str], None]
"""``tick(done, total, text)``: the progress of the caller's steps."""


def check_date(date: str | None, path: Path) -> None:
    """``--date``, when given, is YYYY-MM-DD (the error names ``path``, the log it is for)."""
    if date is not None and not re.fullmatch(r"\d{4}-\d{2}-\d{2}", date):
        raise MorpinetError(f"--date {date!r}: expected YYYY-MM-DD", path=path)


def check_dot_inputs(
    imu: Sequence[Path | str | tuple[str | None, Path]], rtk: Path, out: Path, date: str | None
) -> list[tuple[str, Path]]:
    """``ingest``'s inputs and output checked before any file is parsed; ``(id, path)`` of
    each export (:func:`imu_specs`).

    Raises:
        MorpinetError: no export, a missing input, a bad output or ``date``, an output
            that is an input, or two exports with one id.
    """
    specs = [s if isinstance(s, tuple) else (None, Path(s)) for s in imu]
    if not specs:
        raise MorpinetError("ingest needs at least one IMU export")
    for _, p in specs:
        need_file(p, "IMU export")
    need_file(Path(rtk), "RTK log")
    need_output(Path(out), ".mcap")
    check_date(date, rtk)
    check_distinct(
        [*(("the IMU export", p) for _, p in specs), ("the RTK log", rtk)], [("--out", out)]
    )
    return imu_specs(specs)


def imu_specs(specs: Sequence[tuple[str | None, Path]]) -> list[tuple[str, Path]]:
    """``(id, path)`` of each DOT export, the id given or the file stem's trailing ``_<n>``.

    Raises:
        MorpinetError: two exports have the same id (from the names: checked before
            any file is parsed).
    """
    ids = [str(i) if i is not None else imu_id_from_path(Path(p)) for i, p in specs]
    for k, (imu_id, (_, path)) in enumerate(zip(ids, specs, strict=True)):
        if imu_id in ids[:k]:
            first = specs[ids.index(imu_id)][1]
            raise MorpinetError(
                f"two exports have the same IMU id {imu_id!r} ({first} and {path}); "
                "name them as ID=PATH",
                path=path,
            )
    return [(i, Path(p)) for i, (_, p) in zip(ids, specs, strict=True)]


def read_encoded_inputs(
    specs: Sequence[tuple[str, Path]], rtk: Path, date: str | None, tick: Tick
) -> tuple[list[EncodedExport[DotExport]], EncodedFixes[RtkFixes]]:
    """Every DOT export of ``specs`` and the RTK log, parsed and encoded.

    All are read at once in threads (the parsers run in polars and numpy, without the
    GIL), each encoded into its messages in the thread that parsed it, as soon as it is
    parsed; results and the first error come in the order of the inputs, so messages
    do not depend on timing. ``tick`` gets steps ``0 .. len(specs)`` of
    ``len(specs) + 2``.
    """
    total = len(specs) + 2

    def read_export(path: Path, imu_id: str | None) -> EncodedExport[DotExport]:
        return encode_export(read_dot_csv(path, imu_id=imu_id))

    def read_fixes() -> EncodedFixes[RtkFixes]:
        return encode_fixes(read_rtk_log(Path(rtk), date=date))

    with ThreadPoolExecutor(max_workers=usable_cpus(len(specs) + 1)) as pool:
        rtk_job = pool.submit(read_fixes)
        jobs = [pool.submit(read_export, Path(p), i) for i, p in specs]
        encoded = []
        for i, ((_, path), job) in enumerate(zip(specs, jobs, strict=True)):
            tick(i, total, f"reading {Path(path).name}")
            encoded.append(job.result())
        tick(len(specs), total, f"reading {Path(rtk).name}")
        rtk_encoded = rtk_job.result()
    return encoded, rtk_encoded


def encode_bag(
    bag: Path, rec: BagRecording
) -> tuple[list[EncodedExport[DotExport]], EncodedFixes[RtkFixes]]:
    """A bag's exports and fixes encoded, each source record naming the bag, its topic
    and (the first IMU's) every file of the bag (``metadata.yaml`` of a folder too)."""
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
    return encoded, rtk
