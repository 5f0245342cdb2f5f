"""What an operator knows about the robot's hand: where the pinch between index and thumb sits in the
hand frame (the frame the whole-body controller moves), and how grip and joystick values make the
plate pinch. Computed once from the robot's MJCF at its default pose; no simulator state is read."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from robots import variant_path
from schemas.robot_spec import RobotSpec
from sim_service.tasks.scene_utils import apply_default_pose, pinch_in_hand_frame

# Finger joint values of a rim pinch (index and middle curled, thumb opposed): index tips ~1 cm from
# the thumb. As device values: fingers = grip * 1.65, thumb yaw = -2.09 * stick x, thumb pitch = stick y.
PINCH_GRIP = 0.9 / 1.65
SQUEEZE_GRIP = 1.3 / 1.65
THUMB_OPPOSED_X = 1.818 / 2.09
THUMB_SQUEEZE_Y = 0.6


def pinch_frame(out, normal) -> np.ndarray:
    """Pinch frame (columns: out of the hand, normal x out, index-to-thumb normal)."""
    out = np.asarray(out, float) / np.linalg.norm(out)
    normal = np.asarray(normal, float)
    normal = normal - out * (normal @ out)
    normal /= np.linalg.norm(normal)
    return np.stack([out, np.cross(normal, out), normal], axis=1)


@dataclass(frozen=True)
class GraspPoint:
    """Where a held object's grasp point sits in the hand, for one finger shape."""

    offset: np.ndarray  # the pinch point in the hand (end-effector site) frame
    hand_R_pinch: np.ndarray  # pinch frame (out of the hand, normal x out, index->thumb normal) in the hand frame

    def hand_pose_for(self, pinch_position: np.ndarray, pinch_R: np.ndarray) -> np.ndarray:
        """base_T_hand that puts the pinch point at ``pinch_position`` with the pinch frame ``pinch_R``."""
        hand_R = pinch_R @ self.hand_R_pinch.T
        pose = np.eye(4)
        pose[:3, :3] = hand_R
        pose[:3, 3] = pinch_position - hand_R @ self.offset
        return pose

    def pinch_point(self, base_T_hand: np.ndarray) -> np.ndarray:
        return base_T_hand[:3, 3] + base_T_hand[:3, :3] @ self.offset


@dataclass(frozen=True)
class Pinch(GraspPoint):
    """The rim pinch (index and middle curled, thumb opposed)."""

    # The curled fingers' tips rise from the index to the pinky: turning the pinch frame this much about
    # its out axis puts them level (what slides them all under a thin rim).
    level_roll: float


def pinch_geometry(spec: RobotSpec, spec_path: Path, variant: str = "shelf") -> dict[str, Pinch]:
    model = mujoco.MjModel.from_xml_path(str(variant_path(spec_path, spec, variant)))
    data = mujoco.MjData(model)
    apply_default_pose(model, data, spec)
    out = {}
    for side in ("left", "right"):
        for joint, value in (("index", 0.9), ("middle", 0.9), ("ring", 0.9), ("pinky", 0.9), ("thumb_yaw", -1.818),
                             ("thumb_pitch", 0.4)):
            data.qpos[model.jnt_qposadr[model.joint(f"{side}_{joint}").id]] = value
        offset, hand_R_pinch = pinch_in_hand_frame(model, data, side)
        mujoco.mj_kinematics(model, data)
        site = model.site(f"{side}_hand_ee").id
        world_R_pinch = data.site_xmat[site].reshape(3, 3) @ hand_R_pinch
        row = world_R_pinch.T @ (data.geom_xpos[model.geom(f"{side}_pinky_tip").id]
                                 - data.geom_xpos[model.geom(f"{side}_index_tip").id])
        out[side] = Pinch(offset=offset, hand_R_pinch=hand_R_pinch, level_roll=float(np.arctan(-row[2] / row[1])))
    return out
