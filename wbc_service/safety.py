"""The last step before targets leave the controller (DESIGN §6): clamp to joint limits, and limit how
far each target may move in one tick."""

from __future__ import annotations

import numpy as np


class TargetLimiter:
    def __init__(self, lower: np.ndarray, upper: np.ndarray, max_speed: np.ndarray, initial: np.ndarray) -> None:
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.max_speed = np.asarray(max_speed, float)
        self.last = np.clip(np.asarray(initial, float), self.lower, self.upper)
        self.clamped = 0  # ticks on which some target was outside its limits
        self.rate_limited = 0  # ticks on which some target moved too fast

    def __call__(self, wanted: np.ndarray, dt: float) -> np.ndarray:
        inside = np.clip(wanted, self.lower, self.upper)
        step = self.max_speed * dt
        out = self.last + np.clip(inside - self.last, -step, step)
        self.clamped += int(not np.array_equal(inside, wanted))
        self.rate_limited += int(not np.array_equal(out, inside))
        self.last = out
        return out.copy()

    def reset(self, positions: np.ndarray) -> None:
        self.last = np.clip(np.asarray(positions, float), self.lower, self.upper)
