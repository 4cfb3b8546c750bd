"""The optimisers: PyTorch's RMSprop, or RMSProp as TensorFlow 1 had it (the authors' GA3C code).

The two differ where the paper's settings matter: TF1 adds epsilon *inside* the square root
and starts the mean square at 1, PyTorch adds it outside and starts at 0. With the paper's
large epsilon (0.1) a small gradient's step is lr * g / sqrt(ms + 0.1) in TF1, at most
3.2 lr * g, against lr * g / (sqrt(ms) + 0.1) in PyTorch, up to 10 lr * g; and TF1's first
steps are damped while the mean square decays from 1. timm's ``RMSpropTF`` is a port of the
same update; it is written out here (twenty lines) rather than pulling timm and torchvision in.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


class RMSpropTF(torch.optim.Optimizer):
    """``ms = decay ms + (1 - decay) g^2``, ``p -= lr g / sqrt(ms + eps)``, ``ms`` starting at 1; no momentum."""

    def __init__(self, params: Iterable[torch.Tensor], lr: float, alpha: float = 0.99, eps: float = 0.1) -> None:
        super().__init__(params, {"lr": lr, "alpha": alpha, "eps": eps})

    def init_state(self, p: torch.Tensor) -> dict[str, torch.Tensor]:
        """The state of parameter ``p`` before its first step (also created up front for Hogwild sharing)."""
        state = self.state[p]
        if not state:
            state["step"] = torch.zeros(())
            state["square_avg"] = torch.ones_like(p, memory_format=torch.preserve_format)
        return state

    @torch.no_grad()
    def step(self, closure: Any = None) -> None:
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.init_state(p)
                state["step"] += 1
                square_avg = state["square_avg"]
                square_avg.mul_(group["alpha"]).addcmul_(p.grad, p.grad, value=1 - group["alpha"])
                p.addcdiv_(p.grad, square_avg.add(group["eps"]).sqrt_(), value=-group["lr"])
