"""Evaluation results as MCAP: ground truth and every method's track, per test recording.

``evaluate`` writes ``<report dir>/<recording>.mcap`` beside ``metrics.json``, on the
synced recording's time base (UTC when synced from raw files, 0 at the first epoch
for a published import). Topics (``<imu>`` is each IMU id; ``<m>`` each method:
``morpinet``, ``morpi_a``, ``morpi_g``, ``ins_2d``, ``ins_3d``):

* ``/tf`` (``foxglove.FrameTransform``): ``enu`` -> ``ned``, once at the start;
* ``/gt/pose``, ``/<m>/<imu>/pose``, ``/morpinet_fused/pose`` (``foxglove.PoseInFrame``
  in ``ned``): the position at each window's end (epoch ``k + 2``), logged then;
  orientation: the heading (GT, or MoRPINet's filter), else the direction of travel;
* ``/gt/path``, ``/<m>/<imu>/path``, ``/morpinet_fused/path`` (``foxglove.PosesInFrame``):
  the whole track in one message at the first window's start (the 3D panel overlays them);
* ``/gt/fix``, ``/<m>/<imu>/fix``, ``/morpinet_fused/fix`` (``foxglove.LocationFix``, the
  Map panel): the same positions as WGS84, only where the NED origin is known (synced
  from raw files; a published import has no geodetic origin);
* ``/eval/<imu>`` and ``/eval/fused`` (``morpinet.EvalWindow``): per-window numbers for
  the Plot panel: D-Net and GT distance (m), heading and GT heading (rad, from East
  toward North), heading error (rad, wrapped), each method's position error (m);
* ``/imu/<imu>`` (``morpinet_msgs/msg/SyncedImu``, CDR): the IMU stream the methods used,
  copied from the synced MCAP (gyro z for the Plot panel).

Positions: horizontal, ``ned`` frame about the recording's NED origin (``z`` = 0 for
every track: the evaluation is 2D); all paths start at the first window's start.
Written with the project's MCAP writer (:func:`morpinet_data.mcap.writer.write_mcap`),
JSON messages (the IMU stream: CDR) with their schemas embedded.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import polars as pl

from morpinet_data import __version__
from morpinet_data.core.schema_files import load_schema
from morpinet_data.evaluation.tracks import RecordingTracks, WindowGrid
from morpinet_data.mcap.foxglove import (
    frame_transform,
    pose_payloads,
    poses_in_frame,
    schema_bytes,
    timestamp,
    yaw_quaternion_ned,
)
from morpinet_data.mcap.names import IMU_TOPIC_PREFIX, TOPIC_TF
from morpinet_data.mcap.payloads import json_payloads
from morpinet_data.mcap.reader import McapContents, read_mcap, read_topic_frames
from morpinet_data.mcap.synced import SYNCED_IMU_CHANNELS, synced_imu_channel
from morpinet_data.mcap.writer import ChannelStream, write_mcap

__all__ = [
    "EVAL_WINDOW_SCHEMA",
    "METHOD_TOPICS",
    "error_field",
    "location_fixes",
    "pose_channels",
    "write_results_mcap",
]

Array = npt.NDArray[np.float64]
# Method name in metrics.json -> topic stem (message paths cannot hold '-').
METHOD_TOPICS = {
    "MoRPINet": "morpinet",
    "MoRPI-A": "morpi_a",
    "MoRPI-G": "morpi_g",
    "INS-2D": "ins_2d",
    "INS-3D": "ins_3d",
}
FUSED_TOPIC = "morpinet_fused"
EVAL_WINDOW = "morpinet.EvalWindow"
_NUM = {"type": "number"}


def error_field(method: str) -> str:
    """The ``morpinet.EvalWindow`` field of a method's position error, e.g. ``morpinet_error_m``."""
    return f"{METHOD_TOPICS.get(method, method)}_error_m"


