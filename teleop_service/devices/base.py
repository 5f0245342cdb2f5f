"""What every teleop device reports: the state of two hand controllers and of the interface's buttons,
already mapped from the device's own inputs onto the modular primitives:

- trigger (0..1): the arm follows the controller while it is held;
- grip (0..1): closes the four fingers;
- joystick (x right, y forward, each -1..1): the thumb, or walking after a press of the stick;
- head buttons: track the left hand, the right hand, or hold; takeover: teleop takes the robot back.

Poses are in the device's own frame: the whole-body controller knows each device's frame by the name
its commands carry (``wbc_service/device_frames.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class ControllerState:
    connected: bool = True
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))  # w, x, y, z
    trigger: float = 0.0
    grip: float = 0.0
    joystick: np.ndarray = field(default_factory=lambda: np.zeros(2))
    joystick_pressed: bool = False


@dataclass
class DeviceState:
    left: ControllerState = field(default_factory=ControllerState)
    right: ControllerState = field(default_factory=ControllerState)
    head_track_left: bool = False
    head_track_right: bool = False
    head_track_off: bool = False
    takeover: bool = False
    last_input: str | None = None  # the operator's last key or button, for the status line (see LastInput)


@dataclass
class LastInput:
    """The last key or button pressed and how many times in a row, as the status line echoes it: a
    repeated key shows its count, so eight presses of w read as eight."""

    kind: str  # "key" or "button"
    name: str | None = None
    repeats: int = 0

    def press(self, name: str) -> None:
        self.repeats = self.repeats + 1 if name == self.name else 1
        self.name = name

    def describe(self) -> str | None:
        if self.name is None:
            return None
        return f"{self.kind} {self.name}" + (f" x{self.repeats}" if self.repeats > 1 else "")


class Device(Protocol):
    name: str

    def poll(self) -> DeviceState | None:
        """The newest state, or None while the device is disconnected (the robot then holds)."""

    def close(self) -> None:
        """Release the device."""
