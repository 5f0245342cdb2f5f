"""The simulated robot: MuJoCo physics of a robot variant and a task scene, joint targets in and robot
state, camera images and task events out. No transport here: the service shell puts it on the bus.

Joint vectors follow the robot spec's order; MuJoCo's own orders (qpos follows the body tree) are mapped
by name once, at load. Grasping is physics: position actuators drive the fingers and objects move only
by contact and friction.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from robots import variant_path
from robots.kinematics import MJCF_R_OPTICAL
from schemas.robot_spec import CameraSpec, RobotSpec
from sim_service.tasks.base import StageEvent, Task
from sim_service.tasks.scene_utils import apply_default_pose, mujoco_quat

BaseMode = Literal["fixed", "floating", "kinematic"]
KINEMATIC_LIFT_M = 0.02
# How fast the kinematic base gets up to the commanded speed, as a legged base does over a step or two
# (vx, vy in m/s², yaw rate in rad/s²): a step change of command would shake a held object loose.
KINEMATIC_ACCELERATION = np.array([1.0, 1.0, 2.0])


@dataclass(frozen=True)
class RenderedImage:
    image: np.ndarray
    fx: float
    fy: float
    world_position: np.ndarray
    world_orientation: np.ndarray  # (w, x, y, z) of the optical frame


class Simulation:
    def __init__(self, spec: RobotSpec, spec_path: Path, variant: str, task: Task | None = None,
                 physics_hz: float = 500.0, control_hz: float = 100.0, kinematic_base: bool = False,
                 gravity_compensation: bool = True) -> None:
        substeps = physics_hz / control_hz
        if abs(substeps - round(substeps)) > 1e-9 or substeps < 1:
            raise ValueError(f"physics rate {physics_hz} Hz must be a whole multiple of the control rate {control_hz} Hz")
        self.spec = spec
        self.task = task
        self.substeps = int(round(substeps))
        self.control_dt = 1.0 / control_hz
        robot = mujoco.MjSpec.from_file(str(variant_path(spec_path, spec, variant)))
        if gravity_compensation:
            self.compensate_gravity(robot, spec)
        if task is not None:
            task.add_to_scene(robot)
        self.model = robot.compile()
        self.model.opt.timestep = 1.0 / physics_hz
        self._fast_rendering()
        self.data = mujoco.MjData(self.model)
        self._bind()
        self.kinematic_base = kinematic_base
        if kinematic_base and not self.floating:
            raise ValueError(f"a kinematic base needs a free-standing variant; {variant!r} is fixed")
        self.base_mode: BaseMode = "kinematic" if kinematic_base else ("floating" if self.floating else "fixed")
        self.base_command = np.zeros(3)  # vx, vy (heading frame), yaw rate
        self._renderers: dict[tuple[int, int, bool], mujoco.Renderer] = {}
        if task is not None:
            task.bind(self.model, self.data)
        self.episode_info: dict = {}
        self.reset(0)

    # -- set-up -------------------------------------------------------------------------------------------

    @staticmethod
    def compensate_gravity(robot: mujoco.MjSpec, spec: RobotSpec) -> None:
        """Model the upper body's joint controllers as PD plus gravity feedforward, as real humanoids run
        them: each link's own weight is carried through its actuators (within their force limits), so a
        position target is reached without sagging. Only the robot's links: a held object still weighs
        on the hand. The legs stay pure PD: balancing is the locomotion policy's job."""
        upper = set(spec.upper_body_groups) | {"waist"}
        for joint in spec.joints:
            if joint.group in upper:
                mj_joint = robot.joint(joint.name)
                mj_joint.actgravcomp = True
                mj_joint.parent.gravcomp = 1.0

    def _keep_upper_body_weight_on_legs(self) -> None:
        """MuJoCo's body gravcomp acts on every dof above the body, the free base's included: left
        alone it would hold the upper body's weight (half the robot's) up from outside, as if on a
        crane. The joints' share goes through their actuators (actgravcomp); the base's share is cancelled
        here, so the feet carry the whole robot as on the real one. (From the latest physics step's
        gravcomp: one step late, which only shifts where on the base the weight acts as the pose moves.)"""
        base = slice(self.base_qvel, self.base_qvel + 6)
        self.data.qfrc_applied[base] = -self.data.qfrc_gravcomp[base]

    def _fast_rendering(self) -> None:
        # With MuJoCo's defaults a CPU frame costs ~55 ms whatever its size; without multisampling and
        # shadows it costs ~2 ms at 128x128.
        self.model.vis.quality.offsamples = 0
        self.model.vis.quality.shadowsize = 0
        self.model.light_castshadow[:] = 0

    def _bind(self) -> None:
        model = self.model
        names = self.spec.joint_names
        missing = [n for n in names if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) < 0]
        if missing:
            raise ValueError(f"the MJCF has no actuator for spec joints {missing}")
        self.actuator_ids = np.array([model.actuator(n).id for n in names])
        self.qpos_ids = np.array([model.jnt_qposadr[model.joint(n).id] for n in names])
        self.qvel_ids = np.array([model.jnt_dofadr[model.joint(n).id] for n in names])
        self.lower, self.upper = self.spec.limits()
        self.base_body = model.body("pelvis").id
        root_joint = model.body_jntadr[self.base_body]
        self.floating = root_joint >= 0 and model.jnt_type[root_joint] == mujoco.mjtJoint.mjJNT_FREE
        self.base_qpos = model.jnt_qposadr[root_joint] if self.floating else None
        self.base_qvel = model.jnt_dofadr[root_joint] if self.floating else None

        def sensor(name: str) -> slice:
            sensor_id = model.sensor(name).id
            return slice(model.sensor_adr[sensor_id], model.sensor_adr[sensor_id] + model.sensor_dim[sensor_id])

        self.gyro, self.accel, self.imu_quat = sensor("imu_gyro"), sensor("imu_accel"), sensor("imu_quat")

    # -- episode ------------------------------------------------------------------------------------------

    def reset(self, seed: int) -> dict:
        """Default pose, then the task's randomisation for ``seed``; returns the episode's metadata."""
        apply_default_pose(self.model, self.data, self.spec)
        self.targets = self.spec.default_positions()
        self.base_command = np.zeros(3)
        info = {"seed": seed, "base_mode": self.base_mode}
        if self.task is not None:
            info.update(self.task.reset(self.model, self.data, np.random.default_rng(seed)))
            mujoco.mj_forward(self.model, self.data)
        if self.kinematic_base:
            self._hold_base_for_kinematic_motion()
        self.episode_info = info
        return info

    # -- control ------------------------------------------------------------------------------------------

    def set_targets(self, indices: np.ndarray, positions: np.ndarray) -> None:
        """Position targets for the spec joints ``indices``, clamped to their limits."""
        self.targets[indices] = np.clip(positions, self.lower[indices], self.upper[indices])
        self.data.ctrl[self.actuator_ids[indices]] = self.targets[indices]

    def step(self) -> list[StageEvent]:
        """One control tick: the physics substeps, then the task's stage detectors."""
        for _ in range(self.substeps):
            if self.base_mode == "floating":  # a kinematic base is carried: no weight to put on the legs
                self._keep_upper_body_weight_on_legs()
            mujoco.mj_step(self.model, self.data)
            if self.kinematic_base:
                self._move_base_kinematically(self.model.opt.timestep)
        if self.kinematic_base:
            mujoco.mj_forward(self.model, self.data)  # observations see the base where it was put
        return self.task.update(self.model, self.data) if self.task is not None else []

    def _hold_base_for_kinematic_motion(self) -> None:
        qpos = self.data.qpos[self.base_qpos:self.base_qpos + 7]
        w, x, y, z = qpos[3:]
        yaw = float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        # Lifted so the feet clear the floor: the legs are carried, not walked.
        self._kinematic_pose = np.array([qpos[0], qpos[1], qpos[2] + KINEMATIC_LIFT_M, yaw])
        self._kinematic_velocity = np.zeros(3)

    def _move_base_kinematically(self, dt: float) -> None:
        """The base follows the commanded velocity (no locomotion policy yet), reaching it within the
        acceleration limits, overriding what physics did to it. Labelled 'kinematic' in every state
        message and episode."""
        x, y, height, yaw = self._kinematic_pose
        change = np.clip(self.base_command - self._kinematic_velocity, -KINEMATIC_ACCELERATION * dt,
                         KINEMATIC_ACCELERATION * dt)
        self._kinematic_velocity = self._kinematic_velocity + change
        vx, vy, yaw_rate = self._kinematic_velocity
        world_velocity = np.array([vx * np.cos(yaw) - vy * np.sin(yaw), vx * np.sin(yaw) + vy * np.cos(yaw), 0.0])
        x, y, yaw = x + world_velocity[0] * dt, y + world_velocity[1] * dt, yaw + yaw_rate * dt
        self._kinematic_pose = np.array([x, y, height, yaw])
        self.data.qpos[self.base_qpos:self.base_qpos + 7] = [x, y, height, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        self.data.qvel[self.base_qvel:self.base_qvel + 6] = [*world_velocity, 0.0, 0.0, yaw_rate]

    # -- observation --------------------------------------------------------------------------------------

    @property
    def time_ns(self) -> int:
        return int(round(self.data.time * 1e9))

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (self.data.qpos[self.qpos_ids].copy(), self.data.qvel[self.qvel_ids].copy(),
                self.data.actuator_force[self.actuator_ids].copy())

    def imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angular velocity (base frame), orientation (w, x, y, z), linear acceleration (base frame)."""
        sensordata = self.data.sensordata
        return sensordata[self.gyro].copy(), sensordata[self.imu_quat].copy(), sensordata[self.accel].copy()

    def base_ground_truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """World position, orientation (w, x, y, z), linear and angular velocity of the base."""
        velocity = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.base_body, velocity, 0)
        return (self.data.xpos[self.base_body].copy(), self.data.xquat[self.base_body].copy(),
                velocity[3:].copy(), velocity[:3].copy())

    def _renderer(self, width: int, height: int, depth: bool) -> mujoco.Renderer:
        key = (width, height, depth)
        renderer = self._renderers.get(key)
        if renderer is None:
            renderer = mujoco.Renderer(self.model, height, width)
            if depth:
                renderer.enable_depth_rendering()
            self._renderers[key] = renderer
        return renderer

    @property
    def camera_names(self) -> list[str]:
        return [self.model.camera(i).name for i in range(self.model.ncam)]

    def render_view(self, view: str, width: int, height: int) -> np.ndarray:
        """An RGB picture from a named MJCF camera, or 'overview': a free camera in front of the robot,
        to its left, looking at it."""
        renderer = self._renderer(width, height, False)
        if view == "overview":
            camera = mujoco.MjvCamera()
            camera.lookat[:] = self.data.xpos[self.base_body] + np.array([0.3, 0.0, -0.1])
            camera.distance, camera.azimuth, camera.elevation = 3.2, 210.0, -20.0
            renderer.update_scene(self.data, camera=camera)
        elif view in self.camera_names:
            renderer.update_scene(self.data, camera=view)
        else:
            raise ValueError(f"no camera {view!r}; cameras are overview, {', '.join(self.camera_names)}")
        return renderer.render()

    def scene_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World (position, orientation w x y z) of the task's scene bodies and sites, and its marks."""
        if self.task is None:
            return {}
        poses = {name: (self.data.xpos[self.model.body(name).id].copy(), self.data.xquat[self.model.body(name).id].copy())
                 for name in self.task.scene_bodies}
        for name in self.task.scene_sites:
            site = self.model.site(name).id
            poses[name] = (self.data.site_xpos[site].copy(), mujoco_quat(self.data.site_xmat[site].reshape(3, 3)))
        return poses | self.task.scene_marks(self.model, self.data)

    def render(self, camera: str, width: int, height: int, depth: bool = False) -> RenderedImage:
        renderer = self._renderer(width, height, depth)
        renderer.update_scene(self.data, camera=camera)
        image = renderer.render()
        camera_id = self.model.camera(camera).id
        fy = 0.5 * height / np.tan(np.deg2rad(self.model.cam_fovy[camera_id]) / 2)
        world_R_optical = self.data.cam_xmat[camera_id].reshape(3, 3) @ MJCF_R_OPTICAL
        return RenderedImage(image=image.astype(np.float32) if depth else image, fx=fy, fy=fy,
                             world_position=self.data.cam_xpos[camera_id].copy(),
                             world_orientation=mujoco_quat(world_R_optical))

    def render_spec_camera(self, camera: CameraSpec) -> RenderedImage:
        return self.render(camera.camera, camera.width, camera.height, depth=camera.kind == "depth")

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