EVAL_WINDOW_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": EVAL_WINDOW,
    "description": "One evaluation window (0.2 s, RTK epochs k .. k + 2): D-Net, heading and "
    "position errors. Headings atan2(dN, dE), from East toward North, rad.",
    "type": "object",
    "properties": {
        "window": {"type": "integer", "minimum": 0},
        "start_epoch": {"type": "integer", "minimum": 0},
        "dnet_distance_m": _NUM,
        "gt_distance_m": _NUM,
        "distance_error_m": _NUM,
        "heading_rad": _NUM,
        "gt_heading_rad": _NUM,
        "heading_error_rad": _NUM,
        **{error_field(m): _NUM for m in METHOD_TOPICS},
        "fused_error_m": _NUM,
    },
    "required": ["window", "start_epoch", "gt_distance_m", "gt_heading_rad"],
    "additionalProperties": False,
}


def _json_schema(doc: dict[str, Any]) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


def _travel_heading(en_m: Array) -> Array:
    """Direction of travel (rad, from East toward North) at each point; the first repeats the second."""
    d = np.diff(np.vstack([np.zeros((1, 2)), en_m]), axis=0)
    out: Array = np.arctan2(d[:, 1], d[:, 0])
    return out


def location_fixes(
    t_ns: npt.NDArray[np.int64],
    ned_m: Array,
    origin: dict[str, Any],
    frame_id: str,
    sigma_m: float | None,
) -> list[bytes]:
    """``foxglove.LocationFix`` of NED positions about a WGS84 origin (ellipsoidal height)."""
    import pymap3d

    lat, lon, h = pymap3d.ned2geodetic(
        ned_m[:, 0],
        ned_m[:, 1],
        ned_m[:, 2],
        float(origin["latitude_deg"]),
        float(origin["longitude_deg"]),
        float(origin["height_m"]),
    )
    if sigma_m is None:  # an estimate: unknown covariance
        cov, ctype = [0.0] * 9, 0
    else:
        v = sigma_m * sigma_m
        cov, ctype = [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, 4 * v], 1
    out = []
    for i in range(t_ns.size):
        msg = {
            "timestamp": timestamp(int(t_ns[i])),
            "frame_id": frame_id,
            "latitude": float(lat[i]),
            "longitude": float(lon[i]),
            "altitude": float(h[i]),
            "position_covariance": cov,
            "position_covariance_type": ctype,
        }
        out.append(json.dumps(msg, separators=(",", ":")).encode())
    return out


def pose_channels(
    stem: str,
    t_start_ns: int,
    t_ns: npt.NDArray[np.int64],
    en_m: Array,
    heading_rad: Array | None,
    origin_ned_m: Array,
    origin: dict[str, Any] | None,
    fix_sigma_m: float | None = None,
) -> list[ChannelStream]:
    """``/<stem>/pose`` (per window), ``/<stem>/path`` (whole track) and ``/<stem>/fix``.

    Args:
        stem: topic stem, e.g. ``gt`` or ``morpinet/4``.
        t_start_ns: time of the track's start (the path message's log time).
        t_ns: (n,) log time of each position (ns).
        en_m: (n, 2) East, North (m) about the track's start.
        heading_rad: (n,) heading from East toward North, or ``None`` for the direction of travel.
        origin_ned_m: (3,) NED of the track's start about the recording's NED origin.
        origin: ``recording.ned_origin`` with WGS84 ``latitude_deg`` ... when known.
        fix_sigma_m: the LocationFix 1-sigma (m) or ``None`` (covariance unknown).
    """
    head = _travel_heading(en_m) if heading_rad is None else np.asarray(heading_rad, np.float64)
    q = yaw_quaternion_ned(head)
    ned = np.column_stack(
        [en_m[:, 1] + origin_ned_m[0], en_m[:, 0] + origin_ned_m[1], np.zeros(en_m.shape[0])]
    )
    start = np.array([[origin_ned_m[0], origin_ned_m[1], 0.0]])
    path_q = np.vstack([q[:1], q])
    topic = f"/{stem}"
    out = [
        ChannelStream(
            f"{topic}/pose",
            "foxglove.PoseInFrame",
            schema_bytes("foxglove.PoseInFrame"),
            np.asarray(t_ns, np.int64),
            pose_payloads(np.asarray(t_ns, np.int64), ned, q),
            {"frame": "ned (x north, y east, z down), m", "positions": "at each window's end"},
        ),
        ChannelStream(
            f"{topic}/path",
            "foxglove.PosesInFrame",
            schema_bytes("foxglove.PosesInFrame"),
            np.array([t_start_ns], np.int64),
            [poses_in_frame(t_start_ns, np.vstack([start, ned]), path_q)],
            {"frame": "ned (x north, y east, z down), m", "positions": "the whole track"},
        ),
    ]
    if origin is not None and "latitude_deg" in origin:
        ned_abs = ned.copy()
        ned_abs[:, 2] = origin_ned_m[2]
        out.append(
            ChannelStream(
                f"{topic}/fix",
                "foxglove.LocationFix",
                _json_schema(load_schema("foxglove.LocationFix")),
                np.asarray(t_ns, np.int64),
                location_fixes(np.asarray(t_ns), ned_abs, origin, stem, fix_sigma_m),
                {"origin": "recording.ned_origin (WGS84)", "altitude": "ellipsoidal, m"},
            )
        )
    return out


