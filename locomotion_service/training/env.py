"""Batched environments: N copies of the free-standing default robot, one MjModel copy each (the copies
carry each episode's randomised masses and floor friction), stepped together by one persistent
mujoco.rollout.Rollout thread pool: the whole batch's physics is one C call per policy step, and the
state of every environment lives in one (N, nstate) array, so nothing is looped over in Python except
the few environments that reset.

The training model is the simulator's (Simulation.compensate_gravity: upper body PD + gravity
feedforward, its weight on the legs, held at its default targets) with these changes: a 5 ms physics
step (2 substeps per 10 ms policy step; stable with implicitfast, checked standing and falling), by
default pyramidal friction cones with impratio 1 (friction_cone, impratio), when feet_only_contacts,
every robot geom except the soles removed from collision, and, when freeze_upper_body, the head, arm and hand joints (and their actuators) removed, their links welded
to their parents at the spec's default pose (freeze_joints): the legs, the waist (PD-held at its default,
as in the simulator: its torsional give is what the legs must not shake) and the free base are the only
dofs; with freeze_waist the waist is welded too, as the first shipped stages trained.

Observations come from BatchedObservation, the vectorised twin of
locomotion_service.observation.ObservationBuilder (tests prove they are equal element for element).
"""

from __future__ import annotations

import copy
import mujoco
import numpy as np
from mujoco import rollout

from geometry.rotations import roll_pitch_yaw_batch, world_z_in_body_batch
from locomotion_service.observation import (BACKWARD_SCALE, CLIP, CONSTANT, FORWARD_SCALE, FRAME_LAYOUT,
                                            FRAME_SIZE, FRAMES, LATERAL_SCALE, NUM_LEG_JOINTS, VELOCITY_SCALE,
                                            YAW_SCALE)
from locomotion_service.training.config import EnvConfig, RewardConfig
from locomotion_service.training.privileged import PRIVILEGED_SIZE, privileged_observation
from locomotion_service.training.rewards import compute_rewards
from locomotion_service.training.upper_body_weight import UpperBodyWeight
from locomotion_service.training.welds import FrozenArmPoses, freeze_joints, upper_body_joints
from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from sim_service.simulation import Simulation
from sim_service.tasks.scene_utils import apply_default_pose

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS  # time, qpos, qvel (the robot has no act, history or plugins)
CONTROL = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED  # targets, then pushes
FOOT_CONTYPE = 8


class BatchedObservation:
    """ObservationBuilder over N environments: same frame, same history rule, same clock rule."""

    def __init__(self, num: int, default_leg_positions: np.ndarray, gait_period_s: float = 0.64,
                 dt: float = 0.01) -> None:
        self.default = np.asarray(default_leg_positions, dtype=np.float64)
        self.gait_period_s, self.dt, self.num = gait_period_s, dt, num
        self.history = np.zeros((num, FRAMES, FRAME_SIZE), dtype=np.float32)
        self.phase_time = np.zeros(num)
        self.empty = np.ones(num, dtype=bool)

    def reset(self, mask: np.ndarray | None = None) -> None:
        mask = np.ones(self.num, dtype=bool) if mask is None else mask
        self.phase_time[mask] = 0.0
        self.empty[mask] = True

    @property
    def phase(self) -> np.ndarray:
        return 2 * np.pi * self.phase_time / self.gait_period_s

    def step(self, joint_position, joint_velocity, imu_orientation, imu_angular_velocity, command,
             previous_action, ids: np.ndarray | None = None) -> np.ndarray:
        """command (N, 4): vx, vy, yaw rate, move (0/1). Returns (N, 1470) float32, oldest frame first.
        With ``ids`` only those environments step (the inputs are then rows for ``ids``) and only their
        rows are returned."""
        if ids is None:
            ids = np.arange(self.num)
        command = np.asarray(command, dtype=np.float64)
        vx, vy, yaw, moving = command[:, 0], command[:, 1], command[:, 2], command[:, 3] > 0.5
        phase_time = self.phase_time[ids]
        phase_time[~moving] = 0.0
        m = np.where(moving, 1.0, 0.0)
        frame = np.empty((len(ids), FRAME_SIZE), dtype=np.float64)
        phase = 2 * np.pi * phase_time / self.gait_period_s
        frame[:, FRAME_LAYOUT["phase"]] = np.stack([np.sin(phase), np.cos(phase)], axis=1)
        frame[:, 2] = m * vx * np.where(vx >= 0, FORWARD_SCALE, BACKWARD_SCALE)
        frame[:, 3] = -m * vy * LATERAL_SCALE
        frame[:, 4] = -m * yaw * YAW_SCALE
        frame[:, FRAME_LAYOUT["joint_position"]] = np.asarray(joint_position) - self.default
        frame[:, FRAME_LAYOUT["joint_velocity"]] = np.asarray(joint_velocity) * VELOCITY_SCALE
        frame[:, FRAME_LAYOUT["previous_action"]] = previous_action
        frame[:, FRAME_LAYOUT["angular_velocity"]] = imu_angular_velocity
        frame[:, FRAME_LAYOUT["roll_pitch_yaw"]] = roll_pitch_yaw_batch(np.asarray(imu_orientation, dtype=np.float64))
        frame[:, FRAME_LAYOUT["constant"].start] = CONSTANT
        frame[:, FRAME_LAYOUT["stand"].start] = 1.0 - m
        frame = np.clip(frame, -CLIP, CLIP).astype(np.float32)
        history = self.history[ids]
        history[:, :-1] = history[:, 1:].copy()
        history[:, -1] = frame
        empty = self.empty[ids]
        history[empty] = frame[empty][:, None, :]
        self.history[ids] = history
        self.empty[ids] = False
        phase_time[moving] = (phase_time[moving] + self.dt) % self.gait_period_s
        self.phase_time[ids] = phase_time
        return history.reshape(len(ids), -1)


