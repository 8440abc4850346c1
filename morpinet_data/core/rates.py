"""The sampling grid every stage shares (no numpy: the pipeline planner imports it)."""

from __future__ import annotations

__all__ = ["SAMPLES_PER_EPOCH"]

SAMPLES_PER_EPOCH = 12  # IMU samples (120 Hz) per RTK epoch (10 Hz)