def _eval_channel(
    topic: str, t_ns: npt.NDArray[np.int64], columns: dict[str, npt.NDArray[Any]]
) -> ChannelStream:
    frame = pl.DataFrame(columns)
    return ChannelStream(
        topic,
        EVAL_WINDOW,
        _json_schema(EVAL_WINDOW_SCHEMA),
        np.asarray(t_ns, np.int64),
        json_payloads(frame),
        {"window": "0.2 s (RTK epochs k .. k + 2), logged at its end"},
    )


def _wrap(a: Array) -> Array:
    out: Array = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return out


def _imu_channels(
    synced_path: Path, contents: McapContents, imu_ids: list[str]
) -> list[ChannelStream]:
    """The synced IMU channels, re-encoded unchanged (same topics, schema and fields;
    ``contents``: the file's summary, as :func:`read_mcap` gave it)."""
    topics = [
        f"{IMU_TOPIC_PREFIX}{i}" for i in imu_ids if f"{IMU_TOPIC_PREFIX}{i}" in contents.topics
    ]
    if not topics:
        return []
    frames = read_topic_frames(synced_path, topics)
    out = []
    for t in topics:
        f = frames[t]
        out.append(
            synced_imu_channel(
                t,
                f["log_time_ns"].to_numpy(),
                f["packet_counter"].to_numpy(),
                f.select(SYNCED_IMU_CHANNELS).to_numpy(),
                contents.topics[t][1],
            )
        )
    return out


def _imu_eval_channel(imu_id: str, tracks: RecordingTracks) -> ChannelStream:
    """``/eval/<imu>``: D-Net, heading and the error of every method with a point at each
    window end (a track of its own times, as the publisher's MoRPI, has no window error)."""
    win = tracks.windows
    gt = tracks.gt
    cols = _window_columns(win)
    dn = tracks.dnet.get(imu_id)
    if dn is not None:
        _heading_columns(cols, win, dn.dist_m, dn.heading_rad)
    for method, track in tracks.methods[imu_id].items():
        if np.array_equal(track.t_ns, win.end_ns):
            pos = track.en_m
            cols[error_field(method)] = np.hypot(pos[:, 0] - gt[:, 0], pos[:, 1] - gt[:, 1])
    return _eval_channel(f"/eval/{imu_id}", win.end_ns, cols)


def _window_columns(win: WindowGrid) -> dict[str, npt.NDArray[np.float64] | npt.NDArray[np.int64]]:
    return {
        "window": np.arange(win.end_ns.size),
        "start_epoch": np.asarray(win.start_epoch, np.int64),
        "gt_distance_m": np.asarray(win.gt_dist_m, np.float64),
        "gt_heading_rad": np.asarray(win.gt_heading_rad, np.float64),
    }


