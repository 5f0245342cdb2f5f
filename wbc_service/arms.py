"""On-demand activation of an arm (DESIGN §5): while the trigger is held, the controller's motion since
the trigger was pressed, turned into the robot's frame, moves the hand's target from where it was at
that moment; on release the target holds. A stale input releases it too (``release``)."""

from __future__ import annotations

import numpy as np

from geometry.rotations import quat_to_matrix

# A trigger pressed this far (0..1) engages its arm; the headset's status panel reads it too.
TRIGGER_ENGAGE = 0.5


class ArmClutch:
    def __init__(self, robot_R_device: np.ndarray, scale: float = 1.0, engage_at: float = TRIGGER_ENGAGE) -> None:
        self.robot_R_device = np.asarray(robot_R_device, dtype=float)
        self.scale = scale
        self.engage_at = engage_at
        self.engaged = False
        self._device_T_controller_0: np.ndarray | None = None
        self._base_T_hand_0: np.ndarray | None = None
        self.base_T_target: np.ndarray | None = None

    def update(self, trigger: float, device_p_controller: np.ndarray, device_q_controller: np.ndarray,
               base_T_hand_now: np.ndarray) -> np.ndarray | None:
        """The hand's target pose in the base frame (4x4), or None while the arm has never been engaged."""
        device_T_controller = np.eye(4)
        device_T_controller[:3, :3] = quat_to_matrix(device_q_controller)
        device_T_controller[:3, 3] = device_p_controller
        held = trigger >= self.engage_at
        if held and not self.engaged:
            # Latch both poses: the motion from here on is relative to this instant.
            self._device_T_controller_0 = device_T_controller
            self._base_T_hand_0 = np.array(base_T_hand_now if self.base_T_target is None else self.base_T_target)
        self.engaged = held
        if held:
            start = self._device_T_controller_0
            delta_p = self.robot_R_device @ (device_T_controller[:3, 3] - start[:3, 3]) * self.scale
            device_R_delta = device_T_controller[:3, :3] @ start[:3, :3].T
            robot_R_delta = self.robot_R_device @ device_R_delta @ self.robot_R_device.T
            target = np.eye(4)
            target[:3, :3] = robot_R_delta @ self._base_T_hand_0[:3, :3]
            target[:3, 3] = self._base_T_hand_0[:3, 3] + delta_p
            self.base_T_target = target
        return self.base_T_target

    def use_frame(self, robot_R_device: np.ndarray) -> None:
        """Poses now come in another frame (from another device, unrelated to the last one's): let go,
        as ``release`` does, so that the next held trigger latches the new device's pose."""
        self.robot_R_device = np.asarray(robot_R_device, dtype=float)
        self.release()

    def release(self) -> None:
        """As if the trigger had been let go: the target holds, and the next held trigger latches both
        poses again, rising edge or not (after an input outage the trigger may never have dropped)."""
        self.engaged = False
