"""The robot's MJCF in MuJoCo, for whatever draws the robot (``chorus view``, the Foxglove export): each
body's world pose from joint positions (forward kinematics only, no physics), the base, camera and
end-effector poses, and the primitive shapes of every body."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from robots import variant_path
from schemas.robot_spec import RobotSpec

# MuJoCo geom types the view draws; planes (the floor) are endless, meshes are not in the shipped robots.
SHAPES = {int(mujoco.mjtGeom.mjGEOM_BOX): "boxes", int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsules",
          int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinders", int(mujoco.mjtGeom.mjGEOM_SPHERE): "spheres",
          int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoids"}
# An MJCF camera looks along its -z with +y up; an image's optical frame looks along +z with y down.
MJCF_R_OPTICAL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Shape:
    """One primitive of a body, in the body's frame. ``size`` is MuJoCo's geom_size."""

    body: str
    kind: str  # a value of SHAPES
    position: np.ndarray
    quaternion_wxyz: np.ndarray
    size: np.ndarray
    rgba: np.ndarray


@dataclass(frozen=True)
class Poses:
    """World poses, one row per name."""

    names: tuple[str, ...]
    positions: np.ndarray  # [N, 3]
    rotations: np.ndarray  # [N, 3, 3] world_R_frame


class RobotModel:
    def __init__(self, spec: RobotSpec, mjcf: str | Path) -> None:
        self.spec = spec
        self.model = mujoco.MjModel.from_xml_path(str(mjcf))
        self.data = mujoco.MjData(self.model)
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in spec.joint_names]
        missing = [name for name, i in zip(spec.joint_names, ids) if i < 0]
        if missing:
            raise ValueError(f"{mjcf}: no joints {missing} of robot spec {spec.name}")
        self._qpos = np.array([self.model.jnt_qposadr[i] for i in ids])
        self.body_names = tuple(self.model.body(i).name for i in range(1, self.model.nbody))  # 0 is the world
        self._base_site = (mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, spec.base_frame)
                           if spec.base_frame else -1)
        self._cameras = {c.name: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, c.camera) for c in spec.cameras}
        self._correction = (np.zeros(3), np.eye(3))  # world placement of the last ``forward`` (position, rotation)
        self.end_effector_sites = {frame.name: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, frame.site)
                                   for frame in spec.end_effectors}
        missing = [name for name, site in self.end_effector_sites.items() if site < 0]
        if missing:
            raise ValueError(f"{mjcf}: no sites for the end effectors {missing} of robot spec {spec.name}")

    def shapes(self) -> list[Shape]:
        model = self.model
        shapes = []
        for geom in range(model.ngeom):
            kind = SHAPES.get(int(model.geom_type[geom]))
            body = int(model.geom_bodyid[geom])
            if kind is None or body == 0:
                continue
            material = int(model.geom_matid[geom])
            rgba = model.mat_rgba[material] if material >= 0 else model.geom_rgba[geom]
            shapes.append(Shape(model.body(body).name, kind, model.geom_pos[geom].copy(), model.geom_quat[geom].copy(),
                                model.geom_size[geom].copy(), np.array(rgba)))
        return shapes

    def forward(self, positions: np.ndarray, world_T_base: tuple[np.ndarray, np.ndarray] | None = None) -> Poses:
        """World poses of the bodies for joint ``positions`` (spec order). ``world_T_base`` (position,
        quaternion w x y z), where known, places the base frame: the MJCF's own placement otherwise."""
        self.data.qpos[:] = self.model.qpos0
        self.data.qpos[self._qpos] = positions
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # camera poses are not part of mj_kinematics
        positions_w = self.data.xpos[1:].copy()
        rotations_w = self.data.xmat[1:].reshape(-1, 3, 3).copy()
        if world_T_base is not None and self._base_site >= 0:
            # Move the whole robot so that its base frame lands where the state says it is.
            site_p = self.data.site_xpos[self._base_site]
            site_r = self.data.site_xmat[self._base_site].reshape(3, 3)
            measured_r = np.zeros(9)
            mujoco.mju_quat2Mat(measured_r, np.asarray(world_T_base[1], dtype=np.float64))
            correction_r = measured_r.reshape(3, 3) @ site_r.T
            correction_p = np.asarray(world_T_base[0]) - correction_r @ site_p
            positions_w = positions_w @ correction_r.T + correction_p
            rotations_w = correction_r @ rotations_w
            self._correction = (correction_p, correction_r)
        else:
            self._correction = (np.zeros(3), np.eye(3))
        return Poses(self.body_names, positions_w, rotations_w)

    def end_effector_positions(self, positions: np.ndarray,
                               world_T_base: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """[E, 3] world positions of the spec's end effectors (in its order) at joint ``positions``."""
        self.forward(positions, world_T_base)
        correction_p, correction_r = self._correction
        return self.data.site_xpos[list(self.end_effector_sites.values())] @ correction_r.T + correction_p

    def end_effector_poses(self) -> Poses:
        """The spec's end effectors in the pose of the last ``forward``."""
        names = tuple(self.end_effector_sites)
        sites = list(self.end_effector_sites.values())
        correction_p, correction_r = self._correction
        positions = self.data.site_xpos[sites] @ correction_r.T + correction_p
        rotations = correction_r @ self.data.site_xmat[sites].reshape(-1, 3, 3)
        return Poses(names, positions, rotations)

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World (position, rotation 3x3) of the base frame (the spec's ``base_frame`` site, else the root
        body) in the pose of the last ``forward``."""
        correction_p, correction_r = self._correction
        if self._base_site >= 0:
            position, rotation = self.data.site_xpos[self._base_site], self.data.site_xmat[self._base_site]
        else:
            position, rotation = self.data.xpos[1], self.data.xmat[1]
        return correction_r @ position + correction_p, correction_r @ rotation.reshape(3, 3)

    def camera_poses(self) -> Poses:
        """The spec's cameras in the pose of the last ``forward``, as optical frames (z forward, y down)."""
        names = tuple(name for name, i in self._cameras.items() if i >= 0)
        ids = [self._cameras[name] for name in names]
        correction_p, correction_r = self._correction
        positions = self.data.cam_xpos[ids] @ correction_r.T + correction_p
        rotations = correction_r @ self.data.cam_xmat[ids].reshape(-1, 3, 3) @ MJCF_R_OPTICAL
        return Poses(names, positions, rotations)


def rotation_quaternion(rotation: np.ndarray) -> np.ndarray:
    """A 3x3 rotation as a unit quaternion (w, x, y, z)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=np.float64).ravel())
    return quat


def has_free_base(mjcf: str | Path) -> bool:
    """Whether the description's robot stands free (a free joint) rather than bolted down."""
    model = mujoco.MjModel.from_xml_path(str(mjcf))
    return any(model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE for j in range(model.njnt))


def variant_for_base(spec: RobotSpec, spec_path: str | Path, floating: bool) -> Path:
    """The MJCF of the spec's first variant whose base is free (``floating``) or bolted down, else its first."""
    paths = [variant_path(spec_path, spec, name) for name in spec.variants]
    return next((path for path in paths if has_free_base(path) == floating), paths[0])
