"""Training data for a policy: an episode dataset checked against what the config needs, split by
episode into training and held-out validation, served as torch batches of (observation at t, actions
t .. t+T-1, which of those steps are real).

Every problem is found before training starts and named: the file or array, what was expected, what is
there."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from policy_service.config import PolicyConfig
from policy_service.derived import DERIVED_KEYS, STATE_KEY, episode_inputs
from policy_service.encoders import depth_in_metres, image_key
from services.recording.episodes import DatasetError, DatasetReader, EpisodeMeta, episode_dir_name
from services.recording.sampler import PAD_KEY, WindowSampler

FLOAT_DTYPES = ("float32", "float64")


def _check_array(meta: EpisodeMeta, directory: Path, key: str, what: str, dtypes: tuple[str, ...],
                 row_ndim: int, channels: int | None = None) -> tuple[int, ...]:
    """The per-step shape of array ``key`` after checking it against the expectation."""
    info = meta.arrays.get(key)
    if info is None:
        raise DatasetError(directory, key, f"missing: the policy config needs it ({what}); the episode has "
                                           f"{sorted(k for k in meta.arrays if k != 'timestamp_ns')}")
    row = tuple(info.shape[1:])
    wrong_shape = len(row) != row_ndim or (channels is not None and row[-1] != channels)
    if info.dtype not in dtypes or wrong_shape:
        raise DatasetError(directory / f"{key}.npy", "", f"expected {what}: {' or '.join(dtypes)} of shape "
                                                        f"{_shape_text(row_ndim, channels)}; got {info.dtype} {tuple(info.shape)}")
    return row


def _shape_text(row_ndim: int, channels: int | None) -> str:
    dims = ["T", "H", "W", str(channels)] if channels else ["T", "H", "W"] if row_ndim == 2 else ["T", "D"]
    return f"[{', '.join(dims[: row_ndim + 1])}]"


def observation_keys(config: PolicyConfig) -> list[str]:
    """The dataset arrays a policy observes: its proprioception, then its cameras."""
    return [*config.encoder.state_keys, *(image_key(c) for c in config.encoder.cameras)]


def training_keys(config: PolicyConfig) -> list[str]:
    """What training reads at the observation's step: the observation and the auxiliary targets."""
    return [*observation_keys(config), *(k for k in config.encoder.auxiliary_keys if k not in config.encoder.state_keys)]


def split_episodes(indices: list[int], config: PolicyConfig) -> tuple[list[int], list[int]]:
    """(held out for validation, trained on): a seeded shuffle, ``train.val_fraction`` of the episodes (at
    least one, never all) held out."""
    episodes = np.random.default_rng(config.train.seed).permutation(indices).tolist()
    held_out = max(1, round(config.train.val_fraction * len(episodes))) if config.train.val_fraction > 0 else 0
    held_out = min(held_out, len(episodes) - 1)
    return sorted(episodes[:held_out]), sorted(episodes[held_out:])


class PolicyData:
    def __init__(self, root: str | Path, config: PolicyConfig) -> None:
        self.root = Path(root)
        self.config = config
        self.reader = DatasetReader(self.root)
        indices = self.reader.episode_indices()
        if not indices:
            raise DatasetError(self.root, "", "has no committed episodes (episode_NNNNNN directories)")
        self.state_dims, self.action_dims, self.auxiliary_dims = self._check(indices)
        self.val_episodes, self.train_episodes = split_episodes(indices, config)
        keys, actions = training_keys(config), config.action_keys
        self.train = self._sampler(keys, self.train_episodes)
        self.train_windows = moving_windows(self.train, config)
        self.val = self._sampler(keys, self.val_episodes) if self.val_episodes else None

    def _sampler(self, keys: list[str], episodes: list[int]) -> WindowSampler:
        """Windows over the recorded keys, with the derived ones (policy_service/derived.py) added to each
        episode in memory."""
        derived = [k for k in keys if k in DERIVED_KEYS]
        recorded = [k for k in keys if k not in DERIVED_KEYS] + ([STATE_KEY] if derived and STATE_KEY not in keys else [])
        sampler = WindowSampler(self.reader, self.config.horizon, recorded, self.config.action_keys, episodes)
        for episode in sampler.episodes:
            episode.arrays.update(episode_inputs(episode, derived))
        sampler.observation_keys = keys
        return sampler

    @property
    def state_dim(self) -> int:
        return sum(self.state_dims.values())

    @property
    def action_dim(self) -> int:
        return sum(self.action_dims.values())

    def _check(self, indices: list[int]) -> tuple[dict[str, int], dict[str, int], dict[str, int]]:
        config = self.config
        state_dims: dict[str, int] = {}
        action_dims: dict[str, int] = {}
        auxiliary_dims: dict[str, int] = {}
        for index in indices:
            meta = self.reader.episode_meta(index)
            directory = self.root / episode_dir_name(index)
            dims: dict[str, int] = {}
            for key in config.encoder.state_keys:
                recorded = STATE_KEY if key in DERIVED_KEYS else key  # a derived key has the width of its source
                dims[key] = _check_array(meta, directory, recorded, "a proprioception vector per step", FLOAT_DTYPES, 1)[0]
            for key in config.action_keys:
                dims[key] = _check_array(meta, directory, key, "an action vector per step", FLOAT_DTYPES, 1)[0]
            for key in config.encoder.auxiliary_keys:
                width = _check_array(meta, directory, key, "an auxiliary target vector per step", FLOAT_DTYPES, 1)[0]
                if auxiliary_dims.setdefault(key, width) != width:
                    raise DatasetError(directory / f"{key}.npy", "", f"has {width} values a step; earlier episodes "
                                                                    f"have {auxiliary_dims[key]}")
            for camera, kind in config.encoder.cameras.items():
                if kind == "rgb":
                    _check_array(meta, directory, image_key(camera), "an rgb camera", ("uint8",), 3, 3)
                else:
                    _check_array(meta, directory, image_key(camera), "a depth camera (metres or mm)",
                                 ("float32", "uint16"), 2)
            for key, width in dims.items():
                seen = state_dims if key in config.encoder.state_keys else action_dims
                if seen.setdefault(key, width) != width:
                    raise DatasetError(directory / f"{key}.npy", "", f"has {width} values a step; earlier episodes have {seen[key]}")
        return state_dims, action_dims, auxiliary_dims

    def fit_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every training step's state, action and auxiliary vectors, for the normalisers."""
        states, actions, auxiliary = [], [], []
        encoder = self.config.encoder
        for episode in self.train.episodes:
            arrays = episode.arrays
            if encoder.state_keys:
                states.append(np.concatenate([arrays[k] for k in encoder.state_keys], axis=-1))
            action = np.concatenate([arrays[k] for k in self.config.action_keys], axis=-1)
            if self.config.relative_actions:
                action = relative_chunks(np.asarray(arrays["observation.state"]), np.asarray(action), self.config.horizon)
            actions.append(action)
            if encoder.auxiliary_keys:
                auxiliary.append(np.concatenate([arrays[k] for k in encoder.auxiliary_keys], axis=-1))
        state = np.concatenate(states) if states else np.zeros((1, 0))
        return state, np.concatenate(actions), np.concatenate(auxiliary) if auxiliary else np.zeros((1, 0))

    def batch(self, sampler: WindowSampler, indices: np.ndarray, device: torch.device | str = "cpu") -> dict[str, Any]:
        """observation (state and images as the encoder takes them), action [B, T, A] and valid [B, T], on
        ``device``."""
        raw = sampler.batch(indices)
        return to_tensors(raw, self.config, device)


