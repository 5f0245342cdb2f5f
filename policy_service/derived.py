"""Inputs computed from recorded ones, the same way in training (over an episode's steps) and in
serving (from the previous 20 Hz tick): the joints' velocity, by finite differences of observation.state.

A single frame of joint positions cannot tell a hand pulling the plate from the same hand on its way
back for the next stroke; the velocity can (Diffusion Policy conditions on two frames for this reason).
"""

from __future__ import annotations

import numpy as np

from services.recording.episodes import Episode

STATE_KEY = "observation.state"
VELOCITY_KEY = "observation.state_velocity"
DERIVED_KEYS = (VELOCITY_KEY,)


def state_velocity(states: np.ndarray, rate_hz: float) -> np.ndarray:
    """[T, D] finite-difference velocity of an episode's joint positions; zero at its first step."""
    states = np.asarray(states, dtype=np.float32)
    velocity = np.zeros_like(states)
    velocity[1:] = (states[1:] - states[:-1]) * rate_hz
    return velocity


def episode_inputs(episode: Episode, keys: list[str]) -> dict[str, np.ndarray]:
    """An episode's arrays for ``keys``, the derived ones computed."""
    arrays = {k: episode.arrays[k] for k in keys if k not in DERIVED_KEYS}
    if VELOCITY_KEY in keys:
        arrays[VELOCITY_KEY] = state_velocity(episode.arrays[STATE_KEY], episode.meta.rate_hz)
    return arrays


class StateHistory:
    """The previous tick's joint positions, for the velocity of the current one; ``reset`` at an
    episode's start (or after stale inputs), when the velocity is zero again."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.previous: np.ndarray | None = None

    def reset(self) -> None:
        self.previous = None

    def add(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        state = np.asarray(observation[STATE_KEY], dtype=np.float32)
        velocity = np.zeros_like(state) if self.previous is None else (state - self.previous) * self.rate_hz
        self.previous = state
        return {**observation, VELOCITY_KEY: velocity}
