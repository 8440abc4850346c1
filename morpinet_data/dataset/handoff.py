"""Hand-off of the arrays an import just wrote into a synced MCAP to the windows stage.

The import writes each synced MCAP and, in the same pass, ``<stem>.arrays``
beside it: the exact arrays its messages encode (what :func:`read_synced` would
decode from them) plus the sha256 of the MCAP file it wrote. The windows stage
hashes the MCAP anyway (the dataset card lists every input's sha256); when the
hand-off names that same hash, it takes the arrays from the hand-off instead of
parsing some 1.4 M JSON messages back. The MCAP stays the stage between the two:
the hand-off is only valid for those exact MCAP bytes (any other MCAP, edited,
re-synced or written by another tool, is read through its messages), the
summary and metadata are still read from the MCAP and checked against the
hand-off's shapes, and every window names its MCAP messages by log time
(``start_ns``) and channel (``imu``).

Format (``<stem>.arrays``): one JSON header line (``format``, ``mcap_sha256`` and,
per array, dtype, shape, memory order and byte offset), then the raw arrays,
each 64-byte aligned: ``epoch_ns`` int64 (M,), ``ned_m`` float64 (M, 3),
``interpolated`` bool (M,), and per IMU id ``imu.<id>`` float64 (12 M, 6)
(accel m/s^2, gyro rad/s, body frame), ``imu_time_ns.<id>`` int64 (12 M,),
``source_index.<id>`` int64 (12 M,); the ``quality`` strings are in the header,
and so is ``crc32``: the CRC32 of the header's own JSON (without that field, as
:func:`json.dumps` writes it) followed by the data section, checked on every read, so
a damaged quality string, dtype, shape or offset is caught as a damaged array is.
Read with one ``read`` and ``numpy.frombuffer`` (no pickles, no zip).
"""

from __future__ import annotations

import json
import os
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from morpinet_data.core.atomic import atomic_output
from morpinet_data.core.digest import file_record, sha256_file
from morpinet_data.core.rates import SAMPLES_PER_EPOCH
from morpinet_data.ingest.published import PublishedTrajectory, load_published
from morpinet_data.mcap.contract import MCAP_ZSTD_LEVEL, open_contract, recording_meta
from morpinet_data.mcap.names import IMU_TOPIC_PREFIX, TOPIC_RTK_NED
from morpinet_data.mcap.reader import McapContents
from morpinet_data.mcap.synced import (
    RTK_PERIOD_NS,
    SyncedRecording,
    imu_sample_times_ns,
    read_synced,
    synced_channels,
)
from morpinet_data.mcap.writer import write_mcap

__all__ = [
    "FORMAT",
    "PublishedArrays",
    "handoff_path",
    "import_published_job",
    "import_published_one",
    "published_arrays",
    "read_handoff",
    "synced_for_windows",
    "write_handoff",
    "write_published_handoff",
    "write_published_mcap",
]

FORMAT = "morpinet-data synced hand-off 2"  # 2: the CRC covers the header too
_ALIGN = 64


def handoff_path(mcap: Path) -> Path:
    """The hand-off file of a synced MCAP: ``<dir>/<stem>.arrays``."""
    mcap = Path(mcap)
    return mcap.with_name(f"{mcap.stem}.arrays")


