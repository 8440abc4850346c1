"""Evaluation of every method on a pipeline's test and straight-line recordings.

Methods, all from the same synced body-frame IMU (accel m/s^2, gyro rad/s):

* ``MoRPINet``: D-Net distance per window + heading filter, dead reckoning;
* ``MoRPI-A`` / ``MoRPI-G``: Weinberg peak-to-peak steps (gain from the
  ``morpi_gain`` split, or the pipeline's ``evaluation.morpi_gain``);
* ``INS-2D`` / ``INS-3D``: strapdown INS (bias from a static period if any);
* ``MoRPINet-fused`` (per trajectory, beyond the paper): every IMU of the plate at
  once, dead reckoning with the mean of their D-Net distances and headings.

Two protocols (``EvalConfig.protocol``; ``--protocol``):

* ``honest`` (default): every position is compared with GT at each test window's
  end (epoch ``k + 2``), all paths starting at the first window's start. Heading:
  ``psi_0`` is the GT heading of the first window (the paper's initialisation),
  plus the filter's unwrapped yaw change since the first window's start (Fusion
  with the settings of :data:`~morpinet_data.nav.heading.HONEST_FUSION`);
  ``lookahead_windows = 1`` uses the next window's mean yaw, as the publisher
  does (not causal), ``0`` is causal. MoRPI moves each step along the mean of the
  same heading over the step, positions interpolated at the window ends.
* ``publisher``: a compatibility mode that reproduces the publisher's evaluation
  (ansfl/MoRPINet, ``scripts/``) quirk for quirk, to compare with its figures:
  Fusion's default settings (:data:`~morpinet_data.nav.heading.PUBLISHER_FUSION`);
  the yaw referenced to the attitude before sample 0; ``psi_0`` rounded to 4
  decimals and used as it is for window 0; for window ``i >= 1`` the mean over
  window ``i + 1`` of the yaw plus ``psi_0`` **wrapped into [-pi, pi)** (a mean of
  wrapped angles: windows that straddle due west get headings off by up to
  180 deg); each recording's last window dropped and its start point (error 0)
  added to the points compared; MoRPI as
  :func:`~morpinet_data.nav.morpi.publisher_morpi` (its gain from
  :func:`~morpinet_data.nav.morpi.publisher_gain`, its gyro bias from the raw
  export's samples 360-719 where the dataset has one).

Metrics (m): PRMSE and PMAE of the horizontal position error; D-Net DRMSE and
DMAE (absolute errors) and accuracy ``100 (1 - sum|d_hat - d| / sum d)`` %.
Per recording (``<traj>_<imu>``), per trajectory (mean over its IMUs) and overall
(mean over trajectories; D-Net pooled over windows).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from morpinet_data import __version__
from morpinet_data.core.modes import EvalProtocol, GyroBiasSource, HeadingFilter
from morpinet_data.dataset.pipeline import PROTOCOLS, EvalConfig, Pipeline, Recording
from morpinet_data.dataset.windows import RecordingWindows, recording_windows, synced_mcap_path
from morpinet_data.errors import MorpinetError
from morpinet_data.evaluation.protocols import (
    compared_errors,
    heading_series,
    predict_distances,
    protocol_of,
    publisher_psi0,
    static_block,
    window_headings,
)
from morpinet_data.evaluation.tracks import (
    DnetTrack,
    FusedTrack,
    RecordingTracks,
    Track,
    WindowGrid,
)
from morpinet_data.mcap.synced import SyncedRecording, read_synced
from morpinet_data.nav.calibration import gyro_z_bias_rps
from morpinet_data.nav.dead_reckoning import dead_reckon, position_errors
from morpinet_data.nav.ins import ins_2d, ins_3d, static_bias
from morpinet_data.nav.morpi import (
    MorpiMode,
    calibrate_gain,
    morpi_track,
    publisher_gain,
    publisher_morpi,
    publisher_step_samples,
)

if TYPE_CHECKING:
    import torch

__all__ = [
    "FUSED",
    "METHODS",
    "PAPER",
    "PROTOCOLS",
    "PROTOCOL_DIFFERENCES_M",
    "EvalConfig",
    "evaluate",
    "training_gyro_bias",
]

Array = npt.NDArray[np.float64]
METHODS = ("MoRPINet", "MoRPI-A", "MoRPI-G", "INS-2D", "INS-3D")
FUSED = "MoRPINet-fused"  # all IMUs at once: beyond the paper's per-IMU protocol
# The paper's table (d, e, f, g; mean over 5 IMUs) and the publisher's code as measured
# on this data (../shared/datasets/morpinet-public/README.md).
PAPER = {
    "paper": {"MoRPINet": 1.92, "MoRPI-A": 2.75, "MoRPI-G": 6.28, "INS-2D": 262.0},
    "publisher_code": {
        "MoRPINet": 1.923,
        "MoRPINet_pmae": 1.593,
        "dnet_drmse": 0.0225,
        "dnet_dmae": 0.0170,
        "MoRPI-A": 2.89,
        "MoRPI-G": 6.30,
        "INS-2D": 311.0,
        "INS-3D": 1062.0,
    },
}

# What each difference between the two protocols is worth for MoRPINet with the
# published weights on d-g (PRMSE, m; scripts/protocol_ablation.py, from honest to
# publisher, one change at a time).
PROTOCOL_DIFFERENCES_M = {
    "Fusion defaults (acceleration rejection 90 deg, no timeout) instead of 10 deg / 5 s": 0.004,
    "yaw referenced before sample 0, psi0 rounded to 4 decimals and used for window 0": -0.001,
    "points compared: start point (error 0) added, each recording's last window dropped": -0.018,
    "mean of wrapped yaw (the no-wrap bug at +-180 deg)": -0.136,
}


def _static_block(synced: SyncedRecording, seconds: float) -> slice | None:
    """Sample range of the last ``seconds`` of the static span before the motion, if any."""
    return static_block(synced.metadata, seconds)


def _raw_gyro_bias(pipe: Pipeline, rec: Recording, imu_id: str) -> Array | None:
    """The publisher's MoRPI gyro bias (rad/s, body): raw export rows 360-719, if present.

    Row 0 is the export's first data row (the all-zero start-up row included, as
    the publisher reads it); sensor -> body is diag(-1, 1, -1).
    """
    if pipe.data_root is None or rec.source != "published":
        return None
    csv = pipe.data_root / "dataset" / "raw_data" / "imu_csv" / f"raw_imu_{rec.name}_{imu_id}.csv"
    if not csv.exists():
        return None
    rows = np.loadtxt(csv, delimiter=",", skiprows=2, max_rows=720, usecols=(8, 9, 10))
    bias: Array = np.deg2rad(rows[360:720].mean(axis=0)) * np.array([-1.0, 1.0, -1.0])
    return bias


def _errors_row(e: Array) -> dict[str, float]:
    return {
        "prmse_m": float(np.sqrt(np.mean(e**2))),
        "pmae_m": float(np.mean(e)),
        "final_error_m": float(e[-1]),
    }


@dataclass(frozen=True)
class _Scope:
    """One recording's test windows and what every method of it is compared on.

    Attributes:
        k: (n,) start epoch of each test window.
        s0, end: the first window's first sample and the last window's end sample.
        q: (n,) each window end as a sample index from ``s0``.
        psi0: the initial heading (rad, from East toward North) of the protocol.
        kept: the windows D-Net is scored on.
        static: the static samples the INS bias comes from, if any.
        stride: samples between window starts.
    """

    synced: SyncedRecording
    windows: RecordingWindows
    grid: WindowGrid
    gt: Array
    k: npt.NDArray[np.int64]
    s0: int
    end: int
    q: npt.NDArray[np.int64]
    psi0: float
    kept: slice
    static: slice | None
    stride: int
    protocol: EvalProtocol

    def at_window_ends(self, en_m: Array, heading_rad: Array | None = None) -> Track:
        """A track with one point per window end."""
        return Track(self.grid.end_ns, en_m, heading_rad)


def _scope(rec: Recording, synced: SyncedRecording, pipe: Pipeline, cfg: EvalConfig) -> _Scope:
    w = recording_windows(synced, "test", pipe.windows, pipe.cleaning)
    k = w.start_epoch
    if k.size < 2:
        raise MorpinetError(f"recording {rec.name}: fewer than 2 test windows")
    protocol = protocol_of(cfg)
    publisher = protocol is EvalProtocol.PUBLISHER
    s0 = int(12 * k[0])
    if publisher:
        d0 = synced.ned_m[k[0] + 2] - synced.ned_m[k[0]]
        psi0 = publisher_psi0(float(d0[0]), float(d0[1]))
    else:
        psi0 = float(w.heading_rad[0])
    grid = WindowGrid(
        start_epoch=k,
        end_ns=synced.epoch_ns[k + 2],
        start_ns=int(synced.epoch_ns[k[0]]),
        origin_ned_m=synced.ned_m[k[0]],
        gt_dist_m=w.dist_m,
        gt_heading_rad=w.heading_rad,
    )
    return _Scope(
        synced=synced,
        windows=w,
        grid=grid,
        gt=(synced.ned_m[k + 2] - synced.ned_m[k[0]])[:, [1, 0]],  # East, North
        k=k,
        s0=s0,
        end=int(12 * (k[-1] + 2)),
        q=12 * (k + 2) - s0,
        psi0=psi0,
        kept=slice(0, k.size - 1) if publisher else slice(0, k.size),
        static=_static_block(synced, cfg.ins_static_s),
        stride=12 * pipe.windows.stride_for("test"),
        protocol=protocol,
    )


@dataclass
class _ImuResult:
    """One IMU's metrics row (``metrics.json``), tracks and errors, filled method by method."""

    row: dict[str, Any] = field(default_factory=dict)
    tracks: dict[str, Track] = field(default_factory=dict)
    errors: dict[str, Array] = field(default_factory=dict)
    rates: dict[str, float] = field(default_factory=dict)


