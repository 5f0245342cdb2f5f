"""Does a policy look? Its executed chunk on recorded frames, against the same frames with one input
taken from another episode at the same step: the images (every camera), or the proprioception. A
policy that ignores its cameras moves little when the images change, however low its validation loss
(DESIGN: policies must look; the dishwasher policy of bd50d3f moved at most 1.1e-4 rad)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from policy_service.dataset import observation_keys
from policy_service.derived import DERIVED_KEYS, STATE_KEY, episode_inputs
from policy_service.encoders import IMAGE_PREFIX
from policy_service.policy import Policy
from services.recording.episodes import DatasetReader


def input_sensitivity(run: str | Path, data: str | Path, pairs: int = 8, steps: int = 8) -> dict[str, float]:
    """Mean and largest change (robot units, rad) of the executed chunk when the images, or the
    proprioception, of ``steps`` evenly spaced frames come from another episode (``pairs`` pairs of
    consecutive episodes, at the same step of each)."""
    policy = Policy.load(run)
    keys = observation_keys(policy.config)
    image_keys = [k for k in keys if k.startswith(IMAGE_PREFIX)]
    state_keys = [k for k in keys if not k.startswith(IMAGE_PREFIX)]
    reader = DatasetReader(data)
    indices = reader.episode_indices()
    if len(indices) < 2:
        raise ValueError(f"{data}: needs at least two episodes to swap inputs between")
    missing = sorted({k if k not in DERIVED_KEYS else STATE_KEY for k in keys} - set(reader.episode_meta(indices[0]).arrays))
    if missing:
        raise ValueError(f"{data}: episodes have no {missing}, which the policy reads")
    changes: dict[str, list[float]] = {"images": [], "state": []}
    for first, second in list(zip(indices, indices[1:]))[:pairs]:
        a, b = (episode_inputs(reader.load(i), keys) for i in (first, second))
        length = min(len(a[keys[0]]), len(b[keys[0]]))
        for step in np.linspace(0, length - 1, steps).astype(int):
            own = {k: np.asarray(a[k][step]) for k in keys}
            reference = policy.predict(own).chunk
            for name, swapped in (("images", image_keys), ("state", state_keys)):
                if swapped:
                    other = {**own, **{k: np.asarray(b[k][step]) for k in swapped}}
                    changes[name].append(float(np.abs(policy.predict(other).chunk - reference).mean()))
    return {f"{name}_{stat}": float(fn(values)) for name, values in changes.items() if values
            for stat, fn in (("mean_rad", np.mean), ("max_rad", np.max))}
