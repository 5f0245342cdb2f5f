"""Do the Choice Policy's proposals follow the demonstrators' strategies? For the episodes of each value
of a strategy field (which hand slid the plate, which rack slot), how often each proposal is the best
one (the winner, as in training) and how often it is the one executed (the lowest score)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policy_service.checkpoint import load_policy
from policy_service.choice import masked_mse
from policy_service.dataset import observation_keys, to_tensors
from services.recording.episodes import DatasetReader
from services.recording.sampler import WindowSampler


def proposals_by_strategy(run: str | Path, data: str | Path, key: str, windows: int = 256,
                          batch_size: int = 64) -> dict[str, dict[str, Any]]:
    """strategy value -> {episodes, windows, wins: share per proposal, executed: share per proposal},
    over ``windows`` evenly spaced windows of that value's episodes."""
    network, meta = load_policy(run)
    config = meta.config
    if config.policy != "choice":
        raise ValueError(f"{run} is a {config.policy} policy: only the Choice Policy has proposals")
    reader = DatasetReader(data)
    groups: dict[str, list[int]] = defaultdict(list)
    for index in reader.episode_indices():
        strategy = reader.episode_meta(index).strategy
        value = strategy.get(key) if isinstance(strategy, dict) else strategy if key == "strategy" else None
        if value is None:
            fields = sorted(strategy) if isinstance(strategy, dict) else ["strategy"] if strategy else []
            raise ValueError(f"{data}: episode {index} has no strategy field {key!r}; it has {fields or 'none'}")
        groups[str(value)].append(index)
    keys = observation_keys(config)
    heads = config.choice.num_proposals
    out = {}
    for value, episodes in sorted(groups.items()):
        sampler = WindowSampler(reader, config.horizon, keys, config.action_keys, episodes)
        indices = np.unique(np.linspace(0, len(sampler) - 1, min(windows, len(sampler))).astype(np.int64))
        wins, executed = torch.zeros(heads), torch.zeros(heads)
        for start in range(0, len(indices), batch_size):
            batch = to_tensors(sampler.batch(indices[start:start + batch_size]), config)
            chosen = network.act(batch["observation"])
            normalize = network.action_normalizer
            error = masked_mse(normalize(chosen.proposals), normalize(batch["action"]).unsqueeze(1), batch["valid"])
            wins += torch.bincount(error.argmin(dim=1), minlength=heads)
            executed += torch.bincount(chosen.index, minlength=heads)
        out[value] = {"episodes": len(episodes), "windows": len(indices),
                      "wins": (wins / len(indices)).tolist(), "executed": (executed / len(indices)).tolist()}
    return out
