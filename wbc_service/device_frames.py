"""The frame each teleop device reports its controller poses in, as a rotation into the robot's base
frame (x forward, y left, z up). A TeleopCommand names its device, and the controller turns that
device's motion with that device's frame, so the headset, the gamepad and the keyboard each move the
hand the way they mean to under any manifest."""

from __future__ import annotations

from typing import Literal

import numpy as np

FrameName = Literal["robot", "webxr"]

FRAMES: dict[FrameName, np.ndarray] = {
    "robot": np.eye(3),
    # WebXR / OpenXR: x right, y up, z toward the operator.
    "webxr": np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
}

# teleop_service's devices, by the name they put in TeleopCommand.device. The gamepad and the keyboard
# move virtual controllers in the robot's own frame, and the scripted operator plans in it.
DEVICE_FRAMES: dict[str, FrameName] = {"webxr": "webxr", "gamepad": "robot", "keyboard": "robot", "scripted": "robot"}


def known_device_frames() -> dict[str, np.ndarray]:
    """Each known device's rotation into the robot's base frame, by device name."""
    return {device: FRAMES[frame] for device, frame in DEVICE_FRAMES.items()}
