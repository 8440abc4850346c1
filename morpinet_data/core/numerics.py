"""Small numerical kernels shared by the stages (vectorized, no loops over samples)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["cumtrapz"]

Array = npt.NDArray[np.float64]


def cumtrapz(y: Array, step: float | Array) -> Array:
    """Cumulative trapezoidal integral along axis 0, starting at 0.

    Args:
        y: (N,) or (N, K) samples.
        step: the sample spacing (seconds), a constant or the (N - 1,) steps.
    """
    y = np.asarray(y, dtype=np.float64)
    d = np.asarray(step, dtype=np.float64)
    if d.ndim == 1 and y.ndim > 1:
        d = d.reshape(-1, *([1] * (y.ndim - 1)))
    out = np.zeros_like(y)
    np.cumsum((y[1:] + y[:-1]) * 0.5 * d, axis=0, out=out[1:])
    return out
