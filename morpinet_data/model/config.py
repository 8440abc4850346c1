"""D-Net's training hyper-parameters (no numpy, no torch).

Kept apart from :mod:`morpinet_data.model.train` so that loading a pipeline (``plan``,
``windows``: its ``training:`` section is checked there) imports neither.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from morpinet_data.errors import MorpinetError

__all__ = ["TrainConfig"]


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters (the paper's by default)."""

    lr: float = 0.0025
    batch_size: int = 2048
    epochs: int = 300
    seed: int = 210
    scheduler_factor: float = 0.5
    scheduler_patience: int = 20
    min_lr: float = 1e-6
    validation: str = "by-recording"  # or "paper"
    val_recordings: tuple[str, ...] = ("o",)
    val_fraction: float = 0.1
    select: str = "best_val"  # or "last"
    threads: int = 1  # 1 thread: an epoch degrades gracefully on a busy 2-core machine
    # Each batch in this many fixed parts, their gradients on parallel threads (1 part:
    # one backward over the whole batch); part of the result, like the seed.
    batch_split: int = 2
    # "pinned": one numerical path on every x86-64 CPU (morpinet_data.model.numerics),
    # so the weights depend on the settings, not on the CPU model; "native": torch's
    # kernels for this CPU (faster; the weights differ between CPU models).
    numerics: str = "pinned"

    def __post_init__(self) -> None:
        problems = []
        if self.numerics not in ("pinned", "native"):
            problems.append(f"numerics {self.numerics!r}: expected pinned or native")
        if self.lr <= 0 or self.batch_size < 1 or self.epochs < 1:
            problems.append("lr, batch_size and epochs must be positive")
        if not 1 <= self.batch_split <= self.batch_size:
            problems.append("batch_split must be within 1..batch_size")
        if self.validation not in ("paper", "by-recording"):
            problems.append(f"validation {self.validation!r}: expected paper or by-recording")
        if self.select not in ("best_val", "last"):
            problems.append(f"select {self.select!r}: expected best_val or last")
        if not 0 < self.val_fraction < 1:
            problems.append("val_fraction must be within (0, 1)")
        if problems:
            raise ValueError("; ".join(problems))

    @classmethod
    def from_pipeline(cls, section: dict[str, Any], **overrides: Any) -> TrainConfig:
        """From a pipeline's ``training:`` mapping plus explicit overrides."""
        known = set(cls.__dataclass_fields__)
        bad = sorted(set(section) - known)
        if bad:
            raise MorpinetError(
                f"training: unknown key(s) {', '.join(bad)} (expected {', '.join(sorted(known))})"
            )
        values = {**section, **{k: v for k, v in overrides.items() if v is not None}}
        if "val_recordings" in values:
            values["val_recordings"] = tuple(values["val_recordings"])
        return cls(**values)
