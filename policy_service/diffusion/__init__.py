"""Diffusion Policy: a 1-D conditional U-Net predicts the noise added to an action chunk, conditioned on
the observation feature and the diffusion step; DDPM (squared-cosine schedule, 100 steps, ε-prediction)
for training, DDPM or DDIM-k for sampling."""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from policy_service.choice import masked_mse
from policy_service.config import DiffusionConfig
from policy_service.diffusion.schedule import NoiseSchedule
from policy_service.diffusion.unet import ConditionalUnet1D


class DiffusionHead(nn.Module):
    def __init__(self, features: int, horizon: int, action_dim: int, config: DiffusionConfig) -> None:
        super().__init__()
        self.shape = (horizon, action_dim)
        self.config = config
        self.net = ConditionalUnet1D(action_dim, features, horizon, config.down_dims, config.kernel_size,
                                     config.groups, config.step_embedding)
        self.schedule = NoiseSchedule(config.train_steps)

    def loss(self, feature: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
             generator: torch.Generator | None = None) -> torch.Tensor:
        noise = torch.randn(target.shape, generator=generator, device=target.device)
        steps = torch.randint(0, self.schedule.steps, (target.shape[0],), generator=generator, device=target.device)
        predicted = self.net(self.schedule.add_noise(target, noise, steps), steps, feature)
        return masked_mse(predicted, noise, valid).mean()

    @torch.no_grad()
    def sample(self, feature: torch.Tensor, sampler: Literal["ddpm", "ddim"] | None = None,
               sampler_steps: int | None = None, generator: torch.Generator | None = None) -> torch.Tensor:
        """A normalised action chunk [B, T, A], denoised from Gaussian noise."""
        sampler = sampler or self.config.sampler
        x = torch.randn((feature.shape[0], *self.shape), generator=generator, device=feature.device)
        for step, previous in self.schedule.timesteps(sampler, sampler_steps or self.config.sampler_steps):
            steps = torch.full((feature.shape[0],), step, dtype=torch.long, device=feature.device)
            noise = self.net(x, steps, feature)
            if sampler == "ddpm":
                x = self.schedule.ddpm_step(x, noise, step, generator)
            else:
                x = self.schedule.ddim_step(x, noise, step, previous)
        return x
