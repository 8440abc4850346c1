"""``report.md`` with the paper's tables, and one trajectory PNG per test recording."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from morpinet_data.core.atomic import atomic_output
from morpinet_data.evaluation.evaluate import FUSED, METHODS, PAPER, PROTOCOL_DIFFERENCES_M
from morpinet_data.evaluation.tracks import RecordingTracks
from morpinet_data.records import Metrics

__all__ = ["plot_tracks", "write_report"]

_COLORS = {
    "MoRPINet": "#d62728",
    "MoRPI-A": "#1f77b4",
    "MoRPI-G": "#17becf",
    "INS-2D": "#7f7f7f",
    "INS-3D": "#bcbd22",
}


def _f(v: float | None, digits: int = 2) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def _improvement(ours: float, base: float | None) -> str:
    return "—" if not base else f"{100 * (base - ours) / base:.0f}%"


def write_report(record: Metrics, out: Path, plots: list[str]) -> None:
    """Write ``report.md`` (paper-style tables, side by side with the paper) atomically."""
    metrics: dict[str, Any] = {k: v for k, v in record.to_dict().items() if v is not None}
    lines = [f"# MoRPINet evaluation: pipeline `{metrics['pipeline']['name']}`", ""]
    lines += _provenance(metrics)
    lines += _summary(metrics)
    lines += _per_trajectory(metrics)
    lines += _ins_baselines(metrics)
    first = next(iter(metrics["recordings"].values()))
    lines += [f"- {k}: {v:.2f}" for k, v in first["update_rate_hz"].items()]
    lines += ["", "## Trajectories", ""] + [f"![{p}]({p})" for p in plots] + [""]
    with atomic_output(out) as f:
        f.write("\n".join(lines).encode())


def _provenance(metrics: dict[str, Any]) -> list[str]:
    """Where every number comes from: model, dataset, pipeline, heading, gains, protocol."""
    model = metrics["model"]
    return [
        "Every number below is in `metrics.json` beside this file, traceable to:",
        "",
        f"- model: `{model.get('source', '?')}` (weights sha256 `{model.get('weights_sha256', '?')}`"
        + (
            f", trained on dataset.json sha256 `{model['dataset_json_sha256']}`"
            if model.get("dataset_json_sha256")
            else ""
        )
        + ")",
        f"- dataset: `{metrics.get('dataset', {}).get('path', '?')}` (dataset.json sha256 "
        f"`{metrics.get('dataset', {}).get('sha256', '?')}`); pipeline sha256 `{metrics['pipeline']['sha256']}`",
        f"- heading: {metrics['config']['heading']}, look-ahead {metrics['config']['lookahead_windows']} window(s); "
        f"MoRPI gains {json.dumps({k: round(v, 4) for k, v in metrics['morpi_gain']['value'].items()})} "
        f"({metrics['morpi_gain']['source']})",
        f"- gyro z bias before the heading filter: {metrics.get('gyro_bias_rps', {}).get('source', 'none')}"
        + (
            " "
            + json.dumps({k: round(v, 5) for k, v in metrics["gyro_bias_rps"]["value"].items()})
            + " rad/s"
            if metrics.get("gyro_bias_rps", {}).get("value")
            else ""
        ),
        f"- protocol: **{metrics['config'].get('protocol', 'honest')}** (every table below; the "
        "summary also shows the other protocol)",
        "",
    ]


def _summary(metrics: dict[str, Any]) -> list[str]:
    """The summary table (both protocols beside the paper's figures) and D-Net overall."""
    ov = metrics["overall"]
    paper, pub = PAPER["paper"], PAPER["publisher_code"]
    lines = [
        "## Summary (test trajectories, mean over IMUs)",
        "",
        f"Test recordings: {', '.join(metrics['trajectories'])}. The paper's and the publisher's "
        "figures are over d, e, f, g with 5 IMUs each: compare like with like.",
        "",
        "| method | honest PRMSE / PMAE (m) | publisher PRMSE / PMAE (m) | paper PRMSE | "
        "publisher's code PRMSE | MoRPINet improvement |",
        "|---|---|---|---|---|---|",
    ]
    protocols = metrics.get("protocols", {})
    ours = ov["MoRPINet"]["prmse_m"]

    def cell(protocol: str, method: str) -> str:
        row = protocols.get(protocol, {}).get(method)
        if row is None and method.startswith("INS"):
            row = ov[method]  # the same INS in both protocols
        if row is None:
            return "—"
        bold = "**" if protocol == metrics["config"].get("protocol", "honest") else ""
        return f"{bold}{_f(row['prmse_m'])} / {_f(row['pmae_m'])}{bold}"

    for m in METHODS:
        if m not in ov:
            continue
        lines.append(
            f"| {m} | {cell('honest', m) if protocols else _f(ov[m]['prmse_m'])} | "
            f"{cell('publisher', m)} | {_f(paper.get(m))} | {_f(pub.get(m))} | "
            f"{'—' if m == 'MoRPINet' else _improvement(ours, ov[m]['prmse_m'])} |"
        )
    if FUSED in ov:
        lines.append(
            f"| {FUSED} (all IMUs at once; not the paper's per-IMU protocol) | "
            f"{cell('honest', FUSED)} | {cell('publisher', FUSED)} | — | — | — |"
        )
    lines += [
        "",
        "`honest`: every window end compared, the unwrapped yaw, Fusion with the settings "
        "the binding honours. `publisher`: the publisher's evaluation quirk for quirk (a "
        "compatibility mode; INS is the same in both). What each difference is worth for "
        "MoRPINet with the published weights (PRMSE, m, honest -> publisher): "
        + "; ".join(f"{k}: {v:+.3f}" for k, v in PROTOCOL_DIFFERENCES_M.items())
        + ".",
        "",
    ]
    d = ov["dnet"]
    lines += [
        "",
        f"D-Net over {d['windows']} test windows: DRMSE {d['drmse_m']:.4f} m, DMAE "
        f"{d['dmae_m']:.4f} m (publisher's code: {pub['dnet_drmse']}, {pub['dnet_dmae']}), accuracy "
        f"{d['accuracy_pct']:.1f}% (100 (1 - sum|error| / sum distance)).",
        "",
    ]
    return lines


def _per_trajectory(metrics: dict[str, Any]) -> list[str]:
    """MoRPI vs MoRPINet and D-Net, one row per test trajectory."""
    lines: list[str] = []
    lines += [
        "## MoRPI vs MoRPINet per trajectory (PRMSE / PMAE, m)",
        "",
        "| trajectory | " + " | ".join(m for m in METHODS[:3]) + " |",
        "|---|---|---|---|",
    ]
    for t, agg in metrics["trajectories"].items():
        cells = [
            f"{_f(agg[m]['prmse_m'])} / {_f(agg[m]['pmae_m'])}" if m in agg else "—"
            for m in METHODS[:3]
        ]
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## D-Net per trajectory",
        "",
        "| trajectory | DRMSE (m) | DMAE (m) | accuracy (%) |",
        "|---|---|---|---|",
    ]
    for t, agg in metrics["trajectories"].items():
        dn = agg["dnet"]
        lines.append(
            f"| {t} | {dn['drmse_m']:.4f} | {dn['dmae_m']:.4f} | {dn['accuracy_pct']:.1f} |"
        )
    return lines