def _ins(
    sc: _Scope, imu: Array, bias: tuple[Array, Array] | None, cfg: EvalConfig, out: _ImuResult
) -> None:
    seg = imu[sc.s0 : sc.end + 1]
    h0 = float(sc.windows.heading_rad[0])
    ins = {
        "INS-2D": ins_2d(seg, h0, cfg.rate_hz, bias)[sc.q],
        "INS-3D": ins_3d(seg, h0, cfg.rate_hz, cfg.level_samples, bias)[sc.q],
    }
    for name, pos in ins.items():
        out.tracks[name] = sc.at_window_ends(pos)
        out.errors[name] = position_errors(pos, sc.gt)
        out.rates[name] = cfg.rate_hz


def _dnet(
    sc: _Scope,
    model: torch.nn.Module,
    imu: Array,
    yaw: Array,
    pipe: Pipeline,
    cfg: EvalConfig,
    out: _ImuResult,
) -> DnetTrack:
    """MoRPINet: D-Net distances and the protocol's window headings, dead reckoned."""
    psi = window_headings(yaw, 12 * sc.k, sc.psi0, cfg, pipe.windows.samples, sc.stride)
    d_hat = predict_distances(model, imu, sc.k)
    pos = dead_reckon(d_hat, psi)
    out.tracks["MoRPINet"] = sc.at_window_ends(pos, psi)
    out.errors["MoRPINet"] = compared_errors(pos, sc.gt, sc.protocol)
    out.rates["MoRPINet"] = cfg.rate_hz / sc.stride
    w = sc.windows
    derr = (d_hat - w.dist_m)[sc.kept]
    out.row["dnet"] = {
        "drmse_m": float(np.sqrt(np.mean(derr**2))),
        "dmae_m": float(np.mean(np.abs(derr))),
        "accuracy_pct": float(100 * (1 - np.abs(derr).sum() / w.dist_m[sc.kept].sum())),
        "windows": int(derr.size),
    }
    return DnetTrack(d_hat, psi)


