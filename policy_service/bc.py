"""Behaviour cloning with action chunks: one prediction of T steps, trained by MSE. The baseline that
averages modes: on data with two equally likely behaviours it lands between them."""

from __future__ import annotations

import torch
from torch import nn

from policy_service.choice import masked_mse
from policy_service.config import BCConfig


class BCHead(nn.Module):
    def __init__(self, features: int, horizon: int, action_dim: int, config: BCConfig) -> None:
        super().__init__()
        self.shape = (horizon, action_dim)
        self.mlp = nn.Sequential(nn.Linear(features, config.hidden), nn.ReLU(),
                                 nn.Linear(config.hidden, horizon * action_dim))

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        return self.mlp(feature).view(-1, *self.shape)

    def loss(self, feature: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        return masked_mse(self(feature), target, valid).mean()
