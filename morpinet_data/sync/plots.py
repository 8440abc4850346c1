"""Figures (PNG) for people: the sync evidence, and later the trajectories.

matplotlib runs headless (Agg); every figure is written atomically.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from morpinet_data.core.atomic import atomic_output
from morpinet_data.sync.config import SyncResult

__all__ = ["plot_sync"]

_SPAN_COLORS = {"static": "#9ecae1", "motion": "#a1d99b", "rejected": "#fc9272"}


def plot_sync(result: SyncResult, path: Path) -> None:
    """Yaw rate vs RTK course rate after alignment, the correlation curves, and the spans."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = result.curves
    ref = c["ref"]
    clock = result.clocks[ref]
    t_s = (c["epoch_ns"] - c["epoch_ns"][0]) / 1e9
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), constrained_layout=True)
    ax = axes[0]
    for s in result.spans:
        ax.axvspan(
            t_s[s.start_epoch],
            t_s[min(s.end_epoch, t_s.size) - 1] + 0.1,
            color=_SPAN_COLORS[s.kind],
            alpha=0.35,
            lw=0,
        )
    rate = c["epoch_rate"]
    model = np.where(np.isfinite(rate), c["model_rate"], np.nan)
    ax.plot(t_s, rate, lw=0.9, label="RTK course rate (moving, fixed epochs)")
    ax.plot(t_s, model, lw=0.9, label=f"IMU {ref} yaw rate (aligned, same filter)")
    moving = np.flatnonzero(np.isfinite(rate))
    if moving.size:
        ax.set_xlim(t_s[moving[0]] - 8, t_s[moving[-1]] + 8)
    ax.set(
        xlabel=f"UTC s after {np.datetime64(int(c['epoch_ns'][0]), 'ns')}",
        ylabel="rad/s",
        title=f"{result.report['recording']}: aligned, lead l = {clock.lever_m:.3f} m, "
        f"correlation {clock.correlation:.3f}",
    )
    ax.legend(loc="upper right", fontsize=8)
    cur = c[ref]
    best = cur["best_offset_s"]
    ax = axes[1]
    ax.plot(cur["coarse_offset_s"] - best, cur["coarse_ncc"], lw=0.8)
    ax.axvline(0, color="k", lw=0.6)
    ax.set(
        xlabel="offset - chosen offset (s)", ylabel="NCC", title="coarse correlation over all lags"
    )
    ax = axes[2]
    ax.plot(
        (cur["medium_offset_s"] - best) * 1e3, cur["medium_corr"], lw=0.9, label="with lead term"
    )
    ax.axvline(0, color="k", lw=0.6, label="chosen")
    ax.axvline(
        (cur["plain_offset_s"] - best) * 1e3, color="r", lw=0.6, ls="--", label="plain yaw-rate fit"
    )
    ax.set(
        xlabel="offset - chosen offset (ms)", ylabel="correlation", title="refinement (5 ms steps)"
    )
    ax.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    with atomic_output(Path(path)) as f:
        f.write(buf.getvalue())
