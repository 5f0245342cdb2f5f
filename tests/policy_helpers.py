"""Tiny policy configurations and datasets for the policy tests: small enough to train in seconds."""

from __future__ import annotations

from typing import Any

from policy_service.config import PolicyConfig


def tiny_config(policy: str = "choice", cameras: dict[str, str] | None = None, **changes: Any) -> PolicyConfig:
    data: dict[str, Any] = {
        "policy": policy, "horizon": 4, "execute_steps": 2,
        "encoder": {"cameras": cameras or {}, "image_size": 64, "resnet_width": 8, "keypoints": 4,
                    "camera_features": 8, "state_hidden": 32, "state_features": 16},
        "choice": {"num_proposals": 2, "hidden": 64}, "bc": {"hidden": 64},
        "diffusion": {"down_dims": [16, 32], "groups": 4, "step_embedding": 16, "train_steps": 20, "sampler_steps": 4},
        "train": {"epochs": 2, "batch_size": 16, "warmup_steps": 2, "val_fraction": 0.25, "threads": 1,
                  "lr": 1e-3, "ema_decay": 0.9},
    }
    for key, value in changes.items():
        if isinstance(value, dict):
            data.setdefault(key, {}).update(value)
        else:
            data[key] = value
    return PolicyConfig.model_validate(data)
