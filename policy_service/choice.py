"""Choice Policy: K proposed action chunks and a score per proposal from one feature, in one forward pass.

Training: every proposal's MSE to the demonstration; the best proposal alone learns from it (winner takes
all), and each score regresses its proposal's detached MSE (or, with ``score_target: log_mse``, its
logarithm: a regression on the MSE itself hardly notices a wrong ranking of two small errors, such as
which arm starts the task). Inference: the proposal with the lowest score. Hard winner-takes-all can leave heads that never win and so never learn. Two remedies, both off
by default: ``wta_epsilon`` > 0 is the relaxed form, where the losers share that weight of the action
loss, which pulls them towards the data; ``min_win_share`` keeps heads that (almost) never won in the last
training epoch out of the selection at inference.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from policy_service.config import ChoiceConfig

SELECTIONS = ("score", "random", "mean", "head")


def masked_mse(prediction: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """MSE over steps and action dimensions, counting only valid (unpadded) steps.
    prediction [..., T, A], target broadcastable to it, valid [B, T] broadcastable over the leading dims."""
    while valid.dim() < prediction.dim() - 1:
        valid = valid.unsqueeze(1)
    squared = (prediction - target) ** 2 * valid.unsqueeze(-1)
    steps = valid.sum(dim=-1).clamp(min=1) * prediction.shape[-1]
    return squared.sum(dim=(-2, -1)) / steps


@dataclass
class ChoiceLoss:
    total: torch.Tensor
    action: torch.Tensor
    score: torch.Tensor
    per_proposal: torch.Tensor  # [B, K] MSE of each proposal, detached
    winner: torch.Tensor  # [B] index of the best proposal


LOG_FLOOR = 1e-6  # log_mse scores regress log(MSE + this): a perfect proposal's target stays finite


def choice_loss(proposals: torch.Tensor, scores: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
                wta_epsilon: float = 0.0, log_scores: bool = False, score_weight: float = 1.0) -> ChoiceLoss:
    """proposals [B, K, T, A], scores [B, K] (``log_scores``: of log(MSE + LOG_FLOOR)), target [B, T, A],
    valid [B, T] (False on padded steps)."""
    errors = masked_mse(proposals, target.unsqueeze(1), valid)  # [B, K]
    winner = errors.detach().argmin(dim=1)
    rows = torch.arange(errors.shape[0], device=errors.device)
    count = errors.shape[1]
    if wta_epsilon > 0 and count > 1:
        weights = torch.full_like(errors, wta_epsilon / (count - 1))
        weights[rows, winner] = 1.0 - wta_epsilon
        action = (weights * errors).sum(dim=1).mean()
    else:
        action = errors[rows, winner].mean()
    wanted = torch.log(errors.detach() + LOG_FLOOR) if log_scores else errors.detach()
    score = ((scores - wanted) ** 2).mean()
    return ChoiceLoss(action + score_weight * score, action, score, errors.detach(), winner)


class ChoiceHead(nn.Module):
    def __init__(self, features: int, horizon: int, action_dim: int, config: ChoiceConfig) -> None:
        super().__init__()
        self.shape = (config.num_proposals, horizon, action_dim)
        self.epsilon = config.wta_epsilon
        outputs = config.num_proposals * horizon * action_dim
        self.proposals = nn.Sequential(nn.Linear(features, config.hidden), nn.ReLU(), nn.Linear(config.hidden, outputs))
        self.scores = nn.Sequential(nn.Linear(features, config.hidden), nn.ReLU(),
                                    nn.Linear(config.hidden, config.num_proposals))
        self.min_win_share = config.min_win_share
        self.log_scores = config.score_target == "log_mse"
        self.score_weight = config.score_weight
        # Share of the last training epoch's samples each proposal won; saved with the weights.
        self.register_buffer("win_share", torch.full((config.num_proposals,), 1.0 / config.num_proposals))

    def selectable(self) -> torch.Tensor | None:
        """Which proposals score-based selection may pick (None: all)."""
        if self.min_win_share <= 0:
            return None
        allowed = self.win_share >= self.min_win_share
        return allowed if allowed.any() else None

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Proposals [B, K, T, A] and scores [B, K] (predicted MSE: lower is better)."""
        scores = self.scores(feature)
        return self.proposals(feature).view(-1, *self.shape), scores.exp() - LOG_FLOOR if self.log_scores else scores

    def loss(self, feature: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> ChoiceLoss:
        proposals = self.proposals(feature).view(-1, *self.shape)
        return choice_loss(proposals, self.scores(feature), target, valid, self.epsilon, self.log_scores,
                           self.score_weight)


def select(proposals: torch.Tensor, scores: torch.Tensor, selection: str = "score", head: int = 0,
           generator: torch.Generator | None = None,
           allowed: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The executed chunk [B, T, A] and the chosen index [B] (-1 for the mean). ``score``: the lowest
    predicted MSE (the policy) among the ``allowed`` proposals [K] (default all); the ablations:
    ``random`` (uniform), ``mean`` (average of the proposals), ``head`` (always proposal ``head``)."""
    batch, count = scores.shape
    rows = torch.arange(batch, device=proposals.device)
    if selection == "score":
        index = (scores if allowed is None else scores.masked_fill(~allowed, float("inf"))).argmin(dim=1)
    elif selection == "random":
        index = torch.randint(0, count, (batch,), generator=generator, device=proposals.device)
    elif selection == "mean":
        return proposals.mean(dim=1), torch.full((batch,), -1, dtype=torch.long, device=proposals.device)
    elif selection == "head":
        if not 0 <= head < count:
            raise ValueError(f"head {head} out of range: the policy has {count} proposals")
        index = torch.full((batch,), head, dtype=torch.long, device=proposals.device)
    else:
        raise ValueError(f"unknown selection {selection!r}; choose from {SELECTIONS}")
    return proposals[rows, index], index