def _morpi(
    sc: _Scope,
    imu_id: str,
    imu: Array,
    yaw: Array,
    mode: MorpiMode,
    gain: float,
    rec: Recording,
    pipe: Pipeline,
    cfg: EvalConfig,
    out: _ImuResult,
) -> None:
    """MoRPI-A or -G under the protocol: the publisher's on the whole recording (one point
    per step), else on the test span with the shared heading (one point per window end)."""
    name = f"MoRPI-{mode}"
    if sc.protocol is EvalProtocol.PUBLISHER:
        raw_bias = _raw_gyro_bias(pipe, rec, imu_id)
        pos, ref, steps, turns = publisher_morpi(
            imu, sc.synced.ned_m, gain, mode, raw_bias, cfg.rate_hz
        )
        out.errors[name] = position_errors(pos, ref)
        duration_s = imu.shape[0] / cfg.rate_hz
        out.row[f"{name}_steps"] = {
            "steps": steps,
            "turns_over_45deg": turns,
            "gyro_bias": "raw export rows 360-719" if raw_bias is not None else "none",
        }
        # About the first epoch, from the first peak: moved to the first window's start.
        shift = (sc.synced.ned_m[0] - sc.synced.ned_m[sc.k[0]])[[1, 0]]
        samples = publisher_step_samples(imu, mode)
        out.tracks[name] = Track(sc.synced.imu_time_ns[imu_id][samples], pos + shift)
    else:
        pos, steps, turns = morpi_track(
            imu[sc.s0 : sc.end],
            sc.psi0 + (yaw - yaw[sc.s0])[sc.s0 : sc.end],
            gain,
            mode,
            sc.q,
        )
        out.errors[name] = position_errors(pos, sc.gt)
        duration_s = (sc.end - sc.s0) / cfg.rate_hz
        out.row[f"{name}_steps"] = {"steps": steps, "turns_over_45deg": turns}
        out.tracks[name] = sc.at_window_ends(pos)
    out.rates[name] = steps / duration_s


