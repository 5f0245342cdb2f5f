"""A policy network: normalisers, the observation encoder and one action head (Choice, BC or Diffusion).
It takes raw observations and raw actions; normalisation happens inside, with statistics that are part
of its weights."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from policy_service.bc import BCHead
from policy_service.choice import ChoiceHead, masked_mse, select
from policy_service.config import PolicyConfig
from policy_service.diffusion import DiffusionHead
from policy_service.encoders import ObservationEncoder
from policy_service.normalize import RangeNormalizer, Standardizer


@dataclass
class Action:
    """What the network proposes for a batch, in raw (unnormalised) units."""

    chunk: torch.Tensor  # [B, T, A] the chunk to execute
    proposals: torch.Tensor | None = None  # Choice: [B, K, T, A]
    scores: torch.Tensor | None = None  # Choice: [B, K] predicted MSE (normalised units)
    index: torch.Tensor | None = None  # Choice: [B] the executed proposal (-1: their mean)


@dataclass
class LossTerms:
    total: torch.Tensor
    parts: dict[str, torch.Tensor] = field(default_factory=dict)
    winner: torch.Tensor | None = None  # Choice: [B] the best proposal of each sample


class PolicyNetwork(nn.Module):
    def __init__(self, config: PolicyConfig, state_dim: int, action_dim: int, auxiliary_dim: int = 0,
                 relative_dim: int = 0) -> None:
        """``relative_dim``: with config.relative_actions, the leading action values predicted relative to
        the leading state values (the upper-body joints)."""
        super().__init__()
        self.config = config
        self.relative_dim = relative_dim if config.relative_actions else 0
        self.state_dim, self.action_dim = state_dim, action_dim
        self.state_normalizer = Standardizer(state_dim)
        self.action_normalizer = RangeNormalizer(action_dim)
        self.encoder = ObservationEncoder(config.encoder, state_dim)
        # Training-only supervision: the camera features regress the (standardised) auxiliary arrays.
        self.auxiliary_normalizer = Standardizer(auxiliary_dim) if auxiliary_dim else None
        self.auxiliary = nn.Linear(self.encoder.camera_features, auxiliary_dim) if auxiliary_dim else None
        features, horizon = self.encoder.features, config.horizon
        if config.policy == "choice":
            self.head: nn.Module = ChoiceHead(features, horizon, action_dim, config.choice)
        elif config.policy == "bc":
            self.head = BCHead(features, horizon, action_dim, config.bc)
        else:
            self.head = DiffusionHead(features, horizon, action_dim, config.diffusion)

    @property
    def device(self) -> torch.device:
        """Where the network's weights are (every batch must be there too)."""
        return self.action_normalizer.center.device

    def encode(self, observation: dict[str, torch.Tensor], generator: torch.Generator | None = None) -> torch.Tensor:
        inputs = dict(observation)
        if "state" in inputs:
            state = inputs["state"]
            config = self.config.encoder
            if self.training and config.state_noise:
                state = state + config.state_noise * torch.randn(state.shape, generator=generator, device=state.device)
            state = self.state_normalizer(state)
            if self.training and config.state_dropout:
                kept = torch.rand(len(state), 1, generator=generator, device=state.device) >= config.state_dropout
                state = state * kept  # a dropped sample reads the training mean
            inputs["state"] = state
        return self.encoder(inputs, generator)

    def loss(self, observation: dict[str, torch.Tensor], action: torch.Tensor, valid: torch.Tensor,
             generator: torch.Generator | None = None, auxiliary: torch.Tensor | None = None) -> LossTerms:
        feature = self.encode(observation, generator)
        target = self.action_normalizer(self._to_relative(action, observation))
        if self.config.policy == "choice":
            terms = self.head.loss(feature, target, valid)
            result = LossTerms(terms.total, {"action": terms.action, "score": terms.score}, terms.winner)
        elif self.config.policy == "bc":
            result = LossTerms(self.head.loss(feature, target, valid))
        else:
            result = LossTerms(self.head.loss(feature, target, valid, generator))
        if self.auxiliary is not None and auxiliary is not None:
            predicted = self.auxiliary(feature[:, :self.encoder.camera_features])
            error = ((predicted - self.auxiliary_normalizer(auxiliary)) ** 2).mean()
            result.parts["auxiliary"] = error
            result.total = result.total + self.config.encoder.auxiliary_weight * error
        return result

    @torch.no_grad()
    def act(self, observation: dict[str, torch.Tensor], selection: str = "score", head: int = 0,
            sampler: str | None = None, sampler_steps: int | None = None,
            generator: torch.Generator | None = None) -> Action:
        feature = self.encode(observation)

        def unnormalize(x: torch.Tensor) -> torch.Tensor:
            return self._to_absolute(self.action_normalizer.unnormalize(x), observation)

        if self.config.policy == "choice":
            proposals, scores = self.head(feature)
            chunk, index = select(proposals, scores, selection, head, generator, self.head.selectable())
            return Action(unnormalize(chunk), unnormalize(proposals), scores, index)
        if self.config.policy == "bc":
            return Action(unnormalize(self.head(feature)))
        return Action(unnormalize(self.head.sample(feature, sampler, sampler_steps, generator)))

    def _offset(self, chunk: torch.Tensor, observation: dict[str, torch.Tensor]) -> torch.Tensor:
        """The observed joint positions under the relative part of ``chunk`` ([B, T, A] or [B, K, T, A])."""
        offset = torch.zeros(chunk.shape[0], chunk.shape[-1], device=chunk.device)
        offset[:, :self.relative_dim] = observation["state"][:, :self.relative_dim]
        return offset.view(chunk.shape[0], *([1] * (chunk.dim() - 2)), chunk.shape[-1])

    def _to_relative(self, action: torch.Tensor, observation: dict[str, torch.Tensor]) -> torch.Tensor:
        return action - self._offset(action, observation) if self.relative_dim else action

    def _to_absolute(self, chunk: torch.Tensor, observation: dict[str, torch.Tensor]) -> torch.Tensor:
        return chunk + self._offset(chunk, observation) if self.relative_dim else chunk

    def normalized_mse(self, chunk: torch.Tensor, action: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """[B] MSE between raw chunks, measured in normalised action units (comparable across dimensions)."""
        normalize = self.action_normalizer
        return masked_mse(normalize(chunk), normalize(action), valid)
