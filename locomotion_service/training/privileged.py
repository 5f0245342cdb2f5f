"""The critic's input: the policy's newest frame plus what only the simulator knows (asymmetric actor-critic).
The critic is a training aid and is never exported, so it may see the true base velocity, height, sole
heights, the push in progress and the episode's randomised mass and friction; a value estimate from
these is far better than one inferred from 30 frames of proprioception, and it is ~25x cheaper to train
than a critic over the 1470-value history."""

from __future__ import annotations

import numpy as np

PRIVILEGED_SIZE = 10  # base velocity (3, heading frame), height, 2 sole heights, push force (2), mass, friction
PUSH_SCALE_N = 100.0


def privileged_observation(newest_frame: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, foot_heights: np.ndarray,
                           push_force: np.ndarray, mass_scale: np.ndarray, friction: np.ndarray) -> np.ndarray:
    """(N, 49 + PRIVILEGED_SIZE) float32. qpos/qvel: the free robot's (base first); push_force (N, 2) world."""
    w, x, y, z = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    cy, sy = np.cos(yaw), np.sin(yaw)
    v = qvel[:, 0:3]
    heading_velocity = np.stack([cy * v[:, 0] + sy * v[:, 1], -sy * v[:, 0] + cy * v[:, 1], v[:, 2]], axis=1)
    extra = np.concatenate([heading_velocity, qpos[:, 2:3], foot_heights, push_force / PUSH_SCALE_N,
                            mass_scale[:, None], friction[:, None]], axis=1)
    return np.concatenate([newest_frame, extra], axis=1).astype(np.float32)
