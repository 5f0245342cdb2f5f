"""Normalisation statistics, fitted on the training episodes and kept as buffers of the network, so they
travel inside its checkpoint and serving uses exactly what training used.

State is standardised (mean 0, std 1). Actions are mapped to [-1, 1] per dimension by their range, which
Diffusion Policy needs (its samples are clipped to that box) and the regression heads do not mind.
Dimensions that never move (a range or std near zero) keep scale 1 instead of blowing up.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

MIN_SCALE = 1e-3


class Standardizer(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def fit(self, values: np.ndarray) -> None:
        values = values.reshape(-1, values.shape[-1]).astype(np.float64)
        std = values.std(axis=0)
        self.mean.copy_(torch.from_numpy(values.mean(axis=0)))
        self.std.copy_(torch.from_numpy(np.where(std < MIN_SCALE, 1.0, std)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class RangeNormalizer(nn.Module):
    """x -> [-1, 1] by the per-dimension [low, high] of the training data; ``unnormalize`` inverts it."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("center", torch.zeros(dim))
        self.register_buffer("half_range", torch.ones(dim))

    def fit(self, values: np.ndarray) -> None:
        values = values.reshape(-1, values.shape[-1]).astype(np.float64)
        low, high = values.min(axis=0), values.max(axis=0)
        half = (high - low) / 2.0
        self.center.copy_(torch.from_numpy((high + low) / 2.0))
        self.half_range.copy_(torch.from_numpy(np.where(half < MIN_SCALE, 1.0, half)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.center) / self.half_range

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.half_range + self.center
