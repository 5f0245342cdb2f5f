"""The sim-to-sim check: the policy on a robot it was not trained on. The simulator's full free robot
(all 44 joints, the upper body PD-held with gravity feedforward as sim_service runs it, every contact the
simulator has), a 1 ms physics step instead of 5 ms, and the legs' PD computed EXPLICITLY in Python at
every physics step (tau = kp (q* - q) - kd qdot, clipped to the effort limit) instead of MuJoCo's
implicit position actuators, with each environment's masses and floor friction scaled (e.g. ±10 %).

It offers the small interface evaluate.py drives (EvalSim): commands and pushes are set from outside,
nothing resets by itself, and a fallen environment stays fallen (frozen where it fell).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from mujoco import rollout

from locomotion_service.observation import NUM_LEG_JOINTS
from locomotion_service.training.env import (CONTROL, STATE, BatchedObservation, quat_z_row,
                                             roll_pitch_yaw_batch)
from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from sim_service.simulation import Simulation
from sim_service.tasks.scene_utils import apply_default_pose


def explicit_pd_model(physics_dt: float, spec=None) -> mujoco.MjModel:
    """The simulator's free robot with the leg actuators turned into plain torque motors."""
    spec = spec or default_spec()
    robot = mujoco.MjSpec.from_file(str(variant_path(DEFAULT_SPEC_PATH, spec, "free")))
    Simulation.compensate_gravity(robot, spec)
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
    """The batch is stepped one physics step at a time with mujoco.rollout (the torques change every
    step, so they cannot be handed to a longer rollout); the PD law is numpy over the whole batch."""

    def __init__(self, mass_scale: np.ndarray, friction_scale: np.ndarray, physics_dt: float = 0.001,
                 control_dt: float = 0.01, gait_period_s: float = 0.64, fall_height_m: float = 0.6,
                 fall_tilt_rad: float = 0.8, threads: int = 2) -> None:
        self.spec = spec = default_spec()
        base = explicit_pd_model(physics_dt, spec)
        self.num = n = len(mass_scale)
        self.substeps = int(round(control_dt / physics_dt))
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
        self.control = np.zeros((n, 1, mujoco.mj_stateSize(base, CONTROL)))
        self.push_at = base.nu + 6 * self.pelvis
        self.state_out, self.sensor_out = np.zeros((n, 1, size)), np.zeros((n, 1, base.nsensordata))
        self.obs_builder = BatchedObservation(n, self.default, gait_period_s, control_dt)
        self.previous_action = np.zeros((n, NUM_LEG_JOINTS))
        self.fallen = np.zeros(n, dtype=bool)

    def reset(self, command: np.ndarray) -> np.ndarray:
        data = self.scratch
        for i, model in enumerate(self.models):
            apply_default_pose(model, data, self.spec)
            data.ctrl[self.leg_act] = 0.0  # the legs' ctrl is torque now
            mujoco.mj_forward(model, data)
            mujoco.mj_getState(model, data, self.state[i], STATE)
            self.sensors[i] = data.sensordata
            self.control[i, 0, :data.ctrl.size] = data.ctrl  # the upper body's position targets stay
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
        self.control[:, 0, self.push_at:self.push_at + 2] = push_force
        moving = ~self.fallen
        for _ in range(self.substeps):
            q = self.state[:, self.qpos_at:self.qvel_at][:, self.leg_qpos]
            qd = self.state[:, self.qvel_at:][:, self.leg_qvel]
            tau = self.kp * (targets - q) - self.kd * qd
            self.control[:, 0, self.leg_act] = np.clip(tau, -self.effort, self.effort)
            self.roller.rollout(self.models, self.thread_datas, self.state, self.control, control_spec=CONTROL,
                                nstep=1, state=self.state_out, sensordata=self.sensor_out, skip_checks=True)
            self.state[moving] = self.state_out[moving, 0]
            self.sensors[moving] = self.sensor_out[moving, 0]
        self.previous_action = targets - self.default
        m = self.measure()
        self.fallen |= (m["height"] < self.fall_height_m) | (m["tilt"] > self.fall_tilt_rad)
        return self._observe(command)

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
    yaw_rate = np.einsum("nj,nj->n", quat_z_row(qpos[:, 3:7]), qvel[:, 3:6])
    tilt = np.arccos(np.clip(quat_z_row(qpos[:, 3:7])[:, 2], -1.0, 1.0))
    return {"lin_vel": lin_heading, "yaw_rate": yaw_rate, "xy": qpos[:, :2].copy(), "yaw": rpy[:, 2],
            "height": qpos[:, 2].copy(), "tilt": tilt}
