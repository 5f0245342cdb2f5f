"""Checkpoints as safetensors (tensors) plus JSON (everything else); nothing is pickled.

    RUN/policy.safetensors + policy.json          the EMA weights and what rebuilds them: served
    RUN/checkpoint.safetensors + checkpoint.json  training state: weights, EMA, optimizer, RNG; resumed

Both are written to a temporary name and renamed, so a crash never leaves half a checkpoint.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch
from pydantic import BaseModel, ConfigDict
from safetensors.torch import load_file, save_file

from policy_service.config import PolicyConfig
from policy_service.network import PolicyNetwork

POLICY_FORMAT = "chorus.policy"
FORMAT_VERSION = 1
POLICY_FILE, TRAINING_FILE = "policy", "checkpoint"


class PolicyMeta(BaseModel):
    """The JSON half of a policy checkpoint."""

    model_config = ConfigDict(extra="forbid")
    format: str = POLICY_FORMAT
    format_version: int = FORMAT_VERSION
    config: PolicyConfig
    state_dim: int
    action_dims: dict[str, int]  # action key -> width, in the order the action vector concatenates them
    state_dims: dict[str, int]
    auxiliary_dims: dict[str, int] = {}  # training-only regression targets (EncoderConfig.auxiliary_keys)
    robot_spec_hash: str
    robot_name: str
    dataset: str
    epoch: int
    step: int


class CheckpointError(ValueError):
    pass


def _write_atomically(tensors: dict[str, torch.Tensor], meta: dict[str, Any], directory: Path, stem: str) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    tensor_path, json_path = directory / f"{stem}.safetensors", directory / f"{stem}.json"
    tmp_tensors, tmp_json = tensor_path.with_name(f".{tensor_path.name}.tmp"), json_path.with_name(f".{json_path.name}.tmp")
    # CPU copies, whatever device trained: a checkpoint loads on a machine without a GPU.
    save_file({k: v.detach().to("cpu", copy=True).contiguous() for k, v in tensors.items()}, tmp_tensors)
    tmp_json.write_text(json.dumps(meta, indent=1))
    for path in (tmp_tensors, tmp_json):
        with open(path, "rb") as file:
            os.fsync(file.fileno())
    os.replace(tmp_tensors, tensor_path)
    os.replace(tmp_json, json_path)


def _read(directory: Path, stem: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensor_path, json_path = directory / f"{stem}.safetensors", directory / f"{stem}.json"
    for path in (tensor_path, json_path):
        if not path.is_file():
            raise CheckpointError(f"{path}: missing (expected a {stem} checkpoint in {directory})")
    try:
        meta = json.loads(json_path.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{json_path}: not valid JSON: {error}") from None
    return load_file(tensor_path), meta


def _prefixed(prefix: str, tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {f"{prefix}.{k}": v for k, v in tensors.items()}


def _unprefixed(prefix: str, tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    start = len(prefix) + 1
    return {k[start:]: v for k, v in tensors.items() if k.startswith(f"{prefix}.")}


def save_policy(directory: Path, network: PolicyNetwork, meta: PolicyMeta) -> None:
    _write_atomically(network.state_dict(), meta.model_dump(mode="json"), directory, POLICY_FILE)


def read_policy_meta(path: str | Path) -> PolicyMeta:
    """The JSON half of a served policy (what it was trained for), without loading its weights."""
    json_path = Path(path) / f"{POLICY_FILE}.json"
    if not json_path.is_file():
        raise CheckpointError(f"{json_path}: missing (expected a run directory of chorus train or an exported policy)")
    try:
        return PolicyMeta.model_validate(json.loads(json_path.read_text()))
    except (json.JSONDecodeError, ValueError) as error:
        raise CheckpointError(f"{json_path}: not a policy description: {str(error).splitlines()[0]}") from None


def checkpoint_hash(path: str | Path) -> str:
    """A short hash of a served policy's two files: two versions with the same hash are the same policy."""
    digest = hashlib.sha256()
    for suffix in ("safetensors", "json"):
        digest.update((Path(path) / f"{POLICY_FILE}.{suffix}").read_bytes())
    return digest.hexdigest()[:12]


