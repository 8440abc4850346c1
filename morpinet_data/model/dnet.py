"""D-Net: the MoRPINet distance regressor, exactly as published.

Input: (B, 6, 24) float32 windows, channels-first: accel x, y, z (m/s^2) then gyro
x, y, z (rad/s), body frame (x forward, y right, z down), uncalibrated. Output:
(B, 1) distance travelled over the window's two RTK epochs, metres.

Layers (names match the published ``Dnet_weights.pth`` state_dict):
Conv1d(6 -> 7, kernel 2) + ReLU -> flatten (7 x 23 = 161) -> dropout 0.1,
concatenated with the flattened raw input (144) -> 305 -> fc1 512 -> dropout 0.5
-> LayerNorm -> ReLU -> fc2 32 -> dropout 0.5 -> LayerNorm -> ReLU -> fc3 1.

Speed (training on 2 shared cores): fc1 is applied as two products, one on the
convolution features and one on the raw input, so backpropagation computes no
gradient for the raw input (the layer, its ``fc1.weight`` of 512 x 305 and its
output are the published ones); the first is accumulated onto the second in one
``addmm`` (no separate sum of two 2048 x 512 products: the same floats, bit for bit,
and less work). Dropout masks come from the model's own seeded
PCG64 generator (:meth:`DNet.seed_dropout`): one random bit per element for
p = 0.5 and a float32 uniform compared with p otherwise; ``torch.bernoulli`` was
36% of a CPU training step, these masks about 5% of it. Same seed, same masks, same
weights.
"""

from __future__ import annotations

import logging
import struct
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn
from torch.nn import functional

from morpinet_data.errors import InputFormatError, error_detail, reads_file

__all__ = ["DNet", "dropout_mask", "dropout_noise", "load_state_dict_file", "mask_from_noise"]

log = logging.getLogger(__name__)


