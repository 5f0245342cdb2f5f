"""The 1-D temporal U-Net of Diffusion Policy: convolutions along the chunk's time axis, each residual
block conditioned (FiLM: a per-channel scale and bias) on the diffusion step and the observation feature."""

from __future__ import annotations

import math

import torch
from torch import nn


class StepEmbedding(nn.Module):
    """Sinusoidal embedding of the diffusion step, then a small MLP."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.Mish(), nn.Linear(4 * dim, dim))

    def forward(self, steps: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        frequencies = torch.exp(-math.log(10000.0) * torch.arange(half, device=steps.device) / (half - 1))
        angles = steps.float()[:, None] * frequencies[None]
        return self.mlp(torch.cat([angles.sin(), angles.cos()], dim=-1))


def conv_block(inputs: int, outputs: int, kernel: int, groups: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(inputs, outputs, kernel, padding=kernel // 2), nn.GroupNorm(groups, outputs), nn.Mish())


class ConditionalResidualBlock(nn.Module):
    def __init__(self, inputs: int, outputs: int, condition: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.first = conv_block(inputs, outputs, kernel, groups)
        self.second = conv_block(outputs, outputs, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(condition, 2 * outputs))
        self.residual = nn.Conv1d(inputs, outputs, 1) if inputs != outputs else nn.Identity()

    def forward(self, x: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(condition).unsqueeze(-1).chunk(2, dim=1)
        y = self.second(scale * self.first(x) + bias)
        return y + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """ε-prediction network: (noisy chunk [B, T, A], step [B], feature [B, F]) -> noise [B, T, A]."""

    def __init__(self, action_dim: int, features: int, horizon: int, down_dims: list[int], kernel: int = 5,
                 groups: int = 8, step_dim: int = 128) -> None:
        super().__init__()
        if horizon % 2 ** (len(down_dims) - 1):
            raise ValueError(f"horizon {horizon} must be divisible by 2^{len(down_dims) - 1} "
                             f"for a U-Net of {len(down_dims)} levels")
        self.step_embedding = StepEmbedding(step_dim)
        condition = step_dim + features
        dims = [action_dim, *down_dims]
        block = lambda i, o: ConditionalResidualBlock(i, o, condition, kernel, groups)  # noqa: E731
        self.down = nn.ModuleList()
        for level, (inputs, outputs) in enumerate(zip(dims[:-1], dims[1:])):
            last = level == len(down_dims) - 1
            self.down.append(nn.ModuleList([block(inputs, outputs), block(outputs, outputs),
                                            nn.Identity() if last else nn.Conv1d(outputs, outputs, 3, 2, 1)]))
        self.middle = nn.ModuleList([block(down_dims[-1], down_dims[-1]), block(down_dims[-1], down_dims[-1])])
        self.up = nn.ModuleList()
        reversed_dims = list(reversed(down_dims))
        for level, (inputs, outputs) in enumerate(zip(reversed_dims[:-1], reversed_dims[1:])):
            self.up.append(nn.ModuleList([block(2 * inputs, outputs), block(outputs, outputs),
                                          nn.ConvTranspose1d(outputs, outputs, 4, 2, 1)]))
        self.final = nn.Sequential(conv_block(down_dims[0], down_dims[0], kernel, groups),
                                   nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, noisy: torch.Tensor, steps: torch.Tensor, feature: torch.Tensor) -> torch.Tensor:
        condition = torch.cat([self.step_embedding(steps), feature], dim=-1)
        x = noisy.transpose(1, 2)
        skips = []
        for first, second, downsample in self.down:
            x = second(first(x, condition), condition)
            skips.append(x)
            x = downsample(x)
        for block in self.middle:
            x = block(x, condition)
        for (first, second, upsample), skip in zip(self.up, reversed(skips)):
            x = second(first(torch.cat([x, skip], dim=1), condition), condition)
            x = upsample(x)
        return self.final(x).transpose(1, 2)