def _ins_baselines(metrics: dict[str, Any]) -> list[str]:
    """INS-2D / INS-3D on the straight-line and the periodic trajectories, and the update-rate heading."""
    paper, pub = PAPER["paper"], PAPER["publisher_code"]
    lines: list[str] = []
    lines += [
        "",
        "## INS baselines (PRMSE, m)",
        "",
        "| trajectory | kind | INS-2D | INS-3D |",
        "|---|---|---|---|",
    ]
    for t, agg in metrics["straight"]["trajectories"].items():
        lines.append(
            f"| {t} | straight line | {_f(agg['INS-2D']['prmse_m'], 1)} | {_f(agg['INS-3D']['prmse_m'], 1)} |"
        )
    for t, agg in metrics["trajectories"].items():
        lines.append(
            f"| {t} | periodic | {_f(agg['INS-2D']['prmse_m'], 1)} | {_f(agg['INS-3D']['prmse_m'], 1)} |"
        )
    lines += [
        "",
        f"Paper INS-2D on the periodic trajectories: {paper['INS-2D']} m; the publisher's code here: "
        f"INS-2D {pub['INS-2D']} m, INS-3D {pub['INS-3D']} m.",
        "",
        "## Update rates (Hz)",
        "",
    ]
    return lines


def plot_tracks(name: str, tracks: RecordingTracks, path: Path) -> None:
    """GT and every method's East/North path (first IMU) for one test recording."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gt = tracks.gt
    imu_id = sorted(tracks.methods, key=lambda s: (len(s), s))[0]
    fig, ax = plt.subplots(figsize=(7, 6), constrained_layout=True)
    ax.plot(gt[:, 0], gt[:, 1], "k-", lw=2, label="GT (RTK)")
    for m, track in tracks.methods[imu_id].items():
        ax.plot(track.en_m[:, 0], track.en_m[:, 1], lw=1.1, color=_COLORS.get(m), label=m)
    span = max(float(np.ptp(gt[:, 0])), float(np.ptp(gt[:, 1])), 1.0)
    cx, cy = float(gt[:, 0].mean()), float(gt[:, 1].mean())
    ax.set_xlim(cx - 0.8 * span, cx + 0.8 * span)
    ax.set_ylim(cy - 0.8 * span, cy + 0.8 * span)
    ax.set_aspect("equal")
    ax.set(
        xlabel="East (m)",
        ylabel="North (m)",
        title=f"trajectory {name}, IMU {imu_id} (INS leaves the frame)",
    )
    ax.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    with atomic_output(path) as f:
        f.write(buf.getvalue())
