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


class Device(Protocol):
    name: str

    def poll(self) -> DeviceState | None:
        """The newest state, or None while the device is disconnected (the robot then holds)."""

    def close(self) -> None:
        """Release the device."""
