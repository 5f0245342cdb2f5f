"""What the scripted operator sees, built the same way in process (from the simulator) and on the bus
(from RobotState and SceneState): the robot's hands by forward kinematics and the task's objects, all in
the robot's base frame."""

from __future__ import annotations

import numpy as np

from geometry.rotations import matrix_to_quat, pose_matrix
from teleop_service.scripted.operator import Observation
from wbc_service.ik import ArmIK


def observation_in_base_frame(time_s: float, joint_positions: np.ndarray, world_T_base: np.ndarray,
                              world_scene: dict[str, tuple[np.ndarray, np.ndarray]], fk: ArmIK,
                              base_mode: str = "fixed") -> Observation:
    """``world_scene``: name -> (world position, world quat wxyz)."""
    base_T_world = np.linalg.inv(world_T_base)
    frames = fk.forward(joint_positions)
    scene = {}
    for name, (position, quat) in world_scene.items():
        base_T_object = base_T_world @ pose_matrix(position, quat)
        scene[name] = (base_T_object[:3, 3], matrix_to_quat(base_T_object[:3, :3]))
    return Observation(time=time_s, joint_positions=np.asarray(joint_positions, float),
                       hands={"left": frames["left_hand"], "right": frames["right_hand"]}, scene=scene,
                       world_T_base=world_T_base, base_mode=base_mode)