def simulator_robot(spec) -> mujoco.MjSpec:
    """The free robot as the simulator builds it (the upper body's gravity compensation), uncompiled."""
    robot = mujoco.MjSpec.from_file(str(variant_path(DEFAULT_SPEC_PATH, spec, "free")))
    Simulation.compensate_gravity(robot, spec)
    return robot


def training_model(cfg: EnvConfig, spec=None) -> mujoco.MjModel:
    """The free robot as training steps it, with sensors for what the rewards read (sole heights and leg
    actuator forces) next to the IMU, so one rollout call returns everything a step needs."""
    spec = spec or default_spec()
    robot = simulator_robot(spec)
    if cfg.freeze_upper_body:
        frozen = set(upper_body_joints(spec))
        if not cfg.freeze_waist:
            frozen -= {j.name for j in spec.joints if j.group == "waist"}
        bodies = [robot.joint(name).parent for name in frozen]
        freeze_joints(robot, {j.name: j.default for j in spec.joints if j.name in frozen})
        if cfg.freeze_waist and not cfg.upper_body_weightless:
            # A link frozen to the pelvis has no joint to carry its gravcomp: kept, it would lift the
            # link from outside. Without it the rigid upper body weighs on the legs, as the simulator's
            # does. (Above a live waist the gravcomp stays, carried by the waist's actuators like the
            # simulator's, and BatchedEnv puts the base's share back on the legs.)
            for body in bodies:
                body.gravcomp = 0.0
    for side in ("left", "right"):
        robot.add_sensor(name=f"{side}_foot_position", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                         objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{side}_foot_site")
    for name in (spec.joint_names[i] for i in spec.leg_indices):
        robot.add_sensor(name=f"{name}_force", type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                         objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname=name)
    model = robot.compile()
    model.opt.timestep = cfg.physics_dt
    cones = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
    if cfg.friction_cone not in cones:
        raise ValueError(f"env.friction_cone must be one of {sorted(cones)}, not {cfg.friction_cone!r}")
    model.opt.cone = cones[cfg.friction_cone]
    model.opt.impratio = cfg.impratio
    if cfg.feet_only_contacts:
        floor = model.geom("floor").id
        for g in range(model.ngeom):
            if g != floor and model.geom_contype[g] != FOOT_CONTYPE:
                model.geom_contype[g] = 0
                model.geom_conaffinity[g] = 0
    return model


class BatchedEnv:
    def __init__(self, cfg: EnvConfig, reward_cfg: RewardConfig, seed: int = 0) -> None:
        substeps = cfg.control_dt / cfg.physics_dt
        if abs(substeps - round(substeps)) > 1e-9:
            raise ValueError("control_dt must be a whole multiple of physics_dt")
        self.cfg, self.reward_cfg, self.substeps = cfg, reward_cfg, int(round(substeps))
        self.spec = spec = default_spec()
        self.base_model = training_model(cfg, spec)
        m = self.base_model
        n = self.num = cfg.num_envs
        self.models = [copy.deepcopy(m) for _ in range(n)]
        self.scratch = mujoco.MjData(m)  # resets are computed here, then copied into the state array
        threads = max(1, cfg.threads)
        self.roller = rollout.Rollout(nthread=threads if threads > 1 else 0)
        self.thread_datas = [mujoco.MjData(m) for _ in range(threads)]
        leg = spec.leg_indices
        names = [spec.joint_names[i] for i in leg]
        self.default = spec.default_positions()[leg]
        lower, upper = spec.limits()
        self.lower, self.upper = lower[leg], upper[leg]
        self.leg_act = np.array([m.actuator(nm).id for nm in names])
        # the actuators left besides the legs' (the waist's, unless frozen) hold their joints' defaults
        held = [j for j in spec.joints if j.name not in names and mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, j.name) >= 0]
        self.held_act = np.array([m.actuator(j.name).id for j in held], dtype=np.int64)
        self.held_targets = np.array([j.default for j in held])
        self.held_qpos = np.array([m.jnt_qposadr[m.joint(j.name).id] for j in held], dtype=np.int64)
        self.leg_qpos = np.array([m.jnt_qposadr[m.joint(nm).id] for nm in names])
        self.leg_qvel = np.array([m.jnt_dofadr[m.joint(nm).id] for nm in names])
        self.pelvis = m.body("pelvis").id
        self.floor = m.geom("floor").id
        # Links frozen to the pelvis have no gravcomp left (training_model): nothing to correct. Above a
        # live joint it stays, and its share on the free base is taken back here, so the legs carry the
        # whole robot.
        lifted = m.body_gravcomp.any() and not cfg.upper_body_weightless
        self.upper_body_weight = UpperBodyWeight(n, self.pelvis) if lifted else None

        def sensor(name):
            i = m.sensor(name).id
            return slice(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i])

        self.gyro_slice, self.quat_slice = sensor("imu_gyro"), sensor("imu_quat")
        self.foot_slices = [sensor("left_foot_position"), sensor("right_foot_position")]
        self.force_adr = np.array([m.sensor_adr[m.sensor(f"{nm}_force").id] for nm in names])
        self.state_size = mujoco.mj_stateSize(m, STATE)
        if self.state_size != 1 + m.nq + m.nv:
            raise ValueError("the training robot must have no actuator activations, history or plugins")
        self.qpos_at, self.qvel_at = 1, 1 + m.nq  # the state is [time, qpos, qvel]
        self.control_size = mujoco.mj_stateSize(m, CONTROL)
        self.push_at = m.nu + 6 * self.pelvis  # xfrc_applied follows ctrl; force before torque
        self.robot_bodies = np.arange(1, m.nbody)  # everything but the world
        self.arm_poses = None
        if cfg.arm_pose_fraction > 0:
            if not cfg.freeze_upper_body:
                raise ValueError("arm_pose_fraction poses frozen arms: it needs freeze_upper_body")
            self.arm_poses = FrozenArmPoses(spec, m, cfg.arm_pose_fraction)
        self.arm_angles = np.zeros((n, 0)) if self.arm_poses is None else np.tile(self.arm_poses.default, (n, 1))
        self.nominal_mass = m.body_mass.copy()
        self.nominal_inertia = m.body_inertia.copy()
        self.rng = np.random.default_rng(seed)
        self.obs_builder = BatchedObservation(n, self.default, cfg.gait_period_s, cfg.control_dt)
        self.state = np.zeros((n, self.state_size))
        self.sensors = np.zeros((n, m.nsensordata))  # the sensors of the latest physics step
        self.control = np.zeros((n, self.substeps, self.control_size))
        self.control[:, :, self.held_act] = self.held_targets
        self.state_out = np.zeros((n, self.substeps, self.state_size))
        self.sensor_out = np.zeros((n, self.substeps, m.nsensordata))
        self.command = np.zeros((n, 4))
        self.command_timer = np.zeros(n)
        self.push_timer = np.zeros(n)
        self.push_left = np.zeros(n, dtype=np.int64)
        self.push_force = np.zeros((n, 2))
        self.episode_step = np.zeros(n, dtype=np.int64)
        self.previous_action = np.zeros((n, NUM_LEG_JOINTS))
        self.previous_velocity = np.zeros((n, NUM_LEG_JOINTS))
        self.mean_yaw_rate = np.zeros(n)
        self.mass_scale = np.ones(n)
        self.friction = np.ones(n)
        self.obs = np.zeros((n, FRAME_SIZE * FRAMES), dtype=np.float32)
        self.critic_obs = np.zeros((n, FRAME_SIZE + PRIVILEGED_SIZE), dtype=np.float32)
        self.max_steps = int(round(cfg.episode_s / cfg.control_dt))

    # -- views of the batch state ----------------------------------------------------------------------

    def qpos(self) -> np.ndarray:
        return self.state[:, self.qpos_at:self.qvel_at]

    def qvel(self) -> np.ndarray:
        return self.state[:, self.qvel_at:]

    # -- episodes ------------------------------------------------------------------------------------

    def _sample_commands(self, ids: np.ndarray) -> None:
        c, r = self.cfg, self.rng
        k = len(ids)
        cmd = np.stack([r.uniform(*c.vx_range, k), r.uniform(*c.vy_range, k), r.uniform(*c.yaw_range, k),
                        (r.random(k) >= c.stand_probability).astype(np.float64)], axis=1)
        cmd[cmd[:, 3] == 0, :3] = 0.0
        if c.single_axis_probability > 0:  # (no draws otherwise: runs without it replay unchanged)
            single = r.random(k) < c.single_axis_probability
            kept = r.integers(0, 3, k)
            for axis in range(3):
                cmd[single & (kept != axis), axis] = 0.0
        self.command[ids] = cmd
        self.command_timer[ids] = c.command_resample_s

    def _apply_randomisation(self, i: int) -> None:
        model = self.models[i]
        model.body_mass[self.robot_bodies] = self.nominal_mass[self.robot_bodies] * self.mass_scale[i]
        model.body_inertia[self.robot_bodies] = self.nominal_inertia[self.robot_bodies] * self.mass_scale[i]
        model.geom_friction[self.floor, 0] = self.friction[i]
        if self.arm_poses is not None:
            self.arm_poses.apply(model, self.arm_angles[i])

    def _reset_envs(self, ids: np.ndarray) -> None:
        c, r, data = self.cfg, self.rng, self.scratch
        for i in ids:
            self.mass_scale[i] = r.uniform(*c.mass_scale_range)
            self.friction[i] = r.uniform(*c.friction_range)
            if self.arm_poses is not None:
                self.arm_angles[i] = self.arm_poses.sample(r)
            self._apply_randomisation(i)
            model = self.models[i]
            if self.cfg.freeze_upper_body:  # the base from the home keyframe, the joints left at default
                mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
                data.qpos[self.held_qpos] = self.held_targets
            else:
                mujoco.mj_resetData(model, data)
                apply_default_pose(model, data, self.spec)
            yaw = r.uniform(-np.pi, np.pi)
            data.qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            data.qpos[self.leg_qpos] = self.default + r.uniform(-c.init_joint_noise, c.init_joint_noise, 12)
            data.qvel[:] = 0.0
            data.ctrl[self.leg_act] = self.default
            data.time = 0.0
            mujoco.mj_forward(model, data)
            if self.upper_body_weight is not None:
                self.upper_body_weight.measure(i, model, data)
            mujoco.mj_getState(model, data, self.state[i], STATE)
            self.sensors[i] = data.sensordata
        self._sample_commands(ids)
        self.push_timer[ids] = r.uniform(*c.push_interval_s, len(ids))
        self.push_left[ids] = 0
        self.episode_step[ids] = 0
        self.previous_action[ids] = 0.0
        self.previous_velocity[ids] = 0.0
        self.mean_yaw_rate[ids] = 0.0
        mask = np.zeros(self.num, dtype=bool)
        mask[ids] = True
        self.obs_builder.reset(mask)

    def reset(self) -> np.ndarray:
        self._reset_envs(np.arange(self.num))
        self.obs = self._observe()
        self.critic_obs = self._critic_observe()
        return self.obs

    def _observe(self, ids: np.ndarray | None = None) -> np.ndarray:
        rows = slice(None) if ids is None else ids
        q = self.qpos()[rows][:, self.leg_qpos]
        v = self.qvel()[rows][:, self.leg_qvel]
        quat, gyro = self.sensors[rows, self.quat_slice], self.sensors[rows, self.gyro_slice]
        return self.obs_builder.step(q, v, quat, gyro, self.command[rows], self.previous_action[rows], ids=ids)

    def _critic_observe(self) -> np.ndarray:
        return privileged_observation(self.obs[:, -FRAME_SIZE:], self.qpos(), self.qvel(), self.foot_heights(),
                                      self.push_force * (self.push_left > 0)[:, None], self.mass_scale,
                                      self.friction)

    def foot_heights(self) -> np.ndarray:
        return np.stack([self.sensors[:, s][:, 2] for s in self.foot_slices], axis=1)

    # -- stepping ------------------------------------------------------------------------------------

    def _physics(self, targets: np.ndarray) -> None:
        self.control[:, :, self.leg_act] = targets[:, None, :]
        pushing = (self.push_left > 0)[:, None]
        if self.upper_body_weight is not None:
            wrench = self.upper_body_weight.wrench(self.qpos()[:, 3:7])
            self.control[:, :, self.push_at:self.push_at + 6] = wrench[:, None, :]
        self.control[:, :, self.push_at:self.push_at + 2] = (self.push_force * pushing)[:, None, :]
        self.roller.rollout(self.models, self.thread_datas, self.state, self.control, control_spec=CONTROL,
                            nstep=self.substeps, state=self.state_out, sensordata=self.sensor_out, skip_checks=True)
        self.state[:] = self.state_out[:, -1]
        self.sensors[:] = self.sensor_out[:, -1]

    def step(self, action: np.ndarray):
        """action (N, 12): leg targets minus default. Returns obs, reward, terminated, truncated, info;
        finished environments are reset and their obs is the new episode's first."""
        c = self.cfg
        action = np.asarray(action, dtype=np.float64)
        targets = np.clip(self.default + action, self.lower, self.upper)
        applied = targets - self.default  # what the observation's previous_action will see
        self.push_timer -= c.control_dt
        start = self.push_timer <= 0
        if start.any():
            ids = np.flatnonzero(start)
            angle = self.rng.uniform(-np.pi, np.pi, len(ids))
            magnitude = self.rng.uniform(0.0, c.push_force_n, len(ids))
            self.push_force[ids] = np.stack([np.cos(angle), np.sin(angle)], axis=1) * magnitude[:, None]
            self.push_left[ids] = int(round(c.push_duration_s / c.control_dt))
            self.push_timer[ids] = self.rng.uniform(*c.push_interval_s, len(ids))
        self._physics(targets)
        self.push_left = np.maximum(self.push_left - 1, 0)
        qpos, qvel = self.qpos(), self.qvel()
        leg_v = qvel[:, self.leg_qvel]
        quat = self.sensors[:, self.quat_slice]
        rpy = roll_pitch_yaw_batch(quat)
        # the free joint: world linear velocity, body-frame angular velocity
        lin_world, ang_local = qvel[:, 0:3], qvel[:, 3:6]
        yaw_rate = np.einsum("nj,nj->n", world_z_in_body_batch(qpos[:, 3:7]), ang_local)
        cy, sy = np.cos(rpy[:, 2]), np.sin(rpy[:, 2])
        lin_heading = np.stack([cy * lin_world[:, 0] + sy * lin_world[:, 1],
                                -sy * lin_world[:, 0] + cy * lin_world[:, 1], lin_world[:, 2]], axis=1)
        upright_z = 1 - 2 * (quat[:, 1] ** 2 + quat[:, 2] ** 2)
        tilt = np.arccos(np.clip(upright_z, -1.0, 1.0))
        terminated = (qpos[:, 2] < c.fall_height_m) | (tilt > c.fall_tilt_rad)
        self.episode_step += 1
        truncated = (self.episode_step >= self.max_steps) & ~terminated
        joint_accel = (leg_v - self.previous_velocity) / c.control_dt
        self.mean_yaw_rate += (yaw_rate - self.mean_yaw_rate) * min(1.0, c.control_dt / self.reward_cfg.turn_rate_tau_s)
        reward, terms = compute_rewards(
            self.reward_cfg, command=self.command, base_lin_vel=lin_heading, yaw_rate=yaw_rate,
            mean_yaw_rate=self.mean_yaw_rate,
            roll_pitch=rpy[:, :2], base_ang_vel=self.sensors[:, self.gyro_slice],
            joint_offset=qpos[:, self.leg_qpos] - self.default, phase=self.obs_builder.phase,
            foot_height=self.foot_heights(), action=applied, previous_action=self.previous_action,
            torque=self.sensors[:, self.force_adr], joint_accel=joint_accel, terminated=terminated)
        self.previous_action = applied
        self.previous_velocity = leg_v
        self.command_timer -= c.control_dt
        due = np.flatnonzero(self.command_timer <= 0)
        if len(due):
            self._sample_commands(due)
        done = terminated | truncated
        obs = self._observe()
        if done.any():
            ids = np.flatnonzero(done)
            self._reset_envs(ids)
            obs[ids] = self._observe(ids=ids)  # only the reset envs' builders step again
        self.obs = obs
        self.critic_obs = self._critic_observe()
        info = {"terms": terms, "lin_vel": lin_heading, "yaw_rate": yaw_rate}
        return obs, reward, terminated, truncated, info

    # -- checkpoints ---------------------------------------------------------------------------------

    def get_state(self) -> tuple[dict[str, np.ndarray], dict]:
        ob = self.obs_builder
        arrays = {"mj_state": self.state, "sensors": self.sensors, "mass_scale": self.mass_scale,
                  "friction": self.friction, "command": self.command, "command_timer": self.command_timer,
                  "push_timer": self.push_timer, "push_left": self.push_left, "push_force": self.push_force,
                  "episode_step": self.episode_step, "previous_action": self.previous_action,
                  "previous_velocity": self.previous_velocity, "mean_yaw_rate": self.mean_yaw_rate,
                  "obs": self.obs, "critic_obs": self.critic_obs,
                  "obs_history": ob.history, "obs_phase_time": ob.phase_time, "obs_empty": ob.empty.astype(np.uint8)}
        if self.arm_poses is not None:
            arrays["arm_angles"] = self.arm_angles
        if self.upper_body_weight is not None:
            arrays["upper_body_weight"] = self.upper_body_weight.weight
            arrays["pelvis_com_T_upper_com"] = self.upper_body_weight.pelvis_com_T_upper_com
        return {k: np.ascontiguousarray(v) for k, v in arrays.items()}, {"rng": self.rng.bit_generator.state}

    def set_state(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        """The batch as a checkpoint left it; a checkpoint of another robot model (a stage that changed
        which joints are frozen) starts every environment afresh, from the checkpoint's generator."""
        if arrays["mj_state"].shape != self.state.shape:
            self.rng.bit_generator.state = meta["rng"]
            self.reset()
            return
        self.state[:] = arrays["mj_state"]
        self.sensors[:] = arrays["sensors"]
        for name in ("mass_scale", "friction", "command", "command_timer", "push_timer", "push_left", "push_force",
                     "episode_step", "previous_action", "previous_velocity", "obs", "critic_obs"):
            setattr(self, name, arrays[name].copy())
        # A checkpoint from before the running yaw rate: it starts from rest.
        self.mean_yaw_rate = arrays["mean_yaw_rate"].copy() if "mean_yaw_rate" in arrays else np.zeros(self.num)
        if self.arm_poses is not None:  # a checkpoint from before arm poses: the default pose
            self.arm_angles = arrays["arm_angles"].copy() if "arm_angles" in arrays else self.arm_angles
        for i in range(self.num):
            self._apply_randomisation(i)
        if self.upper_body_weight is not None:
            if "upper_body_weight" in arrays:
                self.upper_body_weight.weight = arrays["upper_body_weight"].copy()
                self.upper_body_weight.pelvis_com_T_upper_com = arrays["pelvis_com_T_upper_com"].copy()
            else:  # a checkpoint from before the weight was put back: measured where the batch stands
                for i in range(self.num):
                    mujoco.mj_setState(self.models[i], self.scratch, self.state[i], STATE)
                    mujoco.mj_forward(self.models[i], self.scratch)
                    self.upper_body_weight.measure(i, self.models[i], self.scratch)
        ob = self.obs_builder
        ob.history, ob.phase_time = arrays["obs_history"].copy(), arrays["obs_phase_time"].copy()
        ob.empty = arrays["obs_empty"].astype(bool)
        self.rng.bit_generator.state = meta["rng"]

    def close(self) -> None:
        self.roller.close()
