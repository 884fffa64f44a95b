"""Per-channel input normalisation stored in the model (training-split mean/std as buffers).

Teacher and student both derive from this, so every artifact made from either takes raw physical
units: the statistics travel with the weights, never as a side file a deployment could mismatch.
"""

from __future__ import annotations

import torch
from torch import nn


class InputNormalization(nn.Module):
    def __init__(self, n_channels: int):
        super().__init__()
        self.register_buffer("in_mean", torch.zeros(n_channels))
        self.register_buffer("in_std", torch.ones(n_channels))

    @torch.no_grad()
    def set_normalization(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        n = self.in_mean.numel()
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(-1)
        std = torch.as_tensor(std, dtype=torch.float32).reshape(-1)
        if mean.numel() != n or std.numel() != n:
            raise ValueError(f"normalisation needs {n} channels, got {mean.numel()}/{std.numel()}")
        if not torch.all(std > 0) or not torch.all(torch.isfinite(mean)):
            raise ValueError("normalisation std must be > 0 and mean finite for every channel")
        self.in_mean.copy_(mean)
        self.in_std.copy_(std)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.in_mean) / self.in_std  # (B, T, C)
