"""Welded joints in the training model: freeze_joints turns hinge joints into rigid links at a pose, and
FrozenArmPoses moves the arms' welds in each environment's own MjModel copy (body_pos, body_quat) between
episodes, so the legs learn to carry arms held anywhere, as an operator holds them, without paying for
arm dofs."""

from __future__ import annotations

import mujoco
import numpy as np

from robots import DEFAULT_SPEC_PATH, variant_path
from schemas.robot_spec import RobotSpec
from sim_service.tasks.scene_utils import apply_default_pose


def upper_body_joints(spec) -> list[str]:
    """The spec joints freeze_upper_body removes: the waist and every upper-body group."""
    groups = set(spec.upper_body_groups) | {"waist"}
    return [j.name for j in spec.joints if j.group in groups]


def parent_T_body(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> tuple[np.ndarray, np.ndarray]:
    """(position, wxyz quaternion) of ``body`` in its parent's frame, from ``data``'s kinematics."""
    parent = model.body_parentid[body]
    pos = data.xmat[parent].reshape(3, 3).T @ (data.xpos[body] - data.xpos[parent])
    inv, quat = np.zeros(4), np.zeros(4)
    mujoco.mju_negQuat(inv, data.xquat[parent])
    mujoco.mju_mulQuat(quat, inv, data.xquat[body])
    return pos, quat / np.linalg.norm(quat)


def freeze_joints(robot: mujoco.MjSpec, defaults: dict[str, float]) -> None:
    """Remove the named hinge joints and their actuators from ``robot``, welding each joint's body to its
    parent where the joint's ``defaults`` angle puts it. The welded relative poses come from the compiled
    model's kinematics at that pose (so joint pos, axis and ref are all honoured); the masses, inertias,
    geoms, sites and gravcomp of the bodies are untouched. Keyframes keep the remaining joints' values."""
    model = robot.compile()
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    for name, angle in defaults.items():
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = angle
    mujoco.mj_kinematics(model, data)
    poses = {}
    for name in defaults:
        body = model.jnt_bodyid[model.joint(name).id]
        poses[model.body(body).name] = parent_T_body(model, data, body)
    removed = set(defaults)
    keep_q = np.ones(model.nq, dtype=bool)
    for name in removed:
        joint = model.joint(name)
        if joint.type[0] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"can only freeze hinge joints, not {name!r}")
        if model.body_jntnum[model.jnt_bodyid[joint.id]] != 1:
            raise ValueError(f"{name!r}: its body has more than one joint")
        keep_q[model.jnt_qposadr[joint.id]] = False
    keep_u = np.array([model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT
                       or model.joint(model.actuator_trnid[a, 0]).name not in removed for a in range(model.nu)])
    for name, (pos, quat) in poses.items():
        body = robot.body(name)
        body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
        body.pos, body.quat = pos, quat
    for actuator in list(robot.actuators):
        if actuator.trntype == mujoco.mjtTrn.mjTRN_JOINT and actuator.target in removed:
            robot.delete(actuator)
    for name in removed:
        robot.delete(robot.joint(name))
    for key in robot.keys:
        if len(key.qpos):
            key.qpos = np.asarray(key.qpos)[keep_q]
        if len(key.qvel):
            raise ValueError("freeze_joints does not rewrite keyframe qvel")
        if len(key.ctrl):
            key.ctrl = np.asarray(key.ctrl)[keep_u]
        if len(key.act) or len(key.mpos) or len(key.mquat):
            raise ValueError("freeze_joints does not rewrite keyframe act / mocap")


ARM_GROUPS = ("left_arm", "right_arm")


class FrozenArmPoses:
    def __init__(self, spec: RobotSpec, training: mujoco.MjModel, fraction: float) -> None:
        """``fraction``: how far from its default towards either limit a joint may be drawn (0..1)."""
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"arm_pose_fraction must be in (0, 1], not {fraction}")
        self.full = mujoco.MjSpec.from_file(str(variant_path(DEFAULT_SPEC_PATH, spec, "free"))).compile()
        self.data = mujoco.MjData(self.full)
        apply_default_pose(self.full, self.data, spec)
        joints = [j for j in spec.joints if j.group in ARM_GROUPS]
        self.qpos = np.array([self.full.jnt_qposadr[self.full.joint(j.name).id] for j in joints])
        self.full_bodies = [int(self.full.jnt_bodyid[self.full.joint(j.name).id]) for j in joints]
        self.training_bodies = [training.body(self.full.body(b).name).id for b in self.full_bodies]
        default = np.array([j.default for j in joints])
        lower, upper = np.array([j.lower for j in joints]), np.array([j.upper for j in joints])
        self.default = default
        self.low, self.high = default + fraction * (lower - default), default + fraction * (upper - default)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.low, self.high)

    def apply(self, model: mujoco.MjModel, angles: np.ndarray) -> None:
        """Weld ``model``'s arm links where the arm joints at ``angles`` put them."""
        self.data.qpos[self.qpos] = angles
        mujoco.mj_kinematics(self.full, self.data)
        for full_body, body in zip(self.full_bodies, self.training_bodies):
            model.body_pos[body], model.body_quat[body] = parent_T_body(self.full, self.data, full_body)