def write_handoff(
    mcap: Path,
    epoch_ns: npt.NDArray[np.int64],
    ned_m: npt.NDArray[np.float64],
    quality: list[str],
    interpolated: npt.NDArray[np.bool_],
    imus: Mapping[
        str, tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64]]
    ],
    mcap_sha256: str | None = None,
) -> SyncedRecording | None:
    """Write the hand-off of ``mcap`` (already written) atomically.

    Args:
        mcap: the synced MCAP these arrays were just written to.
        epoch_ns, ned_m, quality, interpolated: the ``/rtk/ned`` channel.
        imus: IMU id -> (log times ns, packet_counter, (12 M, 6) values), the
            ``/imu/<id>`` channels exactly as written.
        mcap_sha256: the MCAP's sha256 as its writer returned it (default: hash the file).

    Returns:
        what :func:`read_handoff` gives for the file just written (the same arrays,
        in the same layout), from memory: a caller that windows next reads nothing back.
    """
    arrays: dict[str, npt.NDArray[Any]] = {
        "epoch_ns": np.asarray(epoch_ns, np.int64),
        # Column-major, as read_synced returns them: the same layout gives the
        # same float sums downstream (dataset statistics), bit for bit.
        "ned_m": np.asfortranarray(ned_m, np.float64),
        "interpolated": np.asarray(interpolated, bool),
    }
    for imu_id, (t_ns, index, values) in imus.items():
        arrays[f"imu.{imu_id}"] = np.asfortranarray(values, np.float64)
        arrays[f"imu_time_ns.{imu_id}"] = np.asarray(t_ns, np.int64)
        arrays[f"source_index.{imu_id}"] = np.asarray(index, np.int64)
    layout: dict[str, dict[str, Any]] = {}
    offset = 0
    for name, a in arrays.items():
        offset = -(-offset // _ALIGN) * _ALIGN
        order = "F" if a.ndim > 1 and a.flags.f_contiguous and not a.flags.c_contiguous else "C"
        layout[name] = {
            "dtype": a.dtype.str,
            "shape": list(a.shape),
            "order": order,
            "offset": offset,
        }
        offset += a.nbytes
    # The body: each array's bytes in its order at its offset, zeros between; written
    # from the arrays themselves (no copy of the body), its CRC taken on the way.
    pieces: list[memoryview] = []
    at = 0
    for name, a in arrays.items():
        start = layout[name]["offset"]
        if start > at:
            pieces.append(memoryview(bytes(start - at)))
        c = a.T if layout[name]["order"] == "F" else a  # C-contiguous: its bytes in order
        pieces.append(memoryview(np.ascontiguousarray(c).reshape(-1).view(np.uint8).data))
        at = start + a.nbytes
    header: dict[str, Any] = {
        "format": FORMAT,
        "mcap_sha256": mcap_sha256 if mcap_sha256 is not None else sha256_file(mcap),
        "quality": [str(q) for q in quality],
        "arrays": layout,
    }
    crc = zlib.crc32(_header_text(header))
    for piece in pieces:
        crc = zlib.crc32(piece, crc)
    head = _header_text({**header, "crc32": crc}) + b"\n"
    base = -(-len(head) // _ALIGN) * _ALIGN
    with atomic_output(handoff_path(mcap)) as f:
        f.write(head.ljust(base, b" "))
        for piece in pieces:
            f.write(piece)
    # The MCAP was just written by this process: its data section needs no CRC pass.
    contract = open_contract(mcap, "synced", "a synced MCAP", check_data=False)
    return _synced_from(mcap, contract, arrays, quality)


def synced_for_windows(mcap: Path) -> tuple[SyncedRecording, str]:
    """The synced recording of ``mcap`` and the MCAP's sha256, via its hand-off when valid."""
    digest = sha256_file(mcap)  # the card lists it; the hand-off must name it
    return read_handoff(mcap, digest) or read_synced(mcap), digest


def write_published_handoff(
    mcap: Path,
    traj: PublishedTrajectory,
    arrays: PublishedArrays | None = None,
    mcap_sha256: str | None = None,
) -> SyncedRecording | None:
    """The hand-off of a published import (:func:`write_published_mcap` just wrote ``mcap``).

    ``arrays`` and ``mcap_sha256``: what the import used and its writer returned
    (default: recomputed from ``traj`` and the file). Returns what
    :func:`write_handoff` returns.
    """
    epoch_ns, imus = arrays if arrays is not None else published_arrays(traj)
    m = epoch_ns.size
    return write_handoff(
        mcap,
        epoch_ns,
        traj.ned_m,
        ["unknown"] * m,
        np.zeros(m, bool),
        {i: (imu_sample_times_ns(v.shape[0], epoch_ns), c, v) for i, (c, v) in imus.items()},
        mcap_sha256,
    )


def read_handoff(mcap: Path, mcap_sha256: str) -> SyncedRecording | None:
    """The synced recording of ``mcap`` from its hand-off, or None when it has none.

    None (read the MCAP's messages instead) unless the hand-off exists, is of this
    format, names ``mcap_sha256`` (the hash of the MCAP as it is now), and agrees
    with the MCAP's summary: the same IMU channels, each with exactly 12 samples
    per ``/rtk/ned`` epoch and the message counts the summary states.

    Raises:
        InputFormatError: a valid hand-off names an MCAP that is not a synced MCAP.
    """
    mcap = Path(mcap)
    path = handoff_path(mcap)
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as f:  # into a bytearray: the arrays come out writable
            blob = bytearray(os.fstat(f.fileno()).st_size)
            if f.readinto(blob) != len(blob):
                return None
        end = blob.index(b"\n")
        header = json.loads(blob[:end])
        if header.get("format") != FORMAT or header.get("mcap_sha256") != mcap_sha256:
            return None
        base = -(-(end + 1) // _ALIGN) * _ALIGN
        want = header.pop("crc32")
        if zlib.crc32(memoryview(blob)[base:], zlib.crc32(_header_text(header))) != want:
            return None  # damaged (truncated, overwritten): read the MCAP instead
        data: dict[str, npt.NDArray[Any]] = {}
        for name, spec in header["arrays"].items():
            dtype = np.dtype(spec["dtype"])
            shape = tuple(int(n) for n in spec["shape"])
            count = int(np.prod(shape))
            flat = np.frombuffer(blob, dtype, count, base + int(spec["offset"]))
            data[name] = flat.reshape(shape, order=spec["order"])
        quality = [str(q) for q in header["quality"]]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None  # not a hand-off this reader can trust: read the MCAP instead
    # The MCAP's bytes are the ones its writer hashed (mcap_sha256): its data section
    # needs no CRC pass.
    contract = open_contract(mcap, "synced", "a synced MCAP", check_data=False)
    return _synced_from(mcap, contract, data, quality)


def _header_text(header: Mapping[str, Any]) -> bytes:
    """The header as the writer writes it (the CRC is taken over these bytes)."""
    return json.dumps(header, separators=(",", ":")).encode()


def _synced_from(
    mcap: Path,
    contract: tuple[McapContents, dict[str, str], list[str]],
    data: Mapping[str, npt.NDArray[Any]],
    quality: list[str],
) -> SyncedRecording | None:
    """The synced recording of hand-off arrays, or None unless they agree with the
    MCAP's summary (``contract``: what ``open_contract`` read of it)."""
    contents, rec, imu_topics = contract
    if len(quality) != data["epoch_ns"].shape[0]:
        return None
    ids = [t[len(IMU_TOPIC_PREFIX) :] for t in imu_topics]
    m = data["epoch_ns"].shape[0]
    if sorted(k[4:] for k in data if k.startswith("imu.")) != sorted(ids):
        return None
    if TOPIC_RTK_NED not in contents.topics or contents.topics[TOPIC_RTK_NED][2] != m:
        return None
    for imu_id, topic in zip(ids, imu_topics, strict=True):
        n = contents.topics[topic][2]
        shapes = (
            data[f"imu.{imu_id}"].shape,
            data[f"imu_time_ns.{imu_id}"].shape,
            data[f"source_index.{imu_id}"].shape,
        )
        if n != SAMPLES_PER_EPOCH * m or shapes != ((n, 6), (n,), (n,)):
            return None
    return SyncedRecording(
        name=rec.get("name", mcap.stem),
        epoch_ns=data["epoch_ns"],
        ned_m=data["ned_m"],
        quality=quality,
        interpolated=data["interpolated"],
        imu={i: data[f"imu.{i}"] for i in ids},
        imu_time_ns={i: data[f"imu_time_ns.{i}"] for i in ids},
        source_index={i: data[f"source_index.{i}"] for i in ids},
        metadata=contents.metadata,
    )


# ---------------------------------------------------------------------------
# The published import: the synced MCAP and its hand-off in one pass


# Epoch times (ns) and, per IMU id, (packet_counter, (12 M, 6) body values) of a published import.
PublishedArrays = tuple[
    npt.NDArray[np.int64], dict[str, tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]]
]


def published_arrays(traj: PublishedTrajectory) -> PublishedArrays:
    """Epoch times (ns) and, per IMU, (packet_counter, body values) of a published import.

    Time base: 0 ns at the first epoch, 100 ms per epoch. Accel copied, gyro
    deg/s -> rad/s; ``packet_counter`` is the row of the source ``.npy``. The values
    are column-major (each channel contiguous), the layout of the messages' columns
    and of the hand-off: neither copies them again.
    """
    epoch_ns = np.arange(traj.ned_m.shape[0], dtype=np.int64) * RTK_PERIOD_NS
    imus = {
        i: (np.arange(a.shape[0], dtype=np.int64), _body_values(a)) for i, a in traj.imu.items()
    }
    return epoch_ns, imus


def _body_values(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(N, 6) published accel (m/s^2) and gyro (deg/s) -> accel and gyro (rad/s), column-major."""
    out = np.empty(a.shape, np.float64, order="F")
    out[:, :3] = a[:, :3]
    np.deg2rad(a[:, 3:], out=out[:, 3:])
    return out


def write_published_mcap(
    out: Path,
    traj: PublishedTrajectory,
    arrays: PublishedArrays | None = None,
    compress_threads: int | None = None,
) -> str:
    """Write one published trajectory in the synced contract, atomically
    (``compress_threads``: as :func:`~morpinet_data.mcap.writer.write_mcap`).

    Time base: 0 ns at the first epoch, 100 ms per epoch. Accel is copied
    unchanged, gyro converted deg/s -> rad/s (``np.deg2rad``), nothing else.
    ``packet_counter`` is the row of the source ``.npy``. ``arrays``: what
    :func:`published_arrays` gives for ``traj``, when the caller has it already.

    Returns:
        the written file's sha256 (hex).
    """
    epoch_ns, imus = arrays if arrays is not None else published_arrays(traj)
    channels = synced_channels(imus, epoch_ns, traj.ned_m, "unknown")
    meta = recording_meta(
        traj.name.replace("/", "_"),
        "synced",
        list(traj.imu),
        [file_record(p) for p in traj.files],
        units={"accel": "m/s^2", "gyro": "rad/s", "ned": "m", "time": "ns"},
        frames={"imu": "body: x forward, y right, z down", "rtk": "local NED (north, east, down)"},
        time_base="published epochs: 0 ns at the first epoch, 100 ms per epoch, 12 IMU samples each",
        ned_origin={
            "kind": "first published epoch",
            "epoch": 0,
            "note": "the publisher's origin; its geodetic position was not published",
        },
        source="public MoRPINet dataset (published synced arrays)",
        trajectory=traj.name,
    )
    report = {
        "published": json.dumps(
            {
                "epochs": int(traj.ned_m.shape[0]),
                "imu_samples": {i: int(a.shape[0]) for i, a in traj.imu.items()},
                "changes": "gyro deg/s -> rad/s; nothing else",
            }
        )
    }
    return write_mcap(
        out,
        channels,
        [("recording", meta), ("ingest_report", report)],
        compress_threads=compress_threads,
        zstd_level=MCAP_ZSTD_LEVEL,
    )


def import_published_one(
    root: Path, name: str, out: Path, compress_threads: int | None = None
) -> tuple[str, SyncedRecording | None]:
    """Import published trajectory ``name`` to the synced MCAP ``out`` and its hand-off
    (``compress_threads``: as :func:`~morpinet_data.mcap.writer.write_mcap`).

    Returns:
        the MCAP's sha256 (hex), as its writer hashed it, and the synced recording
        as ``windows`` reads it from the hand-off (from memory; see
        :func:`write_handoff`).
    """
    traj = load_published(Path(root), name)
    arrays = published_arrays(traj)
    digest = write_published_mcap(Path(out), traj, arrays, compress_threads)
    return digest, write_published_handoff(Path(out), traj, arrays, digest)


def import_published_job(args: tuple[str, str, str], compress_threads: int | None = None) -> str:
    """Worker entry point: (dataset root, trajectory, output path) -> import it."""
    root, name, out = args
    import_published_one(Path(root), name, Path(out), compress_threads)
    return name
