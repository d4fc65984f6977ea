"""Exponential moving average of a model's weights (paper Sec. V-C: the EMA is used for every evaluation).

Written here rather than diffusers' EMAModel because the shadow must cover the whole state dict
(BatchNorm running statistics included) so that ``ema.safetensors`` loads straight into a model.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import torch
from torch import nn


class EMA:
    """shadow <- d * shadow + (1 - d) * weights after each optimizer step.

    With ``warmup`` the decay is min(decay, (1 + n) / (10 + n)) at update n, so the average forgets
    the random initialisation within the first few hundred steps.
    """

    def __init__(self, model: nn.Module, decay: float = 0.9999, warmup: bool = True):
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"EMA decay must be in [0, 1), got {decay}")
        self.decay = decay
        self.warmup = warmup
        self.num_updates = 0
        self.shadow: dict[str, torch.Tensor] = {k: v.detach().clone() for k, v in model.state_dict().items()}

    def current_decay(self) -> float:
        n = self.num_updates
        return min(self.decay, (1 + n) / (10 + n)) if self.warmup else self.decay

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        d = self.current_decay()
        for k, v in model.state_dict().items():
            s = self.shadow[k]
            if s.is_floating_point():
                s.lerp_(v.detach().to(s.dtype), 1.0 - d)
            else:  # integer buffers (BatchNorm's num_batches_tracked) are copied
                s.copy_(v)
        self.num_updates += 1

    def state_dict(self) -> dict[str, Any]:
        """Everything but the shadow weights, which are stored as ema.safetensors."""
        return {"decay": self.decay, "warmup": self.warmup, "num_updates": self.num_updates}

    def load_state_dict(self, state: dict[str, Any], shadow: dict[str, torch.Tensor] | None = None) -> None:
        self.decay, self.warmup, self.num_updates = float(state["decay"]), bool(state["warmup"]), int(
            state["num_updates"])
        if shadow is not None:
            missing = set(self.shadow) ^ set(shadow)
            if missing:
                raise KeyError(f"EMA weights do not match the model: {sorted(missing)[:3]}")
            for k, v in shadow.items():
                self.shadow[k].copy_(v)

    @torch.no_grad()
    def copy_to(self, model: nn.Module) -> None:
        model.load_state_dict(self.shadow)

    @contextlib.contextmanager
    def applied(self, model: nn.Module) -> Iterator[nn.Module]:
        """Temporarily swap the EMA weights into ``model`` (for sampling / validation)."""
        live = {k: v.detach().clone() for k, v in model.state_dict().items()}
        self.copy_to(model)
        try:
            yield model
        finally:
            model.load_state_dict(live)