def _heading_columns(
    cols: dict[str, npt.NDArray[np.float64] | npt.NDArray[np.int64]],
    win: WindowGrid,
    dist_m: Array,
    heading_rad: Array,
) -> None:
    psi = np.asarray(heading_rad, np.float64)
    cols["dnet_distance_m"] = np.asarray(dist_m, np.float64)
    cols["distance_error_m"] = cols["dnet_distance_m"] - cols["gt_distance_m"]
    cols["heading_rad"] = psi
    cols["heading_error_rad"] = _wrap(psi - np.asarray(win.gt_heading_rad, np.float64))


def _fused_channels(
    tracks: RecordingTracks, o_ned: Array, origin: dict[str, object] | None
) -> list[ChannelStream]:
    """``/morpinet_fused/*`` and ``/eval/fused`` of the all-IMU track (none without one)."""
    fused = tracks.fused
    if fused is None:
        return []
    win = tracks.windows
    pos = np.asarray(fused.path, np.float64)
    psi = np.asarray(np.mean([d.heading_rad for d in tracks.dnet.values()], axis=0), np.float64)
    out = pose_channels(FUSED_TOPIC, win.start_ns, win.end_ns, pos, psi, o_ned, origin)
    cols = _window_columns(win)
    _heading_columns(cols, win, np.mean([d.dist_m for d in tracks.dnet.values()], axis=0), psi)
    cols["fused_error_m"] = np.hypot(pos[:, 0] - tracks.gt[:, 0], pos[:, 1] - tracks.gt[:, 1])
    out.append(_eval_channel("/eval/fused", win.end_ns, cols))
    return out


def write_results_mcap(
    out: Path, recording: str, tracks: RecordingTracks, synced_path: Path, pipeline: str
) -> None:
    """Write one test recording's results MCAP atomically (see the module docstring).

    Args:
        out: the ``.mcap`` to create.
        recording: recording name.
        tracks: the recording's tracks from :func:`morpinet_data.evaluation.evaluate.evaluate`;
            each method's track is written with its own times.
        synced_path: the synced MCAP it was evaluated from (NED origin, IMU streams).
        pipeline: pipeline name (metadata).
    """
    win = tracks.windows
    t0 = win.start_ns
    o_ned = np.asarray(win.origin_ned_m, np.float64)
    contents = read_mcap(synced_path)  # once: the NED origin here, the IMU channels below
    rec_meta = contents.metadata.get("recording", {})
    origin = json.loads(rec_meta.get("ned_origin", "null"))
    channels: list[ChannelStream] = [
        ChannelStream(
            TOPIC_TF,
            "foxglove.FrameTransform",
            schema_bytes("foxglove.FrameTransform"),
            np.array([t0], np.int64),
            [frame_transform(t0)],
            {"frames": "enu (x east, y north, z up) -> ned (x north, y east, z down)"},
        )
    ]
    gt = np.asarray(tracks.gt, np.float64)
    channels += pose_channels("gt", t0, win.end_ns, gt, win.gt_heading_rad, o_ned, origin, 0.02)
    imu_ids = list(tracks.methods)
    for imu_id in imu_ids:
        for method, track in tracks.methods[imu_id].items():
            stem = f"{METHOD_TOPICS.get(method, method)}/{imu_id}"
            channels += pose_channels(
                stem, t0, track.t_ns, track.en_m, track.heading_rad, o_ned, origin
            )
        channels.append(_imu_eval_channel(imu_id, tracks))
    channels += _fused_channels(tracks, o_ned, origin)
    channels += _imu_channels(synced_path, contents, imu_ids)
    meta = {
        "name": recording,
        "contract": "results",
        "pipeline": pipeline,
        "synced_source": str(synced_path),
        "ned_origin": json.dumps(origin),
        "frames": json.dumps(
            {
                "ned": "x north, y east, z down (m) about recording.ned_origin",
                "enu": "x east, y north, z up: the display frame (parent of ned)",
            }
        ),
        "methods": json.dumps({m: METHOD_TOPICS[m] for m in METHOD_TOPICS}),
        "tool": "morpinet-data",
        "tool_version": __version__,
    }
    write_mcap(out, channels, [("results", meta)])
