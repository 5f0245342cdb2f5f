"""A trained policy as a function: raw observations (numpy, as the dataset and the bus carry them) in,
an action chunk in robot units out. Holds the selection rule (Choice and its ablations) and the sampler
(Diffusion); knows nothing of the bus."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import torch

from policy_service.checkpoint import PolicyMeta, load_policy
from policy_service.choice import SELECTIONS
from policy_service.dataset import to_tensors
from policy_service.device import resolve_device
from policy_service.encoders import image_key
from policy_service.network import PolicyNetwork


@dataclass
class Prediction:
    chunk: np.ndarray  # [T, A] in robot units: the action keys concatenated
    proposals: np.ndarray | None = None  # Choice: [K, T, A]
    scores: np.ndarray | None = None  # Choice: [K], predicted MSE (lower is better)
    index: int | None = None  # Choice: the executed proposal (-1: their mean)


class Policy:
    def __init__(self, network: PolicyNetwork, meta: PolicyMeta, selection: str = "score", head: int = 0,
                 sampler: str | None = None, sampler_steps: int | None = None, seed: int = 0,
                 device: str | torch.device = "cpu") -> None:
        """``device`` (cpu, cuda, cuda:N, auto): where the network runs; observations go in and chunks come out
        as numpy on the CPU either way."""
        if selection not in SELECTIONS:
            raise ValueError(f"unknown selection {selection!r}; choose from {SELECTIONS}")
        if selection != "score" and meta.config.policy != "choice":
            raise ValueError(f"selection {selection!r} is an ablation of the Choice Policy; this is {meta.config.policy}")
        if selection == "head" and not 0 <= head < meta.config.choice.num_proposals:
            raise ValueError(f"head {head} out of range: the policy has {meta.config.choice.num_proposals} proposals")
        device = resolve_device(device)
        self.network = network.to(device).eval()
        self.meta = meta
        self.config = meta.config
        self.selection, self.head = selection, head
        self.sampler, self.sampler_steps = sampler, sampler_steps
        self.generator = torch.Generator(device=device).manual_seed(seed)  # draws only on its own device

    @classmethod
    def load(cls, path: str | Path, **options: object) -> Policy:
        network, meta = load_policy(path)
        return cls(network, meta, **options)

    @property
    def cameras(self) -> dict[str, str]:
        return self.config.encoder.cameras

    def action_slices(self) -> dict[str, slice]:
        """Where each action key sits in the action vector."""
        out, start = {}, 0
        for key, width in self.meta.action_dims.items():
            out[key] = slice(start, start + width)
            start += width
        return out

    def check(self, observation: Mapping[str, np.ndarray]) -> None:
        """ValueError naming the first input that is missing or of the wrong shape."""
        for key, width in self.meta.state_dims.items():
            if key not in observation:
                raise ValueError(f"observation has no {key} (the policy reads {list(self.meta.state_dims)})")
            if np.shape(observation[key]) != (width,):
                raise ValueError(f"{key} must have shape ({width},); got {np.shape(observation[key])}")
        for camera, kind in self.cameras.items():
            frame = observation.get(image_key(camera))
            if frame is None:
                raise ValueError(f"observation has no {image_key(camera)} (the policy reads cameras {list(self.cameras)})")
            if (kind == "rgb" and (frame.ndim != 3 or frame.shape[-1] != 3 or frame.dtype != np.uint8)) or \
                    (kind == "depth" and frame.ndim != 2):
                raise ValueError(f"{image_key(camera)} must be {'uint8 [H, W, 3]' if kind == 'rgb' else '[H, W] depth'}; "
                                 f"got {frame.dtype} {frame.shape}")

    def predict(self, observation: Mapping[str, np.ndarray]) -> Prediction:
        self.check(observation)
        batch = to_tensors({k: np.asarray(v)[None] for k, v in observation.items()}, self.config, self.network.device)
        action = self.network.act(batch["observation"], self.selection, self.head, self.sampler, self.sampler_steps,
                                  self.generator)
        prediction = Prediction(action.chunk[0].cpu().numpy())
        if action.proposals is not None:
            prediction.proposals = action.proposals[0].cpu().numpy()
            prediction.scores = action.scores[0].cpu().numpy()
            prediction.index = int(action.index[0])
        return prediction