def _fused(sc: _Scope, dnet: dict[str, DnetTrack]) -> FusedTrack | None:
    """Every IMU on the plate at once: the mean of their D-Net distances and headings."""
    if len(dnet) < 2:
        return None
    pos = dead_reckon(
        np.mean([d.dist_m for d in dnet.values()], axis=0),
        np.mean([d.heading_rad for d in dnet.values()], axis=0),
    )
    e = compared_errors(pos, sc.gt, sc.protocol)
    return FusedTrack(
        prmse_m=float(np.sqrt(np.mean(e**2))), pmae_m=float(np.mean(e)), imus=len(dnet), path=pos
    )


def _recording(
    model: torch.nn.Module,
    rec: Recording,
    synced: SyncedRecording,
    pipe: Pipeline,
    cfg: EvalConfig,
    gains: dict[str, float],
    ins_only: bool = False,
    with_ins: bool = True,
    gyro_bias_rps: dict[str, float] | None = None,
) -> tuple[dict[str, Any], RecordingTracks]:
    """Metrics and tracks of every IMU of one recording (only the INS for straight lines)."""
    sc = _scope(rec, synced, pipe, cfg)
    metrics: dict[str, Any] = {}
    tracks = RecordingTracks(gt=sc.gt, windows=sc.grid)
    for imu_id, imu in synced.imu.items():
        out = _ImuResult()
        bias = static_bias(imu[sc.static]) if sc.static is not None else None
        if with_ins or ins_only:
            _ins(sc, imu, bias, cfg, out)
        if not ins_only:
            # MoRPINet and (honest) MoRPI share the heading.
            imu_h = imu
            if gyro_bias_rps and imu_id in gyro_bias_rps:
                imu_h = imu.copy()
                imu_h[:, 5] -= gyro_bias_rps[imu_id]
            yaw = heading_series(imu_h, cfg, settle_from_start=sc.static is not None)
            tracks.dnet[imu_id] = _dnet(sc, model, imu, yaw, pipe, cfg, out)
            for mode in MorpiMode:
                if mode in gains:
                    _morpi(sc, imu_id, imu, yaw, mode, gains[mode], rec, pipe, cfg, out)
        row = out.row
        for name, e in out.errors.items():
            row[name] = _errors_row(e)
        row["update_rate_hz"] = out.rates
        row["ins_bias"] = (
            f"static period (last {cfg.ins_static_s:.1f} s)"
            if bias is not None
            else "none (no static period)"
        )
        metrics[f"{rec.slug}_{imu_id}"] = row
        tracks.methods[imu_id] = out.tracks
    fused = _fused(sc, tracks.dnet)
    return metrics, replace(tracks, fused=fused) if fused is not None else tracks


def _mean_over(rows: list[dict[str, Any]], method: str, key: str) -> float | None:
    vals = [r[method][key] for r in rows if method in r]
    return float(np.mean(vals)) if vals else None


