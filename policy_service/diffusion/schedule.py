"""The DDPM noise schedule (squared cosine, Nichol & Dhariwal 2021) and its two samplers: DDPM, one
stochastic step per training step, and DDIM (deterministic, η = 0) on an evenly spaced subset of them.
Predicted clean samples are clipped to [-1, 1], the box the action normaliser maps the data into."""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import nn


def squared_cosine_betas(steps: int, offset: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    def alpha_bar(t: float) -> float:
        return math.cos((t + offset) / (1 + offset) * math.pi / 2) ** 2

    return torch.tensor([min(1 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), max_beta) for i in range(steps)],
                        dtype=torch.float64)


class NoiseSchedule(nn.Module):
    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps
        betas = squared_cosine_betas(steps)
        alphas_cumprod = torch.cumprod(1.0 - betas, dim=0)
        # Rebuilt from ``steps`` on load: not part of the checkpoint.
        self.register_buffer("betas", betas.float(), persistent=False)
        self.register_buffer("alphas_cumprod", alphas_cumprod.float(), persistent=False)

    def _cumprod(self, step: int) -> torch.Tensor:
        return self.alphas_cumprod[step] if step >= 0 else torch.ones((), device=self.alphas_cumprod.device)

    def add_noise(self, clean: torch.Tensor, noise: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        alpha_bar = self.alphas_cumprod[steps].view(-1, *([1] * (clean.dim() - 1)))
        return alpha_bar.sqrt() * clean + (1 - alpha_bar).sqrt() * noise

    def timesteps(self, sampler: Literal["ddpm", "ddim"], count: int) -> list[tuple[int, int]]:
        """(step, the step it goes to) pairs, from noisiest to clean (-1 is the clean sample)."""
        if sampler == "ddpm":
            steps = list(range(self.steps - 1, -1, -1))
        else:
            if not 1 <= count <= self.steps:
                raise ValueError(f"DDIM needs 1..{self.steps} steps, got {count}")
            stride = self.steps // count
            steps = [i * stride for i in range(count - 1, -1, -1)]
        return list(zip(steps, steps[1:] + [-1]))

    def _clean(self, x: torch.Tensor, noise: torch.Tensor, alpha_bar: torch.Tensor) -> torch.Tensor:
        return ((x - (1 - alpha_bar).sqrt() * noise) / alpha_bar.sqrt()).clamp(-1.0, 1.0)

    def ddpm_step(self, x: torch.Tensor, noise: torch.Tensor, step: int,
                  generator: torch.Generator | None = None) -> torch.Tensor:
        alpha_bar, previous = self._cumprod(step), self._cumprod(step - 1)
        beta = self.betas[step]
        clean = self._clean(x, noise, alpha_bar)
        mean = (previous.sqrt() * beta / (1 - alpha_bar)) * clean + ((1 - beta).sqrt() * (1 - previous) / (1 - alpha_bar)) * x
        if step == 0:
            return mean
        variance = ((1 - previous) / (1 - alpha_bar) * beta).clamp(min=1e-20)
        return mean + variance.sqrt() * torch.randn(x.shape, generator=generator, device=x.device)

    def ddim_step(self, x: torch.Tensor, noise: torch.Tensor, step: int, to_step: int) -> torch.Tensor:
        alpha_bar, target = self._cumprod(step), self._cumprod(to_step)
        clean = self._clean(x, noise, alpha_bar)
        noise = (x - alpha_bar.sqrt() * clean) / (1 - alpha_bar).sqrt()  # consistent with the clipped sample
        return target.sqrt() * clean + (1 - target).sqrt() * noise