def load_policy(path: str | Path) -> tuple[PolicyNetwork, PolicyMeta]:
    """A served policy from its run directory (or the directory holding policy.safetensors/json)."""
    directory = Path(path)
    tensors, data = _read(directory, POLICY_FILE)
    if data.get("format") != POLICY_FORMAT or data.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{directory / 'policy.json'}: format {data.get('format')!r} version "
                              f"{data.get('format_version')!r}; this build reads {POLICY_FORMAT} {FORMAT_VERSION}")
    meta = PolicyMeta.model_validate(data)
    network = build_network(meta)
    _load_weights(network, tensors, directory / f"{POLICY_FILE}.safetensors")
    return network.eval(), meta


def export_policy(run: str | Path, out: str | Path, half: bool = False, dataset: str | None = None,
                  execute_steps: int | None = None) -> PolicyMeta:
    """Copy a run's served policy to ``out`` for shipping: ``half`` stores the learned weights as float16
    (half the bytes; they are widened back to float32 on load) and keeps buffers such as the normalisation
    statistics in float32; ``dataset`` replaces the run's absolute dataset path with a portable name;
    ``execute_steps`` the steps of each chunk the copy executes (a serving choice, measured in closed loop)."""
    network, meta = load_policy(run)
    if execute_steps is not None:
        if not 1 <= execute_steps <= meta.config.horizon:
            raise CheckpointError(f"execute_steps must be in [1, horizon={meta.config.horizon}], got {execute_steps}")
        meta = meta.model_copy(update={"config": meta.config.model_copy(update={"execute_steps": execute_steps})})
    learned = {name for name, _ in network.named_parameters()}
    tensors = {name: value.half() if half and name in learned else value
               for name, value in network.state_dict().items()}
    if dataset is not None:
        meta = meta.model_copy(update={"dataset": dataset})
    _write_atomically(tensors, meta.model_dump(mode="json"), Path(out), POLICY_FILE)
    return meta


def build_network(meta: PolicyMeta) -> PolicyNetwork:
    return PolicyNetwork(meta.config, meta.state_dim, sum(meta.action_dims.values()), sum(meta.auxiliary_dims.values()),
                         meta.state_dims.get("observation.state", 0))


def _load_weights(network: torch.nn.Module, tensors: dict[str, torch.Tensor], path: Path) -> None:
    expected = network.state_dict()
    missing, unexpected = sorted(expected.keys() - tensors.keys()), sorted(tensors.keys() - expected.keys())
    wrong = [f"{k}: {tuple(tensors[k].shape)} (expected {tuple(v.shape)})" for k, v in expected.items()
             if k in tensors and tensors[k].shape != v.shape]
    if missing or unexpected or wrong:
        raise CheckpointError(f"{path}: does not fit the network its JSON describes; missing {missing[:5]}, "
                              f"unexpected {unexpected[:5]}, wrong shapes {wrong[:5]}")
    network.load_state_dict(tensors)


def save_training(directory: Path, network: PolicyNetwork, ema_network: PolicyNetwork, ema_updates: int,
                  optimizer: torch.optim.Optimizer, meta: PolicyMeta, extra: dict[str, Any]) -> None:
    optimizer_state = optimizer.state_dict()
    tensors = {**_prefixed("model", network.state_dict()), **_prefixed("ema", ema_network.state_dict())}
    scalars: dict[str, dict[str, Any]] = {}
    for index, state in optimizer_state["state"].items():
        for name, value in state.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optimizer.{index}.{name}"] = value
            else:
                scalars.setdefault(str(index), {})[name] = value
    data = {"policy": meta.model_dump(mode="json"), "ema_updates": ema_updates,
            "optimizer": {"param_groups": optimizer_state["param_groups"], "scalars": scalars}, **extra}
    _write_atomically(tensors, data, directory, TRAINING_FILE)


def load_training(directory: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    return _read(directory, TRAINING_FILE)


def restore_training(tensors: dict[str, torch.Tensor], data: dict[str, Any], network: PolicyNetwork,
                     ema_network: PolicyNetwork, optimizer: torch.optim.Optimizer, path: Path) -> None:
    _load_weights(network, _unprefixed("model", tensors), path)
    _load_weights(ema_network, _unprefixed("ema", tensors), path)
    state: dict[int, dict[str, Any]] = {}
    for key, value in _unprefixed("optimizer", tensors).items():
        index, name = key.split(".", 1)
        state.setdefault(int(index), {})[name] = value
    for index, values in data["optimizer"]["scalars"].items():
        state.setdefault(int(index), {}).update(values)
    optimizer.load_state_dict({"state": state, "param_groups": data["optimizer"]["param_groups"]})
