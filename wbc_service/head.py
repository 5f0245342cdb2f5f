"""Hand-eye coordination: the head looks at the left or right hand, or holds (DESIGN §5)."""

from __future__ import annotations

from typing import Literal

import numpy as np

HeadMode = Literal["off", "left", "right"]
# Teleop button -> head mode, in the order they are applied on one tick (the last one pressed wins).
HEAD_BUTTONS: tuple[tuple[str, HeadMode], ...] = (
    ("head_track_left", "left"), ("head_track_right", "right"), ("head_track_off", "off"))


def look_at(base_p_hand: np.ndarray, base_p_head: np.ndarray) -> tuple[float, float, float]:
    """The paper's formula, in the base frame: r = p_hand − p_head; yaw = atan2(r_y, r_x);
    pitch = atan2(−r_z, √(r_x² + r_y²)) (positive looks down); roll = 0."""
    r = np.asarray(base_p_hand, dtype=float) - np.asarray(base_p_head, dtype=float)
    return float(np.arctan2(r[1], r[0])), float(np.arctan2(-r[2], np.hypot(r[0], r[1]))), 0.0


class HeadTracker:
    """Target (yaw, pitch, roll) of the head: each angle clipped to its joint limit, its motion limited
    to ``max_speed`` rad/s. In mode "off" the head holds where it is."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray, max_speed: float, initial: np.ndarray) -> None:
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.max_speed = max_speed
        self.mode: HeadMode = "off"
        self.target = np.clip(np.asarray(initial, float), self.lower, self.upper)

    def update(self, dt: float, base_p_hands: dict[str, np.ndarray], base_p_head: np.ndarray) -> np.ndarray:
        if self.mode != "off":
            wanted = np.clip(look_at(base_p_hands[self.mode], base_p_head), self.lower, self.upper)
            step = self.max_speed * dt
            self.target = self.target + np.clip(wanted - self.target, -step, step)
        return self.target.copy()