def dropout_noise(rng: np.random.Generator, shape: tuple[int, ...], p: float) -> npt.NDArray[Any]:
    """The draws behind :func:`dropout_mask`: ``p = 0.5``: one random bit per element
    (packed, 8 per byte drawn); any other ``p``: one float32 uniform per element."""
    n = int(np.prod(shape))
    if p == 0.5:
        return np.frombuffer(rng.bytes((n + 7) // 8), dtype=np.uint8)
    return rng.random(n, dtype=np.float32)


def mask_from_noise(
    noise: npt.NDArray[Any], shape: tuple[int, ...], p: float, rows: tuple[int, int] | None = None
) -> torch.Tensor:
    """:func:`dropout_mask`'s multiplier from its draws (:func:`dropout_noise`); ``rows``
    ``(a, b)``: only rows ``a:b`` of ``shape[0]`` (the same values as slicing the whole)."""
    width = int(np.prod(shape[1:]))
    a, b = rows if rows is not None else (0, shape[0])
    lo, hi = a * width, b * width
    keep: npt.NDArray[np.generic]
    if p == 0.5:
        first = lo // 8
        bits = np.unpackbits(noise[first : (hi + 7) // 8])
        keep = bits[lo - 8 * first : hi - 8 * first]
    else:
        keep = noise[lo:hi] >= np.float32(p)
    mult = keep.astype(np.float32)
    mult *= np.float32(1.0 / (1.0 - p))
    return torch.from_numpy(mult.reshape((b - a, *shape[1:])))


def dropout_mask(rng: np.random.Generator, shape: tuple[int, ...], p: float) -> torch.Tensor:
    """Inverted-dropout multiplier of ``shape``: 0 with probability ``p``, else 1 / (1 - p).

    ``p = 0.5`` uses one random bit per element (8 per byte drawn), any other
    ``p`` one float32 uniform per element; both from ``rng`` only.
    """
    return mask_from_noise(dropout_noise(rng, shape, p), shape, p)


class DNet(nn.Module):
    """The published D-Net (see the module docstring)."""

    def __init__(
        self,
        channels: int = 6,
        samples: int = 24,
        conv_out: int = 7,
        hidden: int = 512,
        hidden2: int = 32,
    ) -> None:
        super().__init__()
        self.conv1 = nn.Conv1d(channels, conv_out, kernel_size=2)
        self.conv_width = conv_out * (samples - 1)
        self.fc1 = nn.Linear(self.conv_width + channels * samples, hidden)
        self.ln1 = nn.LayerNorm(hidden)
        self.fc2 = nn.Linear(hidden, hidden2)
        self.ln2 = nn.LayerNorm(hidden2)
        self.fc3 = nn.Linear(hidden2, 1)
        self.dropout_p = (0.1, 0.5, 0.5)
        # Data-parallel training (train_ray): (global batch rows, rank, world). Each worker
        # then draws the whole batch's masks from the shared stream and keeps its rows
        # ``rank::world``, so the masks are those of one process training on the batch.
        self.dropout_rows: tuple[int, int, int] | None = None
        self.seed_dropout(0)

    def seed_dropout(self, seed: int) -> None:
        """Restart the dropout masks' generator (PCG64) from ``seed``."""
        self._rng = np.random.Generator(np.random.PCG64(seed))

    @property
    def dropout_state(self) -> dict[str, Any]:
        """The dropout generator's state (PCG64 ``bit_generator.state``), for checkpoints."""
        state: dict[str, Any] = dict(self._rng.bit_generator.state)
        return state

    @dropout_state.setter
    def dropout_state(self, state: dict[str, Any]) -> None:
        self._rng.bit_generator.state = state

    def _widths(self) -> tuple[int, int, int]:
        return (self.conv_width, self.fc1.out_features, self.fc2.out_features)

    def draw_masks(self, rows: int) -> list[torch.Tensor]:
        """The dropout multipliers of a training batch of ``rows`` windows, as forward
        draws them: conv features (rows, 161), fc1 (rows, 512), fc2 (rows, 32), in that
        order, from the model's generator (:meth:`draw_noise`, then :meth:`masks_for`)."""
        if self.dropout_rows is None:
            return self.masks_for(self.draw_noise(rows), rows, (0, rows))
        total, rank, world = self.dropout_rows
        return [m[rank::world] for m in self.masks_for(self.draw_noise(total), total, (0, total))]

    def draw_noise(self, rows: int) -> list[npt.NDArray[Any]]:
        """The draws of :meth:`draw_masks` (the same generator steps), for
        :meth:`masks_for`: a batch cut into parts draws once and each part makes the
        masks of its own rows (see :func:`morpinet_data.model.train.train_dnet`)."""
        return [
            dropout_noise(self._rng, (rows, w), p)
            for w, p in zip(self._widths(), self.dropout_p, strict=True)
        ]

    def masks_for(
        self, noise: list[npt.NDArray[Any]], rows: int, part: tuple[int, int]
    ) -> list[torch.Tensor]:
        """Rows ``part`` (a, b) of the masks :meth:`draw_masks` gives for ``noise``."""
        return [
            mask_from_noise(z, (rows, w), p, part)
            for z, w, p in zip(noise, self._widths(), self.dropout_p, strict=True)
        ]

    def forward(self, x: torch.Tensor, masks: list[torch.Tensor] | None = None) -> torch.Tensor:
        """(B, 6, 24) windows -> (B, 1) distance, metres.

        In training mode, dropout uses ``masks`` (:meth:`draw_masks` rows for ``x``),
        else masks drawn here; in eval mode there is no dropout.
        """
        if not self.training:
            masks = None
        elif masks is None:
            masks = self.draw_masks(int(x.shape[0]))
        conv = torch.relu(self.conv1(x)).flatten(1)
        if masks is not None:
            conv = conv * masks[0]
        w = self.fc1.weight
        h = torch.addmm(
            functional.linear(x.flatten(1), w[:, self.conv_width :], self.fc1.bias),
            conv,
            w[:, : self.conv_width].t(),
        )
        if masks is not None:
            h = h * masks[1]
        h = self.fc2(torch.relu(self.ln1(h)))
        if masks is not None:
            h = h * masks[2]
        out: torch.Tensor = self.fc3(torch.relu(self.ln2(h)))
        return out


@reads_file("torch state_dict (D-Net weights)")
def load_state_dict_file(path: Path, numerics: str = "pinned") -> DNet:
    """A :class:`DNet` with the weights of a bare state_dict file (e.g. the published one).

    ``numerics``: ``pinned`` (default) runs this process's inference on the pinned
    kernels (:func:`morpinet_data.model.numerics.pin_kernels`: the same distances on every
    x86-64 CPU) where torch here has not yet fixed others, else logs a warning and runs
    torch's; ``native``: torch's kernels for this CPU.

    Raises:
        InputFormatError: unreadable file, or keys/shapes that are not D-Net's.
    """
    if numerics == "pinned":
        from morpinet_data.model.numerics import NumericsError, pin_kernels

        try:
            pin_kernels()
        except NumericsError as exc:
            log.warning("D-Net inference on this CPU's own kernels: %s", exc)
    try:
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, ValueError, EOFError, struct.error) as exc:
        raise InputFormatError(
            path, None, f"not a readable torch state_dict ({error_detail(exc)})"
        ) from None
    if not isinstance(state, dict):
        raise InputFormatError(
            path, None, f"found a {type(state).__name__}, expected a state_dict (name -> tensor)"
        )
    model = DNet()
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise InputFormatError(
            path, None, f"not D-Net weights: {error_detail(exc, last_line=True)}"
        ) from None
    model.eval()
    return model
