"""What a training run returns, in or out of this process (a leaf: no torch at import)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from morpinet_data.model.dnet import DNet

__all__ = ["TrainResult"]


@dataclass
class TrainResult:
    """What training produced: the model, its curve and metrics."""

    model: DNet
    curve: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    val_metrics: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    windows: dict[str, int] = field(default_factory=dict)
    resumed_from: int = 0  # epochs restored from a checkpoint (0: a fresh run)
    numerics: dict[str, Any] | None = None  # the numerical path in force (NumericsState)
