"""A synthetic two-mode dataset, for tests and benchmarks: every episode sees the same kind of
observations, and half of them (alternating) act with a fixed offset +d, the other half with -d, so an
observation has two equally likely correct action chunks. Behaviour cloning averages them; a policy that
models modes should put one proposal on each."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from schemas.robot_spec import RobotSpec
from services.recording.episodes import DatasetWriter

RATE_HZ = 20.0


def mode_offset(action_dim: int, separation: float) -> np.ndarray:
    """The +d of the two modes: ``separation`` on every dimension."""
    return np.full(action_dim, separation, np.float32)


def expected_action(state: np.ndarray, mode: int, separation: float) -> np.ndarray:
    """The demonstrated action for ``state`` in mode +1 or -1 (the data's ground truth)."""
    return (0.5 * state + mode * mode_offset(state.shape[-1], separation)).astype(np.float32)


def write_two_mode_dataset(root: str | Path, spec: RobotSpec, episodes: int = 20, steps: int = 30,
                           cameras: dict[str, str] | None = None, image_size: int = 32, separation: float = 0.3,
                           seed: int = 0) -> Path:
    """Pairs of episodes of ``steps`` policy ticks, both at one random state held still, the first in mode +1,
    the second in mode -1: the ground truth of every chunk is ``expected_action`` repeated. Each camera
    shows a pattern that depends on the state (depth: a plane)."""
    rng = np.random.default_rng(seed)
    writer = DatasetWriter(root, spec)
    dim = spec.num_upper_body
    for episode in range(episodes):
        mode = 1 if episode % 2 == 0 else -1
        if mode > 0:  # each state is shown twice, once in each mode: the observation cannot tell them apart
            state = rng.uniform(-0.5, 0.5, dim).astype(np.float32)
        with writer.begin_episode("two_modes", RATE_HZ, strategy=f"mode_{'plus' if mode > 0 else 'minus'}") as ep:
            for step in range(steps):
                arrays: dict[str, np.ndarray] = {"observation.state": state,
                                                 "action": expected_action(state, mode, separation),
                                                 "action.base": np.zeros(4, np.float32)}
                for name, kind in (cameras or {}).items():
                    level = float(np.clip(0.5 + state[0], 0.0, 1.0))
                    if kind == "rgb":
                        image = rng.integers(0, 32, (image_size, image_size, 3)).astype(np.uint8)
                        image[..., 0] += np.uint8(200 * level)
                    else:
                        image = np.full((image_size, image_size), 0.5 + level, np.float32)
                    arrays[f"observation.images.{name}"] = image
                ep.append(int((episode * 1000 + step) * 1e9 / RATE_HZ) + 1, arrays)
            ep.commit(success=True)
    return Path(root)
