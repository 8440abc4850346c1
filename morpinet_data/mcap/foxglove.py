"""Foxglove well-known schemas the results files use, and their JSON messages.

The schemas embedded in the files are the fields of the official Foxglove JSON
Schemas (github.com/foxglove/foxglove-sdk ``schemas/jsonschema``, MIT) that the
project writes; the tests validate every message against the official files
vendored in ``tests/foxglove_schemas``. Foxglove recognises a well-known schema
by its name (``foxglove.PoseInFrame``), so the 3D, Map and Plot panels draw them.

Frames: ``ned`` (x north, y east, z down, metres, about a recording's NED origin)
is the child of ``enu`` (x east, y north, z up); a 3D panel with display frame
``enu`` shows the tracks the right way up. Headings follow the project's GT
convention (``atan2(dN, dE)``, from East toward North) and become a rotation
about ``ned``'s z (down) axis by the yaw ``pi/2 - heading``.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "ENU_FROM_NED",
    "FRAME_ENU",
    "FRAME_NED",
    "SCHEMAS",
    "frame_transform",
    "pose_in_frame",
    "pose_payloads",
    "poses_in_frame",
    "schema_bytes",
    "timestamp",
    "yaw_quaternion_ned",
]

FRAME_NED = "ned"
FRAME_ENU = "enu"
# Rotation of the ned frame in enu: 180 degrees about (1, 1, 0)/sqrt(2) (x, y, z, w).
ENU_FROM_NED = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "description": "Timestamp",
}


def _xyz(title: str, names: str = "xyz") -> dict[str, Any]:
    return {
        "title": title,
        "type": "object",
        "properties": {a: {"type": "number"} for a in names},
        "required": list(names),
    }


_POSE = {
    "title": "foxglove.Pose",
    "type": "object",
    "properties": {
        "position": _xyz("foxglove.Vector3"),
        "orientation": _xyz("foxglove.Quaternion", "xyzw"),
    },
    "required": ["position", "orientation"],
}
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
        "required": ["timestamp", "frame_id", "pose"],
    },
    "foxglove.PosesInFrame": {
        "title": "foxglove.PosesInFrame",
        "description": "An array of timestamped poses for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "poses": {"type": "array", "items": _POSE},
        },
        "required": ["timestamp", "frame_id", "poses"],
    },
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform",
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": _xyz("foxglove.Vector3"),
            "rotation": _xyz("foxglove.Quaternion", "xyzw"),
        },
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
    },
}


def schema_bytes(name: str) -> bytes:
    """The JSON Schema of a well-known type as stored in the files."""
    return json.dumps(SCHEMAS[name], separators=(",", ":")).encode()


def timestamp(t_ns: int) -> dict[str, int]:
    """``{"sec", "nsec"}`` of a non-negative ns time."""
    return {"sec": int(t_ns) // 1_000_000_000, "nsec": int(t_ns) % 1_000_000_000}


def yaw_quaternion_ned(heading_rad: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(N, 4) x, y, z, w: rotation about ned's z (down) by ``pi/2 - heading`` (heading from East toward North)."""
    yaw = np.pi / 2 - np.asarray(heading_rad, dtype=np.float64)
    z, w = np.sin(yaw / 2), np.cos(yaw / 2)
    return np.column_stack([np.zeros_like(z), np.zeros_like(z), z, w])


def _pose(ned: npt.NDArray[np.float64], q: npt.NDArray[np.float64]) -> dict[str, Any]:
    n, e, d = ned
    return {
        "position": {"x": float(n), "y": float(e), "z": float(d)},
        "orientation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])},
    }


def pose_in_frame(t_ns: int, ned_m: npt.NDArray[np.float64], q: npt.NDArray[np.float64]) -> bytes:
    """One ``foxglove.PoseInFrame`` in ``ned``: position (north, east, down) m, quaternion x, y, z, w."""
    msg = {"timestamp": timestamp(t_ns), "frame_id": FRAME_NED, "pose": _pose(ned_m, q)}
    return json.dumps(msg, separators=(",", ":")).encode()


def poses_in_frame(t_ns: int, ned_m: npt.NDArray[np.float64], q: npt.NDArray[np.float64]) -> bytes:
    """One ``foxglove.PosesInFrame`` in ``ned``: (N, 3) positions and (N, 4) quaternions."""
    poses = [_pose(p, qq) for p, qq in zip(ned_m, q, strict=True)]
    msg = {"timestamp": timestamp(t_ns), "frame_id": FRAME_NED, "poses": poses}
    return json.dumps(msg, separators=(",", ":")).encode()


def frame_transform(t_ns: int) -> bytes:
    """The ``enu`` -> ``ned`` ``foxglove.FrameTransform`` (same origin)."""
    x, y, z, w = ENU_FROM_NED
    msg = {
        "timestamp": timestamp(t_ns),
        "parent_frame_id": FRAME_ENU,
        "child_frame_id": FRAME_NED,
        "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
        "rotation": {"x": x, "y": y, "z": z, "w": w},
    }
    return json.dumps(msg, separators=(",", ":")).encode()


def pose_payloads(
    t_ns: npt.NDArray[np.int64], ned_m: npt.NDArray[np.float64], q: npt.NDArray[np.float64]
) -> list[bytes]:
    """``foxglove.PoseInFrame`` messages in ``ned``, built column-wise (one per row).

    Args:
        t_ns: (N,) timestamps, ns (non-negative).
        ned_m: (N, 3) north, east, down, m.
        q: (N, 4) quaternions x, y, z, w.
    """
    import polars as pl

    t = np.asarray(t_ns, np.int64)
    cols = {
        "sec": t // 1_000_000_000,
        "nsec": t % 1_000_000_000,
        **{f"p{a}": np.asarray(ned_m[:, i], np.float64) for i, a in enumerate("xyz")},
        **{f"q{a}": np.asarray(q[:, i], np.float64) for i, a in enumerate("xyzw")},
    }
    frame = pl.DataFrame(cols)
    if frame.height == 0:
        return []
    c = {k: pl.col(k).cast(pl.Utf8) for k in cols}
    text = frame.select(
        pl.concat_str(
            [
                pl.lit('{"timestamp":{"sec":'),
                c["sec"],
                pl.lit(',"nsec":'),
                c["nsec"],
                pl.lit(f'}},"frame_id":"{FRAME_NED}","pose":{{"position":{{"x":'),
                c["px"],
                pl.lit(',"y":'),
                c["py"],
                pl.lit(',"z":'),
                c["pz"],
                pl.lit('},"orientation":{"x":'),
                c["qx"],
                pl.lit(',"y":'),
                c["qy"],
                pl.lit(',"z":'),
                c["qz"],
                pl.lit(',"w":'),
                c["qw"],
                pl.lit("}}}"),
            ]
        ).alias("j")
    ).to_series()
    out: list[bytes] = text.cast(pl.Binary).to_list()
    return out
