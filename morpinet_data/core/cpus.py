"""How many CPUs this process may use: the cap of every pool of threads or processes."""

from __future__ import annotations

import os

__all__ = ["usable_cpus"]


def usable_cpus(at_most: int) -> int:
    """CPUs this process may run on (its affinity where the OS has one), capped at ``at_most``."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, min(n, at_most))
