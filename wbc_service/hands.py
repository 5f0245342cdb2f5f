"""Hands and the shared joystick (DESIGN §5): grip closes the four fingers together, the joystick moves the
thumb, and pressing the joystick switches it between the thumb and walking."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.messages import BaseCommand


def hand_targets(grip: float, joystick: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 default: np.ndarray) -> np.ndarray:
    """Six hand joints (index, middle, ring, pinky, thumb yaw, thumb pitch) from the grip value in [0, 1]
    and the joystick in [-1, 1]²: the fingers go from open (lower) to closed (upper) with the grip; each
    thumb joint follows one joystick axis, at its default pose when the stick is centred, to one limit
    or the other at full deflection (x: thumb yaw, y: thumb pitch)."""
    grip = float(np.clip(grip, 0.0, 1.0))
    out = np.empty(6)
    out[:4] = lower[:4] + grip * (upper[:4] - lower[:4])
    for i, axis in ((4, joystick[0]), (5, joystick[1])):
        axis = float(np.clip(axis, -1.0, 1.0))
        # Thumb yaw opposes (toward its lower limit) when the stick goes right; pitch flexes when pushed up.
        toward = (lower[i] if axis > 0 else upper[i]) if i == 4 else (upper[i] if axis > 0 else lower[i])
        out[i] = default[i] + abs(axis) * (toward - default[i])
    return out


@dataclass(frozen=True)
class WalkLimits:
    dead_zone: float = 0.15
    max_vx: float = 0.6  # m/s forward (backward is half as fast)
    max_vy: float = 0.3  # m/s sideways
    max_yaw_rate: float = 0.6  # rad/s


def _shape(axis: float, dead_zone: float) -> float:
    """Zero inside the dead zone, then linear to ±1 at full deflection."""
    magnitude = (abs(axis) - dead_zone) / (1.0 - dead_zone)
    return float(np.sign(axis) * np.clip(magnitude, 0.0, 1.0))


def walk_command(left_stick: np.ndarray, right_stick: np.ndarray, limits: WalkLimits) -> BaseCommand:
    """Walking mode: the left stick translates (up: forward, right: to the right), the right stick's x
    turns (right: clockwise). With both sticks released the robot stands (move False)."""
    forward, right = _shape(left_stick[1], limits.dead_zone), _shape(left_stick[0], limits.dead_zone)
    turn = _shape(right_stick[0], limits.dead_zone)
    vx = forward * (limits.max_vx if forward >= 0 else 0.5 * limits.max_vx)
    command = dict(vx=vx, vy=-right * limits.max_vy, yaw_rate=-turn * limits.max_yaw_rate)
    return BaseCommand(**command, move=any(v != 0.0 for v in command.values()))


STAND = BaseCommand(vx=0.0, vy=0.0, yaw_rate=0.0, move=False)


class JoystickMode:
    """One mode for both joysticks: thumbs (manipulation) or walking; a press of either stick toggles it."""

    def __init__(self) -> None:
        self.walking = False
        self._pressed = {"left": False, "right": False}

    def update(self, pressed: dict[str, bool]) -> bool:
        """Feed the sticks' pressed state; returns True when this update toggled the mode."""
        toggled = any(now and not self._pressed[side] for side, now in pressed.items())
        self._pressed = dict(pressed)
        if toggled:
            self.walking = not self.walking
        return toggled
