"""Training settings: one dataclass tree, stored as JSON in every run directory and checkpoint."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path


@dataclass
class EnvConfig:
    num_envs: int = 256
    physics_dt: float = 0.005  # s; the policy runs at 100 Hz, so 2 substeps
    control_dt: float = 0.01
    gait_period_s: float = 0.64  # must equal the service's (LocomotionParams.gait_period_s)
    episode_s: float = 20.0  # time-out (bootstrapped, not a failure)
    command_resample_s: float = 4.0
    stand_probability: float = 0.1
    # Of the walking commands, this share keeps one of vx, vy, yaw rate alone (the others zero): turning
    # on the spot and stepping sideways, as an operator does near a task, are rare in the full product
    # of the ranges.
    single_axis_probability: float = 0.0
    vx_range: tuple[float, float] = (-0.5, 1.0)
    vy_range: tuple[float, float] = (-0.3, 0.3)
    yaw_range: tuple[float, float] = (-0.6, 0.6)
    mass_scale_range: tuple[float, float] = (0.9, 1.1)  # every body of the robot, per episode
    friction_range: tuple[float, float] = (0.5, 1.25)  # floor sliding friction, per episode
    push_interval_s: tuple[float, float] = (3.0, 6.0)
    push_force_n: float = 120.0  # largest horizontal force on the pelvis
    push_duration_s: float = 0.1
    init_joint_noise: float = 0.05  # rad, legs, at reset
    fall_height_m: float = 0.6
    fall_tilt_rad: float = 0.8
    feet_only_contacts: bool = True
    # The contact friction model: pyramidal cones with impratio 1 are the cheapest; the simulator runs
    # elliptic cones with impratio 10 (for the fingertips), where friction slips less, and a policy trained
    # on the pyramidal ones falls more often when it stops walking there.
    friction_cone: str = "pyramidal"  # or "elliptic"
    impratio: float = 1.0
    # Freeze the head, arms and hands into rigid links at their default pose, in the training model
    # only: 12 leg joints, the 3 waist joints and the free base (nv 21 instead of 50, much faster
    # physics). The simulator PD-holds the upper body at those same targets with gravity feedforward,
    # so the legs see nearly the same robot; the frozen links keep their masses (and weigh on the legs), and
    # the sim-to-sim check in eval (full model) catches what the difference costs. The observation and the
    # exported policy are legs-only either way.
    freeze_upper_body: bool = True
    # Weld the waist too (the first shipped stages did). On the simulator the torso twists on its PD-held
    # waist (kp 500, kd 10): a policy trained on a rigid one shakes the pelvis in yaw there (the yaw
    # RMSE of BENCHMARKS.md, Locomotion), and stops once the waist servo is made much stiffer.
    freeze_waist: bool = False
    # Each episode welds every frozen arm joint at a uniform draw between its default and this fraction
    # of the way to either limit (0: the default pose, and no draws): the operator holds the arms
    # anywhere, and the legs must carry them there. Needs freeze_upper_body.
    arm_pose_fraction: float = 0.0
    # Runs before 2026-12-20 trained a robot whose frozen links kept their gravcomp, which held the upper
    # body's weight (266 N of the robot's 539 N) up from outside; true replays them (the first shipped
    # stages set it). The simulator carries the whole weight on the legs.
    upper_body_weightless: bool = False
    threads: int = 2  # the mujoco.rollout thread pool


@dataclass
class RewardConfig:
    tracking_sigma: float = 0.25  # (m/s)^2 and (rad/s)^2 of the exp kernels
    lin_vel: float = 1.5
    ang_vel: float = 0.8
    # The yaw rate averaged over about a gait period (an exponential average with this time constant)
    # against the command: the pelvis rocks in yaw with each step, which the instantaneous kernel above
    # cannot tell from a turn that falls short. Off (0) in the stages before 12.
    turn_rate: float = 0.0
    turn_rate_tau_s: float = 0.5
    upright: float = 0.5
    upright_sigma: float = 0.05  # rad^2
    gait: float = 0.6  # phase reference joint tracking
    gait_sigma: float = 0.15  # rad^2 summed over the 12 leg joints
    feet_phase: float = 0.3  # swing foot up, stance foot down
    alive: float = 0.2
    vertical_velocity: float = -0.5
    roll_pitch_rate: float = -0.05
    action_rate: float = -0.1
    torque: float = -1e-6
    joint_accel: float = -2.5e-8
    termination: float = -5.0
    # the gait prior: foot lift by the knee, the hip and ankle pitch share it so the sole stays level
    swing_knee_rad: float = 0.6
    swing_foot_height_m: float = 0.06  # a foot above this counts as swinging


@dataclass
class PPOConfig:
    # The actor's first layer (1470 inputs) is most of the update's cost: 128 wide trains ~1.8x faster
    # than 256 on these cores. The critic reads the small privileged input (training/privileged.py).
    hidden: tuple[int, ...] = (128, 128)  # locomotion_service.policy.build_mlp
    critic_hidden: tuple[int, ...] = (128, 128)
    activation: str = "elu"
    init_log_std: float = -1.2  # std 0.3 rad
    horizon: int = 24  # steps per env per iteration
    epochs: int = 4
    minibatches: int = 4
    gamma: float = 0.99
    # Rewards are about 1 a step, so unscaled returns are about 1 / (1 - gamma) = 100: a critic whose
    # output starts near 0 spends thousands of Adam steps just reaching that range, and its advantages
    # are noise meanwhile. Scaled, the returns are O(1). (Logged rewards are unscaled.)
    reward_scale: float = 0.01
    lam: float = 0.95
    clip: float = 0.2
    value_coef: float = 1.0
    entropy_coef: float = 0.002
    learning_rate: float = 1e-3  # the actor's start; then adapted from the KL
    critic_learning_rate: float = 1e-3
    desired_kl: float = 0.01  # adaptive learning rate (0: fixed)
    max_grad_norm: float = 1.0
    obs_norm_eps: float = 1e-2  # added to the variance: std >= 0.1


@dataclass
class TrainConfig:
    seed: int = 0
    iterations: int = 1_000_000  # usually bounded by --minutes
    checkpoint_every: int = 25
    torch_threads: int = 2  # the update runs after the rollout, so both take both cores in turn
    env: EnvConfig = field(default_factory=EnvConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        return _build(cls, data)

    @classmethod
    def load(cls, path: str | Path) -> "TrainConfig":
        """JSON (or YAML) with any subset of the fields; unknown keys are an error."""
        return cls.from_dict(read_overrides(path))

    def with_overrides(self, overrides: dict) -> "TrainConfig":
        """This configuration with ``overrides`` (any subset of the fields, nested) applied on top."""
        return TrainConfig.from_dict(_merge(self.to_dict(), overrides))


def read_overrides(path: str | Path) -> dict:
    text = Path(path).read_text()
    if str(path).endswith((".yaml", ".yml")):
        import yaml

        return yaml.safe_load(text) or {}
    return json.loads(text)


def _merge(base: dict, overrides: dict) -> dict:
    out = dict(base)
    for key, value in overrides.items():
        out[key] = _merge(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return out


def _build(cls, data: dict):
    known = {f.name: f for f in fields(cls)}
    unknown = set(data) - set(known)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} settings: {sorted(unknown)}")
    kwargs = {}
    defaults = cls()
    for name, value in data.items():
        current = getattr(defaults, name)
        if is_dataclass(current):
            kwargs[name] = _build(type(current), value)
        elif isinstance(current, tuple):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)
