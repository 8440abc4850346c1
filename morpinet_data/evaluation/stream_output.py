"""The streaming navigator's output: the results MCAP's channels on the reference ``mcap``
streaming writer (chunked, CRCs, summary; memory bounded by :data:`OUTPUT_CHUNK_BYTES`).

Channels: ``/tf`` (enu -> ned), ``/morpinet/<ID>/pose`` (``foxglove.PoseInFrame`` in
``ned``), ``/morpinet/<ID>/fix`` (``foxglove.LocationFix``, when the NED origin is known)
and ``/navigate/<ID>`` (``morpinet.NavWindow``, :data:`NAV_WINDOW_SCHEMA`: distance,
heading, position, latency).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from morpinet_data.mcap.foxglove import pose_in_frame, schema_bytes, yaw_quaternion_ned

if TYPE_CHECKING:
    from mcap.writer import Writer

__all__ = ["NAV_WINDOW", "NAV_WINDOW_SCHEMA", "OUTPUT_CHUNK_BYTES", "PoseStreamWriter"]

Array = npt.NDArray[np.float64]
OUTPUT_CHUNK_BYTES = 1 << 18  # the writer's chunk (and so its buffer): 256 KiB
NAV_WINDOW = "morpinet.NavWindow"
_NUM = {"type": "number"}
NAV_WINDOW_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": NAV_WINDOW,
    "description": "One streamed navigation window (0.2 s): D-Net distance, causal heading "
    "(rad, atan2(dN, dE): from East toward North), position East/North (m) about the first "
    "window's start, and the wall-clock latency of the window on the machine that ran it.",
    "type": "object",
    "properties": {
        "window": {"type": "integer", "minimum": 0},
        "start_epoch": {"type": "integer", "minimum": 0},
        "distance_m": _NUM,
        "heading_rad": _NUM,
        "east_m": _NUM,
        "north_m": _NUM,
        "latency_us": _NUM,
    },
    "required": ["window", "start_epoch", "distance_m", "heading_rad", "east_m", "north_m"],
    "additionalProperties": False,
}


class PoseStreamWriter:
    """The results channels on the streaming writer: ``/tf`` and, per IMU, pose, fix, window."""

    def __init__(self, w: Writer, ids: list[str], origin: dict[str, Any] | None) -> None:
        from morpinet_data.core.schema_files import load_schema

        fix_schema = json.dumps(load_schema("foxglove.LocationFix"), separators=(",", ":"))
        sid = {
            name: w.register_schema(name, "jsonschema", data)
            for name, data in (
                ("foxglove.FrameTransform", schema_bytes("foxglove.FrameTransform")),
                ("foxglove.PoseInFrame", schema_bytes("foxglove.PoseInFrame")),
                ("foxglove.LocationFix", fix_schema.encode()),
                (NAV_WINDOW, json.dumps(NAV_WINDOW_SCHEMA, separators=(",", ":")).encode()),
            )
        }
        self.w = w
        self.origin = origin
        self.tf = w.register_channel("/tf", "json", sid["foxglove.FrameTransform"])
        self.pose = {
            i: w.register_channel(
                f"/morpinet/{i}/pose", "json", sid["foxglove.PoseInFrame"], {"frame": "ned"}
            )
            for i in ids
        }
        self.fix = (
            {
                i: w.register_channel(f"/morpinet/{i}/fix", "json", sid["foxglove.LocationFix"])
                for i in ids
            }
            if origin is not None
            else {}
        )
        self.win = {i: w.register_channel(f"/navigate/{i}", "json", sid[NAV_WINDOW]) for i in ids}

    def add(self, channel: int, log_time: int, data: bytes) -> None:
        """One message, published at its log time."""
        self.w.add_message(channel, log_time, data, log_time)

    def position(self, i: str, log_time: int, ned_m: Array, psi: float) -> None:
        """IMU ``i``'s pose (and fix, with a geodetic origin) at NED ``ned_m`` (m), heading ``psi``."""
        from morpinet_data.evaluation.results_mcap import location_fixes

        q = yaw_quaternion_ned(np.array([psi]))[0]
        self.add(self.pose[i], log_time, pose_in_frame(log_time, np.array([*ned_m[:2], 0.0]), q))
        if self.origin is not None:
            fix = location_fixes(
                np.array([log_time]), ned_m[None], self.origin, f"morpinet/{i}", None
            )
            self.add(self.fix[i], log_time, fix[0])