def _aggregate(per_rec: dict[str, dict[str, Any]], groups: dict[str, list[str]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for g, keys in groups.items():
        rows = [per_rec[k] for k in keys]
        agg: dict[str, Any] = {}
        for method in METHODS:
            pr = _mean_over(rows, method, "prmse_m")
            if pr is not None:
                agg[method] = {"prmse_m": pr, "pmae_m": _mean_over(rows, method, "pmae_m")}
        if all("dnet" in r for r in rows):
            agg["dnet"] = {
                "drmse_m": _mean_over(rows, "dnet", "drmse_m"),
                "dmae_m": _mean_over(rows, "dnet", "dmae_m"),
                "accuracy_pct": _mean_over(rows, "dnet", "accuracy_pct"),
            }
        out[g] = agg
    return out


def _gains(crop_data: list[tuple[Array, Array]], protocol: EvalProtocol) -> dict[str, float]:
    gain_fn = publisher_gain if protocol is EvalProtocol.PUBLISHER else calibrate_gain
    return {mode.value: gain_fn(crop_data, mode) for mode in MorpiMode}


def _overall(
    per_rec: dict[str, Any], groups: dict[str, list[str]], tracks: dict[str, RecordingTracks]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(per trajectory, overall) means: over a trajectory's IMUs, then over trajectories."""
    by_traj = _aggregate(per_rec, groups)
    for t, tr in tracks.items():
        if tr.fused is not None:
            by_traj[t][FUSED] = tr.fused.summary()
    overall: dict[str, Any] = {}
    for method in METHODS:
        vals = [by_traj[t][method]["prmse_m"] for t in by_traj if method in by_traj[t]]
        if vals:
            overall[method] = {
                "prmse_m": float(np.mean(vals)),
                "pmae_m": float(np.mean([by_traj[t][method]["pmae_m"] for t in by_traj])),
            }
    fused_rows = [by_traj[t][FUSED] for t in by_traj if FUSED in by_traj[t]]
    if fused_rows and len(fused_rows) == len(by_traj):
        overall[FUSED] = {
            "prmse_m": float(np.mean([r["prmse_m"] for r in fused_rows])),
            "pmae_m": float(np.mean([r["pmae_m"] for r in fused_rows])),
            "note": "all IMUs of the plate at once (mean distance and heading), not per IMU",
        }
    d_rows = [per_rec[k]["dnet"] for k in per_rec]
    n = sum(r["windows"] for r in d_rows)
    overall["dnet"] = {
        "drmse_m": float(np.sqrt(sum(r["drmse_m"] ** 2 * r["windows"] for r in d_rows) / n)),
        "dmae_m": float(sum(r["dmae_m"] * r["windows"] for r in d_rows) / n),
        "accuracy_pct": float(np.mean([r["accuracy_pct"] for r in d_rows])),
        "windows": n,
    }
    return by_traj, overall


def _other_protocol(cfg: EvalConfig) -> EvalConfig:
    if protocol_of(cfg) is EvalProtocol.PUBLISHER:
        return replace(cfg, protocol=EvalProtocol.HONEST)
    return replace(
        cfg,
        protocol=EvalProtocol.PUBLISHER,
        heading=HeadingFilter.FUSION,
        lookahead_windows=1,
        gyro_bias=GyroBiasSource.NONE,
    )


def training_gyro_bias(pipe: Pipeline, build: Path, cfg: EvalConfig) -> dict[str, float]:
    """Each IMU id's gyro z bias (rad/s) from ``pipe``'s train split (see nav.calibration)."""
    recs = pipe.by_split("train")
    if not recs:
        raise MorpinetError("gyro_bias training needs a train split", path=pipe.path)

    def windows(s: SyncedRecording) -> tuple[npt.NDArray[np.int64], Array, Array]:
        w = recording_windows(s, "test", pipe.windows, pipe.cleaning)
        return 12 * w.start_epoch, w.heading_rad, w.dist_m

    return gyro_z_bias_rps(
        (read_synced(synced_mcap_path(r, build)) for r in recs),
        lambda imu: heading_series(imu, cfg, settle_from_start=False),
        windows,
        cfg.rate_hz,
    )


def _morpi_gains(
    pipe: Pipeline, build: Path, cfg: EvalConfig
) -> tuple[dict[str, float], dict[str, float], str]:
    """MoRPI gains under ``cfg``'s protocol and the other one, and where they come from.

    Calibrated on the ``morpi_gain`` crops where the pipeline has some, else
    ``cfg.morpi_gain`` (both protocols).
    """
    protocol = protocol_of(cfg)
    gains = dict(cfg.morpi_gain)
    other_gains = dict(cfg.morpi_gain)
    crops = pipe.by_split("morpi_gain")
    gain_source = "pipeline evaluation.morpi_gain" if gains else "none"
    if crops:
        data = []
        for c in crops:
            s = read_synced(synced_mcap_path(c, build))
            for a in s.imu.values():
                data.append((a, s.ned_m))
        gains, other_gains = _gains(data, protocol), _gains(data, protocol.other())
        gain_source = "gain crops " + ", ".join(c.name for c in crops)
        if protocol is EvalProtocol.PUBLISHER:
            gain_source += " (the publisher's: mean of per-crop gains)"
    return gains, other_gains, gain_source


def _straight_lines(
    pipe: Pipeline,
    build: Path,
    model: torch.nn.Module,
    cfg: EvalConfig,
    gains: dict[str, float],
    progress: Callable[[str], None] | None,
) -> tuple[dict[str, Any], dict[str, list[str]]]:
    """INS-2D / INS-3D on the ``ins`` recordings: per-record metrics and record keys by recording."""
    straight_rec: dict[str, Any] = {}
    straight_groups: dict[str, list[str]] = {}
    for rec in pipe.by_split("ins"):
        synced = read_synced(synced_mcap_path(rec, build))
        m, _ = _recording(model, rec, synced, pipe, cfg, gains, ins_only=True)
        straight_rec.update({k: {mm: v[mm] for mm in ("INS-2D", "INS-3D")} for k, v in m.items()})
        straight_groups[rec.name] = list(m)
        if progress:
            progress(rec.name)
    return straight_rec, straight_groups


def evaluate(
    pipe: Pipeline,
    build: Path,
    model: torch.nn.Module,
    model_info: dict[str, Any],
    cfg: EvalConfig,
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, Any], dict[str, RecordingTracks]]:
    """Evaluate every method on ``pipe``'s test and ``ins`` recordings.

    Returns ``(metrics, tracks)``: the ``metrics.json`` document and the
    per-recording paths for the plots. ``metrics["protocols"]`` also has the
    overall MoRPINet and MoRPI figures under the other protocol (the two columns
    of the report).
    """
    t0 = time.perf_counter()
    tests = pipe.by_split("test")
    if not tests:
        raise MorpinetError("no test recording to evaluate", path=pipe.path)
    other = _other_protocol(cfg)
    gyro_bias = (
        training_gyro_bias(pipe, build, cfg) if cfg.gyro_bias is GyroBiasSource.TRAINING else {}
    )
    gains, other_gains, gain_source = _morpi_gains(pipe, build, cfg)
    per_rec: dict[str, Any] = {}
    tracks: dict[str, RecordingTracks] = {}
    groups: dict[str, list[str]] = {}
    other_rec: dict[str, Any] = {}
    other_tracks: dict[str, RecordingTracks] = {}
    for rec in tests:
        synced = read_synced(synced_mcap_path(rec, build))
        m, tr = _recording(model, rec, synced, pipe, cfg, gains, gyro_bias_rps=gyro_bias)
        per_rec.update(m)
        groups[rec.name] = list(m)
        tracks[rec.name] = tr
        m2, tr2 = _recording(model, rec, synced, pipe, other, other_gains, with_ins=False)
        other_rec.update(m2)
        other_tracks[rec.name] = tr2
        if progress:
            progress(rec.name)
    straight_rec, straight_groups = _straight_lines(pipe, build, model, cfg, gains, progress)
    by_traj, overall = _overall(per_rec, groups, tracks)
    _, other_overall = _overall(other_rec, groups, other_tracks)
    keep = ("MoRPINet", "MoRPI-A", "MoRPI-G", FUSED, "dnet")
    straight_traj = _aggregate(straight_rec, straight_groups)
    metrics = {
        "schema_version": "1",
        "tool": "morpinet-data",
        "tool_version": __version__,
        "pipeline": {"name": pipe.name, "sha256": pipe.sha256},
        "model": model_info,
        "config": asdict(cfg),
        "morpi_gain": {"value": gains, "source": gain_source},
        "gyro_bias_rps": {
            "value": gyro_bias,
            "source": "train split (nav.calibration)" if gyro_bias else "none: raw gyro",
        },
        "recordings": per_rec,
        "trajectories": by_traj,
        "overall": overall,
        "protocols": {
            cfg.protocol: {k: v for k, v in overall.items() if k in keep},
            other.protocol: {k: v for k, v in other_overall.items() if k in keep},
        },
        "straight": {"recordings": straight_rec, "trajectories": straight_traj},
        "reference": PAPER,
        "seconds": round(time.perf_counter() - t0, 3),
    }
    return metrics, tracks
