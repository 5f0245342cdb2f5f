"""The sim-to-sim check: the policy on a robot it was not trained on. The simulator's full free robot
(all 44 joints, the upper body PD-held with gravity feedforward as sim_service runs it, every contact the
simulator has, its weight on the legs: training/upper_body_weight.py), with each environment's masses
and floor friction scaled (e.g. ±10 %), in one of two ways:

- explicit (the default): a 1 ms physics step instead of 5 ms, and the legs' PD computed EXPLICITLY in
  Python at every physics step (tau = kp (q* - q) - kd qdot, clipped to the effort limit) instead of
  MuJoCo's implicit position actuators;
- the stack's own physics (``explicit_pd=False``): the simulator's model exactly as sim_service steps it
  (its MJCF step, 2 ms, implicit position actuators, elliptic cones), the case the operator's episodes
  run in.

The upper body can be held at another pose than the default (``upper_body_pose``, joint name -> rad),
e.g. an arm reaching out, as the whole-body controller holds it during a task.

It offers the small interface evaluate.py drives (EvalSim): commands and pushes are set from outside,
nothing resets by itself, and a fallen environment stays fallen (frozen where it fell).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from mujoco import rollout

from geometry.rotations import roll_pitch_yaw_batch, world_z_in_body_batch
from locomotion_service.observation import NUM_LEG_JOINTS
from locomotion_service.training.env import CONTROL, STATE, BatchedObservation, simulator_robot
from locomotion_service.training.upper_body_weight import UpperBodyWeight
from robots import default_spec
from sim_service.tasks.scene_utils import apply_default_pose


def simulator_model(spec=None) -> mujoco.MjModel:
    """The free robot as sim_service steps it (no task scene)."""
    return simulator_robot(spec or default_spec()).compile()


def explicit_pd_model(physics_dt: float, spec=None) -> mujoco.MjModel:
    """The simulator's free robot with the leg actuators turned into plain torque motors."""
    spec = spec or default_spec()
    robot = simulator_robot(spec)
    for i in spec.leg_indices:
        joint = spec.joints[i]
        actuator = robot.actuator(joint.name)
        actuator.gaintype, actuator.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_NONE
        actuator.gainprm = [1.0] + [0.0] * 9
        actuator.biasprm = [0.0] * 10
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.ctrlrange = [-joint.effort_limit, joint.effort_limit]
    model = robot.compile()
    model.opt.timestep = physics_dt
    return model


