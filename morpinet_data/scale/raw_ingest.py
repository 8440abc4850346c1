"""The ingest stage's writer: the readers' records -> the raw MCAP contract.

Places each IMU's device clock on UTC (``ingest.timeline``) and writes the raw contract
(:mod:`morpinet_data.mcap.raw`, which knows nothing of the readers). It sits above both
layers, as the engines that run ingest do.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from morpinet_data.core.cpus import usable_cpus
from morpinet_data.ingest.dot_csv import DotExport
from morpinet_data.ingest.rtk import RtkFixes
from morpinet_data.ingest.timeline import ImuClock, ImuTimeline, estimate_imu_timeline
from morpinet_data.mcap.raw import (
    E,
    EncodedExport,
    EncodedFixes,
    F,
    GnssFixes,
    ImuExport,
    encode_export,
    encode_fixes,
    write_raw_contract,
)

__all__ = ["imu_timeline", "write_encoded_raw_mcap", "write_raw_mcap"]


def imu_timeline(exports: Sequence[ImuExport], fixes: GnssFixes) -> dict[str, ImuTimeline]:
    """Coarse UTC offset of each IMU clock (``ingest/timeline.py``)."""
    utc = fixes.data["utc_ns"]
    clocks = [
        ImuClock(
            e.imu_id,
            int(e.data["device_time_ns"][0]) if e.data.height else 0,
            int(e.data["device_time_ns"][-1]) if e.data.height else 0,
            e.preamble,
        )
        for e in exports
    ]
    lo, hi = (int(utc[0]), int(utc[-1])) if utc.len() else (0, 0)  # sorted by utc_ns
    return estimate_imu_timeline(clocks, lo, hi)


def write_raw_mcap(
    out: Path, recording: str, exports: Sequence[DotExport], fixes: RtkFixes
) -> None:
    """Write the raw contract for one recording, atomically.

    Args:
        out: the ``.mcap`` to create.
        recording: recording name (e.g. ``g``).
        exports: parsed DOT exports, one per IMU (ids unique).
        fixes: the parsed RTK log.
    """
    # The exports' JSON, the RTK channels and the source hashes at once: polars and
    # hashlib run without the GIL.
    with ThreadPoolExecutor(max_workers=usable_cpus(len(exports) + 1)) as pool:
        imu_jobs = [pool.submit(encode_export, e) for e in exports]
        rtk_job = pool.submit(encode_fixes, fixes)
        encoded = [j.result() for j in imu_jobs]
        rtk = rtk_job.result()
    write_encoded_raw_mcap(out, recording, encoded, rtk)


def write_encoded_raw_mcap(
    out: Path,
    recording: str,
    encoded: Sequence[EncodedExport[E]],
    rtk: EncodedFixes[F],
) -> None:
    """:func:`write_raw_mcap` of exports and fixes already encoded (:func:`encode_export`,
    :func:`encode_fixes`), e.g. each in the thread that parsed it."""
    timeline = imu_timeline([e.export for e in encoded], rtk.fixes)  # one for all the IMUs
    write_raw_contract(out, recording, encoded, rtk, timeline)
