"""Training windows: (observation at step t, actions of steps t .. t+T-1), for every step of every episode.

Torch-free: items and batches are dicts of numpy arrays (a torch ``Dataset`` wraps it in two lines:
``__len__`` and ``__getitem__``). Near an episode's end the action window is padded by repeating the
last action, and ``action_is_pad`` marks the padded steps, so a loss can mask them.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from services.recording.episodes import TIMESTAMP, DatasetError, DatasetReader, Episode

PAD_KEY = "action_is_pad"


class WindowSampler:
    def __init__(self, dataset: DatasetReader, horizon: int, observation_keys: Sequence[str] | None = None,
                 action_keys: Sequence[str] = ("action",), episodes: Sequence[int] | None = None,
                 in_memory: bool = False) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {horizon}")
        self.horizon = horizon
        indices = list(episodes) if episodes is not None else dataset.episode_indices()
        if not indices:
            raise DatasetError(dataset.root, "", "has no committed episodes to sample from")
        self.episodes: list[Episode] = [dataset.load(i, in_memory=in_memory) for i in indices]
        first = self.episodes[0]
        if observation_keys is None:
            observation_keys = sorted(k for k in first.arrays if k.startswith("observation."))
        self.observation_keys = list(observation_keys)
        self.action_keys = list(action_keys)
        for episode in self.episodes:
            missing = [k for k in (*self.observation_keys, *self.action_keys) if k not in episode.arrays]
            if missing:
                raise DatasetError(episode.path, "arrays", f"has no {missing}; it has {sorted(episode.arrays)}")
        lengths = np.array([len(e) for e in self.episodes])
        self._starts = np.concatenate([[0], np.cumsum(lengths)])
        self._offsets = np.arange(horizon)

    def __len__(self) -> int:
        return int(self._starts[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """(position in ``episodes``, step) of a flat sample index."""
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range [0, {len(self)})")
        position = int(np.searchsorted(self._starts, index, side="right") - 1)
        return position, index - int(self._starts[position])

    def __getitem__(self, index: int) -> dict[str, np.ndarray]:
        self.locate(index)
        return {key: value[0] for key, value in self.batch([index]).items()}

    def batch(self, indices: Sequence[int] | np.ndarray) -> dict[str, np.ndarray]:
        """Stacked samples; rows are gathered per episode with one indexing operation per array."""
        indices = np.asarray(indices, dtype=np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= len(self)):
            raise IndexError(f"samples must be in [0, {len(self)}), got {indices.min()}..{indices.max()}")
        positions = np.searchsorted(self._starts, indices, side="right") - 1
        steps = indices - self._starts[positions]
        first = self.episodes[0].arrays
        count, horizon = len(indices), self.horizon
        out = {key: np.empty((count, *first[key].shape[1:]), first[key].dtype) for key in self.observation_keys}
        out.update({key: np.empty((count, horizon, *first[key].shape[1:]), first[key].dtype) for key in self.action_keys})
        out[PAD_KEY] = np.empty((count, horizon), bool)
        out[TIMESTAMP] = np.empty(count, np.int64)
        out["episode_index"] = np.empty(count, np.int64)
        out["frame_index"] = steps
        for position in np.unique(positions):
            where = np.nonzero(positions == position)[0]
            episode = self.episodes[position]
            at = steps[where]
            window = at[:, None] + self._offsets
            rows = np.minimum(window, len(episode) - 1)
            for key in self.observation_keys:
                out[key][where] = episode.arrays[key][at]
            for key in self.action_keys:
                out[key][where] = episode.arrays[key][rows]
            out[PAD_KEY][where] = window >= len(episode)
            out[TIMESTAMP][where] = episode.arrays[TIMESTAMP][at]
            out["episode_index"][where] = episode.meta.index
        return out

    def random_batch(self, size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return self.batch(rng.integers(0, len(self), size))
