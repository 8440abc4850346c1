"""Adam for the pinned numerical path: torch's update, its bias corrections without libm.

``torch.optim.Adam`` (the single-tensor update, as on the CPU) computes each step's bias
corrections ``1 - beta1 ** t`` and ``sqrt(1 - beta2 ** t)`` as Python float powers, that
is with the C library's ``pow``, which glibc dispatches by instruction set (an FMA and a
plain variant, whose last bits differ for some ``t``). :class:`PinnedAdam` makes the same
update with ``beta ** t`` as a product of float64 squarings (IEEE multiplications: the
same bits on every CPU) and the square root as ``math.sqrt`` (correctly rounded). Its
state (``step``, ``exp_avg``, ``exp_avg_sq``) and ``state_dict`` are torch's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import torch

from morpinet_data.model.numerics import power

__all__ = ["PinnedAdam"]


class PinnedAdam(torch.optim.Adam):
    """``torch.optim.Adam`` (no weight decay, amsgrad or maximize) with bias corrections
    from :func:`power` and ``math.sqrt`` (see the module docstring)."""

    def __init__(self, params: Iterable[torch.Tensor], lr: float) -> None:
        super().__init__(params, lr=lr, foreach=False, fused=False)

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:  # type: ignore[override]
        """One update of every parameter that has a gradient (as torch's single-tensor
        Adam: ``lerp`` of the first moment, ``mul``/``addcmul`` of the second, then
        ``addcdiv`` of the parameter)."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            lr, eps = float(group["lr"]), float(group["eps"])
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    state["step"] = torch.tensor(0.0, dtype=torch.float32)
                    state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                grad, exp_avg, exp_avg_sq = p.grad, state["exp_avg"], state["exp_avg_sq"]
                state["step"] += 1
                exp_avg.lerp_(grad, 1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                t = int(state["step"].item())
                bias_correction1 = 1 - power(beta1, t)
                bias_correction2 = 1 - power(beta2, t)
                step_size = lr / bias_correction1
                denom = (exp_avg_sq.sqrt() / math.sqrt(bias_correction2)).add_(eps)
                p.addcdiv_(exp_avg, denom, value=-step_size)
        return loss