class SimToSimEnv:
    """With explicit PD the batch is stepped one physics step at a time with mujoco.rollout (the torques
    change every step, so they cannot be handed to a longer rollout) and the PD law is numpy over the
    whole batch; with the simulator's own actuators one rollout call takes the whole control step."""

    def __init__(self, mass_scale: np.ndarray, friction_scale: np.ndarray, physics_dt: float = 0.001,
                 control_dt: float = 0.01, gait_period_s: float = 0.64, fall_height_m: float = 0.6,
                 fall_tilt_rad: float = 0.8, threads: int = 2, explicit_pd: bool = True,
                 upper_body_pose: dict[str, float] | None = None) -> None:
        self.spec = spec = default_spec()
        self.explicit_pd = explicit_pd
        base = explicit_pd_model(physics_dt, spec) if explicit_pd else simulator_model(spec)
        physics_dt = base.opt.timestep
        self.num = n = len(mass_scale)
        self.substeps = int(round(control_dt / physics_dt))
        if abs(self.substeps * physics_dt - control_dt) > 1e-9:
            raise ValueError(f"control_dt {control_dt} s is not a whole number of {physics_dt} s physics steps")
        pose = dict(upper_body_pose or {})
        legs = {spec.joint_names[i] for i in spec.leg_indices}
        bad = sorted(set(pose) - (set(spec.joint_names) - legs))
        if bad:
            raise ValueError(f"upper_body_pose names joints that are not upper-body spec joints: {bad}")
        self.posed_qpos = np.array([base.jnt_qposadr[base.joint(name).id] for name in pose], dtype=np.int64)
        self.posed_act = np.array([base.actuator(name).id for name in pose], dtype=np.int64)
        self.posed_angles = np.array(list(pose.values()), dtype=np.float64)
        self.control_dt, self.fall_height_m, self.fall_tilt_rad = control_dt, fall_height_m, fall_tilt_rad
        leg = spec.leg_indices
        names = [spec.joint_names[i] for i in leg]
        self.default = spec.default_positions()[leg]
        lower, upper = spec.limits()
        self.lower, self.upper = lower[leg], upper[leg]
        self.kp = np.array([spec.joints[i].kp for i in leg])
        self.kd = np.array([spec.joints[i].kd for i in leg])
        self.effort = np.array([spec.joints[i].effort_limit for i in leg])
        self.leg_act = np.array([base.actuator(nm).id for nm in names])
        self.leg_qpos = np.array([base.jnt_qposadr[base.joint(nm).id] for nm in names])
        self.leg_qvel = np.array([base.jnt_dofadr[base.joint(nm).id] for nm in names])
        self.pelvis = base.body("pelvis").id
        self.upper_body_weight = UpperBodyWeight(n, self.pelvis)
        robot_bodies = np.arange(1, base.nbody)
        floor = base.geom("floor").id
        self.models = []
        for i in range(n):
            model = copy.deepcopy(base)
            model.body_mass[robot_bodies] *= mass_scale[i]
            model.body_inertia[robot_bodies] *= mass_scale[i]
            model.geom_friction[floor, 0] *= friction_scale[i]
            self.models.append(model)
        self.scratch = mujoco.MjData(base)
        self.roller = rollout.Rollout(nthread=threads if threads > 1 else 0)
        self.thread_datas = [mujoco.MjData(base) for _ in range(max(1, threads))]
        quat, gyro = base.sensor("imu_quat").id, base.sensor("imu_gyro").id
        self.quat_slice = slice(base.sensor_adr[quat], base.sensor_adr[quat] + 4)
        self.gyro_slice = slice(base.sensor_adr[gyro], base.sensor_adr[gyro] + 3)
        size = mujoco.mj_stateSize(base, STATE)
        if size != 1 + base.nq + base.nv:
            raise ValueError("the sim-to-sim robot must have no actuator activations, history or plugins")
        self.qpos_at, self.qvel_at = 1, 1 + base.nq
        self.state = np.zeros((n, size))
        self.sensors = np.zeros((n, base.nsensordata))
        steps = 1 if explicit_pd else self.substeps  # the physics steps one rollout call takes
        self.control = np.zeros((n, steps, mujoco.mj_stateSize(base, CONTROL)))
        self.push_at = base.nu + 6 * self.pelvis
        self.state_out, self.sensor_out = np.zeros((n, steps, size)), np.zeros((n, steps, base.nsensordata))
        self.obs_builder = BatchedObservation(n, self.default, gait_period_s, control_dt)
        self.previous_action = np.zeros((n, NUM_LEG_JOINTS))
        self.fallen = np.zeros(n, dtype=bool)

    def reset(self, command: np.ndarray) -> np.ndarray:
        data = self.scratch
        for i, model in enumerate(self.models):
            apply_default_pose(model, data, self.spec)
            data.qpos[self.posed_qpos] = self.posed_angles
            data.ctrl[self.posed_act] = self.posed_angles
            if self.explicit_pd:
                data.ctrl[self.leg_act] = 0.0  # the legs' ctrl is torque now
            mujoco.mj_forward(model, data)
            self.upper_body_weight.measure(i, model, data)
            mujoco.mj_getState(model, data, self.state[i], STATE)
            self.sensors[i] = data.sensordata
            self.control[i, :, :data.ctrl.size] = data.ctrl  # the upper body's position targets stay
        self.previous_action[:] = 0.0
        self.fallen[:] = False
        self.obs_builder.reset()
        return self._observe(command)

    def _observe(self, command: np.ndarray) -> np.ndarray:
        q = self.state[:, self.qpos_at:self.qvel_at][:, self.leg_qpos]
        v = self.state[:, self.qvel_at:][:, self.leg_qvel]
        return self.obs_builder.step(q, v, self.sensors[:, self.quat_slice], self.sensors[:, self.gyro_slice],
                                     command, self.previous_action)

    def step(self, action: np.ndarray, command: np.ndarray, push_force: np.ndarray) -> np.ndarray:
        """action (N, 12), command (N, 4), push_force (N, 2) world N on the pelvis for this step. A
        fallen environment is frozen where it fell."""
        targets = np.clip(self.default + action, self.lower, self.upper)
        pelvis_quat = self.state[:, self.qpos_at + 3:self.qpos_at + 7]
        self.control[:, :, self.push_at:self.push_at + 6] = self.upper_body_weight.wrench(pelvis_quat)[:, None]
        self.control[:, :, self.push_at:self.push_at + 2] = push_force[:, None]  # the weight is vertical
        moving = ~self.fallen
        if self.explicit_pd:
            for _ in range(self.substeps):
                q = self.state[:, self.qpos_at:self.qvel_at][:, self.leg_qpos]
                qd = self.state[:, self.qvel_at:][:, self.leg_qvel]
                tau = self.kp * (targets - q) - self.kd * qd
                self.control[:, 0, self.leg_act] = np.clip(tau, -self.effort, self.effort)
                self._roll(moving, 1)
        else:
            self.control[:, :, self.leg_act] = targets[:, None]
            self._roll(moving, self.substeps)
        self.previous_action = targets - self.default
        m = self.measure()
        self.fallen |= (m["height"] < self.fall_height_m) | (m["tilt"] > self.fall_tilt_rad)
        return self._observe(command)

    def _roll(self, moving: np.ndarray, steps: int) -> None:
        self.roller.rollout(self.models, self.thread_datas, self.state, self.control, control_spec=CONTROL,
                            nstep=steps, state=self.state_out, sensordata=self.sensor_out, skip_checks=True)
        self.state[moving] = self.state_out[moving, -1]
        self.sensors[moving] = self.sensor_out[moving, -1]

    def measure(self) -> dict[str, np.ndarray]:
        """Heading-frame base velocity (N, 3), world yaw rate, base xy, yaw, height and tilt."""
        qpos, qvel = self.state[:, self.qpos_at:self.qvel_at], self.state[:, self.qvel_at:]
        return heading_measurements(qpos, qvel, roll_pitch_yaw_batch(qpos[:, 3:7]))

    def close(self) -> None:
        self.roller.close()


def heading_measurements(qpos: np.ndarray, qvel: np.ndarray, rpy: np.ndarray) -> dict[str, np.ndarray]:
    """From the free base's qpos (N, 7+) and qvel (N, 6+): what evaluation compares to the command."""
    cy, sy = np.cos(rpy[:, 2]), np.sin(rpy[:, 2])
    v = qvel[:, 0:3]
    lin_heading = np.stack([cy * v[:, 0] + sy * v[:, 1], -sy * v[:, 0] + cy * v[:, 1], v[:, 2]], axis=1)
    yaw_rate = np.einsum("nj,nj->n", world_z_in_body_batch(qpos[:, 3:7]), qvel[:, 3:6])
    tilt = np.arccos(np.clip(world_z_in_body_batch(qpos[:, 3:7])[:, 2], -1.0, 1.0))
    return {"lin_vel": lin_heading, "yaw_rate": yaw_rate, "xy": qpos[:, :2].copy(), "yaw": rpy[:, 2],
            "height": qpos[:, 2].copy(), "tilt": tilt}