def relative_chunks(state: np.ndarray, action: np.ndarray, horizon: int) -> np.ndarray:
    """Every (step, chunk offset) pair's action relative to the state at the step, as training sees it
    [steps * horizon, A] (the first state-width columns relative, the rest as they are)."""
    steps, width = len(action), state.shape[-1]
    rows = np.minimum(np.arange(steps)[:, None] + np.arange(horizon), steps - 1)
    chunks = action[rows].astype(np.float64)
    chunks[..., :width] -= state[:, None, :]
    return chunks.reshape(-1, action.shape[-1])


def moving_windows(sampler: WindowSampler, config: PolicyConfig) -> np.ndarray:
    """Flat indices of the training windows to visit: all but, with ``train.idle_rad``, each episode's
    still start (the windows before its first move, whose executed steps all stay at the first action).
    An episode that never moves keeps every window. With ``train.start_windows``, each episode's first
    windows (from its first move) come ``train.start_repeat`` times; not those of an episode recorded from
    a takeover (episodes/takeover.py), which starts wherever a policy handed over, not at the task's start."""
    train = config.train
    visits = []
    for episode in sampler.episodes:
        action = np.concatenate([np.asarray(episode.arrays[k]) for k in config.action_keys], axis=-1)
        start = 0
        if train.idle_rad is not None:
            moved = np.abs(action - action[0]).max(axis=-1) > train.idle_rad
            start = max(0, int(np.argmax(moved)) - config.execute_steps + 1) if moved.any() else 0
        count = np.zeros(len(action), np.int64)
        count[start:] = 1
        if "takeover_s" not in episode.meta.source:
            count[start:start + train.start_windows] = train.start_repeat
        visits.append(count)
    return np.repeat(np.arange(len(sampler)), np.concatenate(visits))


def to_tensors(raw: dict[str, np.ndarray], config: PolicyConfig, device: torch.device | str = "cpu") -> dict[str, Any]:
    """Sampler arrays as network inputs on ``device``: {observation: {...}, action, valid} (the last two when
    present). RGB travels as uint8 (a quarter of the bytes); the encoder makes it float on the device."""

    def tensor(array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(array).to(device)  # on the CPU, the array's own memory: no copy

    observation: dict[str, torch.Tensor] = {}
    if config.encoder.state_keys:
        state = np.concatenate([raw[k] for k in config.encoder.state_keys], axis=-1).astype(np.float32)
        observation["state"] = tensor(state)
    for camera, kind in config.encoder.cameras.items():
        frames = raw[image_key(camera)]
        # torch wants writable memory: memory-mapped frames are copied, the sampler's own batches are not.
        frames = np.require(frames if kind == "rgb" else depth_in_metres(frames), requirements=["C", "W"])
        observation[image_key(camera)] = tensor(frames)
    out: dict[str, Any] = {"observation": observation}
    if config.encoder.auxiliary_keys and all(k in raw for k in config.encoder.auxiliary_keys):
        out["auxiliary"] = tensor(np.concatenate([raw[k] for k in config.encoder.auxiliary_keys],
                                                 axis=-1).astype(np.float32))
    if PAD_KEY in raw:
        action = np.concatenate([raw[k] for k in config.action_keys], axis=-1).astype(np.float32)
        out["action"] = tensor(action)
        out["valid"] = tensor(~raw[PAD_KEY])
    return out
