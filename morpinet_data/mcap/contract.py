"""What the raw and synced MCAP contracts share: version, schema names, the ``recording``
metadata record, the chunks' compression level and the contract check on reading.

The JSON Schemas and the ``.msg`` definitions in ``morpinet_data/schemas/`` (package
data, read with :mod:`importlib.resources`; the checkout's top-level ``schemas`` links
there) are embedded in the files and are the single source of truth for message fields.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import numpy.typing as npt

from morpinet_data import __version__
from morpinet_data.core.arrow import binary_from_offsets
from morpinet_data.errors import InputFormatError
from morpinet_data.mcap.cdr import FlatMessage, encode_flat
from morpinet_data.mcap.names import IMU_TOPIC_PREFIX
from morpinet_data.mcap.payloads import PayloadArray
from morpinet_data.mcap.reader import McapContents, read_mcap

__all__ = [
    "CONTRACT_VERSION",
    "MCAP_ZSTD_LEVEL",
    "SCHEMA_DIR",
    "SCHEMA_LOCATION_FIX",
    "SCHEMA_NAMES",
    "SCHEMA_RAW_IMU",
    "SCHEMA_RAW_IMU_ROS2",
    "SCHEMA_RTK_NED",
    "SCHEMA_RTK_STATUS",
    "SCHEMA_SYNCED_IMU",
    "cdr_payloads",
    "open_contract",
    "recording_meta",
]

CONTRACT_VERSION = "2"  # 2: /imu/<ID> in CDR (1: JSON; still read)
# Package data: morpinet_data/schemas/*.json (in the wheel; the checkout's schemas/ links here).
SCHEMA_DIR = Path(str(resources.files("morpinet_data").joinpath("schemas")))
SCHEMA_RAW_IMU = "morpinet.RawImu"  # the JSON raw IMU messages (an export with a text column)
# The raw IMU messages of a numeric export: a flat ROS 2 type of its columns, in CDR.
SCHEMA_RAW_IMU_ROS2 = "morpinet_msgs/msg/RawImu"
# The synced IMU stream is a flat ROS 2 message in CDR (morpinet_data.mcap.cdr): 60 bytes a
# sample, encoded and decoded as one numpy array (the JSON of v1 cost most of the import).
SCHEMA_SYNCED_IMU = "morpinet_msgs/msg/SyncedImu"
# The raw and synced files' chunk compression: most of their bytes are the IMU channels'
# float64 values, which zstd barely shrinks (level 1: 0.68 of the chunk bytes on r); fast
# level -3 writes them in about half the CPU for 12-19% larger files (synced r 0.76; paired
# runs of the paper's windows process, median 0.92x the wall time; ingest of g_4 best of 9,
# 3 pairs: 68-71 -> 72-84 MB/s, its raw MCAP 1.61 -> 1.92 MB).
MCAP_ZSTD_LEVEL = -3
SCHEMA_LOCATION_FIX = "foxglove.LocationFix"
SCHEMA_RTK_STATUS = "morpinet.RtkStatus"
SCHEMA_RTK_NED = "morpinet.RtkNed"
SCHEMA_NAMES = (  # the JSON Schemas of the contracts' channels
    SCHEMA_RAW_IMU,
    SCHEMA_LOCATION_FIX,
    SCHEMA_RTK_STATUS,
    SCHEMA_RTK_NED,
)


def recording_meta(
    name: str,
    contract: str,
    imu_ids: Sequence[str],
    sources: Sequence[Mapping[str, object]],
    units: Mapping[str, str],
    frames: Mapping[str, str],
    time_base: str,
    **extra: object,
) -> dict[str, str]:
    """The ``recording`` metadata record; ``sources``: the :func:`~morpinet_data.core.digest.file_record` of each input."""
    meta = {
        "name": name,
        "contract": contract,
        "imu_ids": json.dumps(list(imu_ids)),
        "source_files": json.dumps([dict(r) for r in sources]),
        "units": json.dumps(dict(units)),
        "frames": json.dumps(dict(frames)),
        "time_base": time_base,
        "tool": "morpinet-data",
        "tool_version": __version__,
        "schema_version": CONTRACT_VERSION,
    }
    for k, v in extra.items():
        meta[k] = v if isinstance(v, str) else json.dumps(v)
    return meta


def cdr_payloads(msg: FlatMessage, columns: Mapping[str, npt.ArrayLike]) -> PayloadArray:
    """``columns`` (field -> (N,) values) as N CDR messages of ``msg``, for a channel."""
    data = encode_flat(msg, columns)
    offsets = np.arange(0, data.size + 1, msg.dtype.itemsize, dtype=np.int64)
    return PayloadArray(binary_from_offsets(offsets, data))


def open_contract(
    path: Path, contract: str, what: str, check_data: bool = True
) -> tuple[McapContents, dict[str, str], list[str]]:
    """Summary, ``recording`` record and IMU topics of an MCAP of the given contract
    (``check_data``: as :func:`~morpinet_data.mcap.reader.read_mcap`)."""
    contents = read_mcap(path, check_data=check_data)
    rec = contents.metadata.get("recording", {})
    if rec.get("contract") != contract:
        raise InputFormatError(
            path, None, f"not {what} (recording.contract={rec.get('contract')!r})"
        )
    return contents, rec, sorted(t for t in contents.topics if t.startswith(IMU_TOPIC_PREFIX))
