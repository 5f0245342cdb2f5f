"""An exported locomotion policy: a small MLP as ``policy.safetensors`` plus ``policy.json`` (its shapes,
activation, and the observation layout hash it was trained with). Inference is numpy float32, so the
service needs no torch; export takes a torch MLP (training uses torch) or plain arrays."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file, save_file

from locomotion_service.observation import NUM_LEG_JOINTS, OBS_SIZE, layout_hash

FORMAT = "chorus-locomotion-policy"
WEIGHTS, CONFIG = "policy.safetensors", "policy.json"
ACTIVATIONS = {"elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0))), "tanh": np.tanh,
               "relu": lambda x: np.maximum(x, 0)}


class PolicyLoadError(ValueError):
    """An exported policy that cannot be used, with the file and the reason."""


def build_mlp(hidden: tuple[int, ...] = (128, 128), activation: str = "elu", inputs: int = OBS_SIZE,
              outputs: int = NUM_LEG_JOINTS):
    """The torch MLP that training uses and ``export_policy`` expects: Linear/activation pairs (the
    default sizes are the policy's; training builds its critic with other ones)."""
    import torch.nn as nn

    act = {"elu": nn.ELU, "tanh": nn.Tanh, "relu": nn.ReLU}[activation]
    sizes = [inputs, *hidden, outputs]
    layers: list = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(act())
    return nn.Sequential(*layers)


def export_policy(model, directory: str | Path, activation: str = "elu", metadata: dict | None = None) -> Path:
    """Write a torch MLP (Linear layers with one activation between them) as safetensors + JSON."""
    import torch.nn as nn

    linears = [m for m in model.modules() if isinstance(m, nn.Linear)]
    arrays = {}
    for i, layer in enumerate(linears):
        arrays[f"layers.{i}.weight"] = layer.weight.detach().cpu().numpy().astype(np.float32)
        arrays[f"layers.{i}.bias"] = layer.bias.detach().cpu().numpy().astype(np.float32)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    save_file(arrays, str(directory / WEIGHTS))
    config = {"format": FORMAT, "version": 1, "layout_hash": layout_hash(), "obs_size": OBS_SIZE,
              "action_size": NUM_LEG_JOINTS, "layers": len(linears), "activation": activation,
              "metadata": metadata or {}}
    (directory / CONFIG).write_text(json.dumps(config, indent=2) + "\n")
    return directory


@dataclass
class Policy:
    weights: list[tuple[np.ndarray, np.ndarray]]
    activation: str
    config: dict

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The action (leg targets minus default, rad) for one (1470,) observation."""
        x = np.asarray(observation, dtype=np.float32)
        act = ACTIVATIONS[self.activation]
        for i, (w, b) in enumerate(self.weights):
            x = w @ x + b
            if i < len(self.weights) - 1:
                x = act(x)
        return x.astype(np.float64)

    def batch(self, observations: np.ndarray) -> np.ndarray:
        """(N, 12) actions for (N, 1470) observations (evaluation runs many robots at once)."""
        x = np.asarray(observations, dtype=np.float32)
        act = ACTIVATIONS[self.activation]
        for i, (w, b) in enumerate(self.weights):
            x = x @ w.T + b
            if i < len(self.weights) - 1:
                x = act(x)
        return x.astype(np.float64)


def load_policy(path: str | Path) -> Policy:
    """Load an exported policy from its directory (or its policy.json); every mismatch is a
    PolicyLoadError saying which file and what is wrong."""
    path = Path(path)
    directory = path.parent if path.suffix == ".json" else path
    config_path, weights_path = directory / CONFIG, directory / WEIGHTS
    for needed in (config_path, weights_path):
        if not needed.is_file():
            raise PolicyLoadError(f"policy file {needed} is missing (an exported policy is {CONFIG} + {WEIGHTS})")
    try:
        config = json.loads(config_path.read_text())
    except json.JSONDecodeError as error:
        raise PolicyLoadError(f"{config_path} is not valid JSON: {error}") from error
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise PolicyLoadError(f"{config_path} is not a {FORMAT} config")
    if config.get("layout_hash") != layout_hash():
        raise PolicyLoadError(f"{config_path}: observation layout hash {config.get('layout_hash')!r} does not match "
                              f"this build's {layout_hash()!r}: the policy was trained on another observation")
    activation = config.get("activation")
    if activation not in ACTIVATIONS:
        raise PolicyLoadError(f"{config_path}: unknown activation {activation!r}; known: {sorted(ACTIVATIONS)}")
    try:
        arrays = load_file(str(weights_path))
    except Exception as error:  # safetensors raises its own error types on a corrupt file
        raise PolicyLoadError(f"{weights_path} is not a readable safetensors file: {error}") from error
    count = int(config.get("layers", 0))
    weights = []
    size = OBS_SIZE
    for i in range(count):
        w, b = arrays.get(f"layers.{i}.weight"), arrays.get(f"layers.{i}.bias")
        if w is None or b is None:
            raise PolicyLoadError(f"{weights_path}: layer {i} is missing (the config says {count} layers)")
        if w.ndim != 2 or w.shape[1] != size or b.shape != (w.shape[0],):
            raise PolicyLoadError(f"{weights_path}: layer {i} has weight {tuple(w.shape)} and bias {tuple(b.shape)}; "
                                  f"expected ({'n'}, {size}) and (n,)")
        weights.append((w.astype(np.float32), b.astype(np.float32)))
        size = w.shape[0]
    if count == 0 or size != NUM_LEG_JOINTS:
        raise PolicyLoadError(f"{weights_path}: the network maps {OBS_SIZE} observations to {size if count else 0} "
                              f"outputs; a locomotion policy has {NUM_LEG_JOINTS}")
    return Policy(weights, activation, config)
