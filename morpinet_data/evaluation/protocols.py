"""What the batch evaluation and the streaming navigator share: the two protocols' heading,
the D-Net distances and the errors each protocol averages.

See :mod:`morpinet_data.evaluation.evaluate` for the protocols themselves.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from morpinet_data.core.modes import EvalProtocol, HeadingFilter
from morpinet_data.dataset.pipeline import EvalConfig
from morpinet_data.nav.dead_reckoning import position_errors
from morpinet_data.nav.heading import (
    HONEST_FUSION,
    PUBLISHER_FUSION,
    fusion_yaw_ccw,
    madgwick_yaw_ccw,
    window_mean,
    wrap_pi,
)

if TYPE_CHECKING:
    import torch

__all__ = [
    "compared_errors",
    "heading_series",
    "predict_distances",
    "protocol_of",
    "publisher_psi0",
    "static_block",
    "window_headings",
]

Array = npt.NDArray[np.float64]


def protocol_of(cfg: EvalConfig) -> EvalProtocol:
    """The protocol ``cfg`` names (a member: :class:`EvalConfig` converts its strings)."""
    return cfg.protocol


def static_block(metadata: Mapping[str, Mapping[str, str]], seconds: float) -> slice | None:
    """Sample range of the last ``seconds`` of the static span before the motion, if any,
    from a synced MCAP's metadata records alone (its ``sync_report`` spans)."""
    report = metadata.get("sync_report")
    if not report:
        return None
    spans = json.loads(report.get("spans", "[]"))
    static = [s for s in spans if s["kind"] == "static"]
    if not static:
        return None
    end = 12 * static[0]["end_epoch"]
    start = max(12 * static[0]["start_epoch"], end - round(seconds * 120))
    return slice(start, end) if end - start >= 120 else None


def heading_series(imu: Array, cfg: EvalConfig, settle_from_start: bool) -> Array:
    """Filter yaw (rad, counter-clockwise, unwrapped) after each sample of ``imu`` (N, 6)."""
    if cfg.heading is HeadingFilter.MADGWICK:
        return madgwick_yaw_ccw(imu[:, :3], imu[:, 3:], cfg.rate_hz, cfg.level_samples)
    return fusion_yaw_ccw(
        imu[:, :3],
        imu[:, 3:],
        cfg.rate_hz,
        None if settle_from_start else cfg.level_samples,
        PUBLISHER_FUSION if protocol_of(cfg) is EvalProtocol.PUBLISHER else HONEST_FUSION,
    )


def publisher_psi0(d_north_m: float, d_east_m: float) -> float:
    """The publisher's initial heading: atan2(dN, dE) rounded to 4 decimals, in [0, 2pi) rad."""
    psi = round(float(np.arctan2(d_north_m, d_east_m)), 4)
    return psi + 2 * np.pi if psi < 0 else psi


def window_headings(
    yaw: Array,
    start_samples: npt.NDArray[np.int64],
    psi0_rad: float,
    cfg: EvalConfig,
    samples: int,
    stride_samples: int,
) -> Array:
    """Heading (rad, from East toward North) of each window, for dead reckoning.

    ``yaw`` is :func:`heading_series`; ``psi0_rad`` the GT heading of the first
    window (``publisher``: :func:`publisher_psi0`). See
    :mod:`morpinet_data.evaluation.evaluate` for the two protocols.
    """
    s0 = int(start_samples[0])
    if protocol_of(cfg) is EvalProtocol.PUBLISHER:
        ref = float(yaw[s0 - 1]) if s0 > 0 else 0.0  # the attitude before the first sample
        psi = window_mean(wrap_pi(yaw - ref + psi0_rad), start_samples, samples, 1, stride_samples)
        psi[0] = psi0_rad
        return psi
    rel = yaw - yaw[s0]
    return psi0_rad + window_mean(
        rel, start_samples, samples, cfg.lookahead_windows, stride_samples
    )


def predict_distances(
    model: torch.nn.Module, imu: Array, start_epoch: npt.NDArray[np.int64]
) -> Array:
    """D-Net distance (m) of each window starting at RTK epoch ``start_epoch`` (24 samples)."""
    import torch

    idx = (12 * start_epoch)[:, None] + np.arange(24)
    x = torch.from_numpy(np.ascontiguousarray(imu.astype(np.float32)[idx].transpose(0, 2, 1)))
    with torch.no_grad():
        out: Array = model(x).squeeze(1).double().numpy()
    return out


def compared_errors(est_en_m: Array, gt_en_m: Array, protocol: str) -> Array:
    """Horizontal position errors (m) that the protocol averages.

    ``honest``: at every window end. ``publisher``: the start point (error 0) and
    every window end but the last.
    """
    e = position_errors(est_en_m, gt_en_m)
    if EvalProtocol(protocol) is EvalProtocol.PUBLISHER:
        return np.concatenate([[0.0], e[:-1]])
    return e
