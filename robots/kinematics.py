"""Where the robot's frames are, given its joint positions: forward kinematics on the robot's own MJCF
(MuJoCo), so the frames are those the simulator renders from.

The frames: the base (the body holding the spec's ``base_frame`` site, the pelvis here) in the world,
and, in the base frame, each camera of the spec (named as its stream, e.g. ``head_rgb``, in the
optical convention of ``CameraFrame``: +z forward, x right, y down) and each end-effector (``left_hand``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from robots import variant_path
from schemas.robot_spec import RobotSpec

# MuJoCo cameras look along -z with y up; the bus uses the optical convention (+z forward, y down).
MJ_CAMERA_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Transform:
    """A rigid transform parent -> child: position (3,) in metres, orientation (w, x, y, z)."""

    position: np.ndarray
    orientation: np.ndarray

    @classmethod
    def of(cls, matrix: np.ndarray) -> Transform:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(matrix[:3, :3]).ravel())
        return cls(position=matrix[:3, 3].copy(), orientation=quat)


@dataclass(frozen=True)
class RobotFrames:
    world_T_base: Transform
    base_T: dict[str, Transform]  # camera stream names and end-effector names -> their pose in the base frame


def _matrix(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = np.asarray(rotation).reshape(3, 3)
    matrix[:3, 3] = position
    return matrix


class RobotKinematics:
    def __init__(self, spec: RobotSpec, spec_path: str | Path, floating: bool) -> None:
        """Loads the spec's variant whose base matches: a free joint (``floating``) or bolted down."""
        models = {name: mujoco.MjModel.from_xml_path(str(variant_path(spec_path, spec, name))) for name in spec.variants}
        matching = [name for name, model in models.items() if self._free_root(model) == floating]
        self.variant = (matching or list(models))[0]
        self.spec = spec
        self.model = model = models[self.variant]
        self.data = mujoco.MjData(model)
        self.qpos_ids = np.array([model.jnt_qposadr[model.joint(n).id] for n in spec.joint_names])
        self.base_body = model.site_bodyid[model.site(spec.base_frame).id] if spec.base_frame else 1
        root = model.body_jntadr[self.base_body]
        self.root_qpos = model.jnt_qposadr[root] if self._free_root(model) else None
        self.cameras = {c.name: model.camera(c.camera).id for c in spec.cameras}
        self.sites = {e.name: model.site(e.site).id for e in spec.end_effectors}

    def _free_root(self, model: mujoco.MjModel) -> bool:
        return any(model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE for j in range(model.njnt))

    def frames(self, position: np.ndarray, world_T_base: Transform | None = None) -> RobotFrames:
        """The frames at joint positions ``position`` (spec order). A free base goes where ``world_T_base``
        says (a simulator's ground truth); without it, it stays at the description's initial pose."""
        data = self.data
        data.qpos[:] = self.model.qpos0
        data.qpos[self.qpos_ids] = position
        if self.root_qpos is not None and world_T_base is not None:
            data.qpos[self.root_qpos:self.root_qpos + 3] = world_T_base.position
            data.qpos[self.root_qpos + 3:self.root_qpos + 7] = world_T_base.orientation
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_camlight(self.model, data)  # camera poses are not part of mj_kinematics
        world_base = _matrix(data.xpos[self.base_body], data.xmat[self.base_body])
        base_world = np.linalg.inv(world_base)
        base_T = {name: Transform.of(base_world @ _matrix(data.cam_xpos[i], data.cam_xmat[i].reshape(3, 3)
                                                           @ MJ_CAMERA_TO_OPTICAL))
                  for name, i in self.cameras.items()}
        base_T |= {name: Transform.of(base_world @ _matrix(data.site_xpos[i], data.site_xmat[i]))
                   for name, i in self.sites.items()}
        return RobotFrames(world_T_base=Transform.of(world_base), base_T=base_T)
