"""The one observation builder of the locomotion policy (DESIGN.md §5), shared by training, evaluation
and the service. No transport: plain arrays in, one flat float32 vector out.

A frame is 49 values, in FRAME_LAYOUT order. Thirty frames are stacked OLDEST FIRST: the newest frame is
``obs[-49:]``, and each step shifts the history one frame towards the front. After ``reset()`` the first
step fills the whole history with its frame (a policy never sees an artificial all-zero past). Every
element is clipped to ±18 after scaling.

The action is the leg joint target minus the default pose (rad, spec leg order); ``previous_action`` is
the last one sent, whichever controller (policy or stand) produced it, so a switch is seamless.

Gait phase choice: the clock advances by dt at each step while moving and is RESET to 0 while standing,
so every walk starts from the same phase and the stand observation does not depend on history.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from geometry.rotations import roll_pitch_yaw

NUM_LEG_JOINTS = 12
FRAMES = 30
CLIP = 18.0
FORWARD_SCALE, BACKWARD_SCALE, LATERAL_SCALE, YAW_SCALE = 1.2, 0.6, 0.3, 0.3
VELOCITY_SCALE = 0.1
CONSTANT = 0.8

# Named slices of one frame; tests pin each of them.
FRAME_LAYOUT: dict[str, slice] = {}
_offset = 0
for _name, _size in (("phase", 2), ("command", 3), ("joint_position", NUM_LEG_JOINTS),
                     ("joint_velocity", NUM_LEG_JOINTS), ("previous_action", NUM_LEG_JOINTS),
                     ("angular_velocity", 3), ("roll_pitch_yaw", 3), ("constant", 1), ("stand", 1)):
    FRAME_LAYOUT[_name] = slice(_offset, _offset + _size)
    _offset += _size
FRAME_SIZE = _offset  # 49
OBS_SIZE = FRAME_SIZE * FRAMES  # 1470


def layout_hash() -> str:
    """Stable id of the observation definition: an exported policy must carry the same one."""
    description = {
        "frame": [[name, s.start, s.stop] for name, s in FRAME_LAYOUT.items()], "frames": FRAMES,
        "order": "oldest_first", "clip": CLIP, "phase": "sin_cos_reset_when_standing",
        "scales": {"forward": FORWARD_SCALE, "backward": BACKWARD_SCALE, "lateral": -LATERAL_SCALE,
                   "yaw": -YAW_SCALE, "velocity": VELOCITY_SCALE, "constant": CONSTANT},
        "rpy": "zyx_from_imu_wxyz", "action": "leg_target_minus_default",
    }
    canonical = json.dumps(description, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()[:16]


def command_values(command) -> tuple[float, float, float, bool]:
    """(vx, vy, yaw_rate, move) of a BaseCommand, a 4-tuple, or None (stand)."""
    if command is None:
        return 0.0, 0.0, 0.0, False
    if hasattr(command, "yaw_rate"):
        return float(command.vx), float(command.vy), float(command.yaw_rate), bool(command.move)
    vx, vy, yaw, move = command
    return float(vx), float(vy), float(yaw), bool(move)


class ObservationBuilder:
    def __init__(self, default_leg_positions: np.ndarray, gait_period_s: float = 0.64, dt: float = 0.01) -> None:
        self.default = np.asarray(default_leg_positions, dtype=np.float64)
        if self.default.shape != (NUM_LEG_JOINTS,):
            raise ValueError(f"default leg positions must have {NUM_LEG_JOINTS} values; got {self.default.shape}")
        if gait_period_s <= 0 or dt <= 0:
            raise ValueError("gait period and dt must be positive")
        self.gait_period_s, self.dt = gait_period_s, dt
        self.history = np.zeros((FRAMES, FRAME_SIZE), dtype=np.float32)
        self.reset()

    def reset(self) -> None:
        self.phase_time = 0.0
        self._empty = True

    @property
    def phase(self) -> float:
        return 2 * np.pi * self.phase_time / self.gait_period_s

    def frame(self, joint_position, joint_velocity, imu_orientation, imu_angular_velocity, command,
              previous_action) -> np.ndarray:
        """One clipped frame at the current phase (does not advance the clock)."""
        vx, vy, yaw, move = command_values(command)
        m = 1.0 if move else 0.0
        frame = np.empty(FRAME_SIZE, dtype=np.float64)
        frame[FRAME_LAYOUT["phase"]] = np.sin(self.phase), np.cos(self.phase)
        frame[FRAME_LAYOUT["command"]] = (m * vx * (FORWARD_SCALE if vx >= 0 else BACKWARD_SCALE),
                                          -m * vy * LATERAL_SCALE, -m * yaw * YAW_SCALE)
        frame[FRAME_LAYOUT["joint_position"]] = np.asarray(joint_position) - self.default
        frame[FRAME_LAYOUT["joint_velocity"]] = np.asarray(joint_velocity) * VELOCITY_SCALE
        frame[FRAME_LAYOUT["previous_action"]] = previous_action
        frame[FRAME_LAYOUT["angular_velocity"]] = imu_angular_velocity
        frame[FRAME_LAYOUT["roll_pitch_yaw"]] = roll_pitch_yaw(np.asarray(imu_orientation, dtype=np.float64))
        frame[FRAME_LAYOUT["constant"]] = CONSTANT
        frame[FRAME_LAYOUT["stand"]] = 1.0 - m
        return np.clip(frame, -CLIP, CLIP).astype(np.float32)

    def step(self, joint_position, joint_velocity, imu_orientation, imu_angular_velocity, command,
             previous_action) -> np.ndarray:
        """Append this step's frame (leg vectors in spec leg order) and return the stacked (1470,)
        observation, oldest frame first. Standing resets the gait clock before the frame is built;
        moving advances it after."""
        moving = command_values(command)[3]
        if not moving:
            self.phase_time = 0.0
        frame = self.frame(joint_position, joint_velocity, imu_orientation, imu_angular_velocity, command,
                           previous_action)
        if self._empty:
            self.history[:] = frame
            self._empty = False
        else:
            self.history[:-1] = self.history[1:]
            self.history[-1] = frame
        if moving:
            self.phase_time = (self.phase_time + self.dt) % self.gait_period_s
        return self.history.reshape(-1).copy()
