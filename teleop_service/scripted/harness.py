"""In-process wiring for tests and measurement: Simulation + WholeBodyController + ScriptedOperator (and,
on a free-standing robot, either a kinematic base or the locomotion policy's leg controller) at their real
rates (physics/controllers 100 Hz, operator 20 Hz), no bus. The controller sees the operator's newest
TeleopCommand with age 0, and its outputs go to the simulator every tick."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from locomotion_service.legs import LegController, LegInputs
from locomotion_service.policy import load_policy
from locomotion_service.service import resolve_policy
from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from schemas.messages import SCHEMA_VERSION, Header, TeleopCommand
from sim_service.simulation import Simulation
from sim_service.tasks import TASKS
from teleop_service.scripted.dishwasher import make_dishwasher_operator
from teleop_service.scripted.observation import observation_in_base_frame, pose_matrix
from teleop_service.scripted.operator import Observation, ScriptedOperator
from teleop_service.scripted.reach import make_reach_operator
from teleop_service.scripted.wiping import make_wiping_operator
from teleop_service.service import command_fields
from wbc_service.controller import ControllerConfig, WholeBodyController
from wbc_service.ik import ArmIK

OPERATOR_EVERY = 5  # 100 Hz ticks per 20 Hz operator tick
# task -> make_<task>_operator(spec, seed, strategy, spec_path)
OPERATORS = {"dishwasher": make_dishwasher_operator, "wiping": make_wiping_operator, "reach": make_reach_operator}
# How a free-standing robot's base moves: "kinematic" (it follows the walking command exactly, within
# acceleration limits) or a locomotion policy's name or directory (the legs walk it).
KINEMATIC = "kinematic"


@dataclass
class EpisodeResult:
    success: bool
    stages: dict[str, float]  # stage (or "failure") -> sim time it was reached
    strategy: dict
    steps: int
    episode: dict = field(default_factory=dict)
    wall_s: float = 0.0
    last_phase: str = ""
    outcome: dict[str, float] = field(default_factory=dict)  # the task's continuous measure at the end
    failure: str = ""  # the task's reason, when it failed


class _Stack:
    """Built once per task, base and process: compiling the scene and the IK models costs far more than
    an episode reset."""

    def __init__(self, task: str, base: str) -> None:
        self.spec = default_spec()
        variant = TASKS[task].variant
        self.walking_policy = load_policy(resolve_policy(base)) if variant == "free" and base != KINEMATIC else None
        self.sim = Simulation(self.spec, DEFAULT_SPEC_PATH, variant, TASKS[task](self.spec),
                              kinematic_base=variant == "free" and self.walking_policy is None)
        self.mjcf = variant_path(DEFAULT_SPEC_PATH, self.spec, variant)
        self.ik = ArmIK(self.spec, self.mjcf)  # the controller's
        self.fk = ArmIK(self.spec, self.mjcf)  # the operator's eyes: forward kinematics only


_STACKS: dict[tuple[str, str], _Stack] = {}


def _stack(task: str = "dishwasher", base: str = KINEMATIC) -> _Stack:
    if (task, base) not in _STACKS:
        _STACKS[task, base] = _Stack(task, base)
    return _STACKS[task, base]


def observe(stack: _Stack) -> Observation:
    sim = stack.sim
    q, _, _ = sim.joint_state()
    world_T_base = pose_matrix(sim.data.xpos[sim.base_body], sim.data.xquat[sim.base_body])
    return observation_in_base_frame(float(sim.data.time), q, world_T_base, sim.scene_poses(), stack.fk,
                                     sim.base_mode)


def default_episode_s(task: str, kinematic_base: bool = False) -> float:
    """Simulated seconds before an episode is cut: the task's own length where it sets one, else room
    for the scripted operator's slower episodes (BENCHMARKS.md, Scripted operator: dishwasher about 45 s;
    wiping 60-70 s on the kinematic base and 85-130 s on the walking policy)."""
    if TASKS[task].episode_s is not None:
        return TASKS[task].episode_s
    if TASKS[task].variant != "free":
        return 60.0
    return 90.0 if kinematic_base else 150.0


def run_episode(task: str, seed: int, strategy: dict | None = None, max_seconds: float = 60.0,
                trace: list | None = None, base: str = KINEMATIC) -> EpisodeResult:
    """One episode of ``task`` under its scripted operator. ``trace``, if given, collects per operator
    tick (time, phase, the observation)."""
    started = time.perf_counter()
    stack = _stack(task, base)
    sim, spec = stack.sim, stack.spec
    episode = sim.reset(seed)
    controller = WholeBodyController(spec, stack.ik, ControllerConfig(robot_R_device=np.eye(3)), sim.joint_state()[0])
    legs = LegController(spec, stack.walking_policy, 1.0 / sim.control_dt) if stack.walking_policy else None
    if legs is not None:
        episode["locomotion_policy"] = base
    operator: ScriptedOperator = OPERATORS[task](spec, seed, strategy, DEFAULT_SPEC_PATH)
    upper = spec.upper_body_indices
    stages: dict[str, float] = {}
    failure = ""
    command, seq, steps = None, 0, 0
    for steps in range(1, int(round(max_seconds / sim.control_dt)) + 1):
        if (steps - 1) % OPERATOR_EVERY == 0:
            obs = observe(stack)
            state = operator(obs)
            command = TeleopCommand(header=Header(seq=seq, stamp_ns=sim.time_ns, producer="scripted_operator",
                                                  schema_version=SCHEMA_VERSION),
                                    **command_fields(state, "scripted"))
            seq += 1
            if trace is not None:
                trace.append((obs.time, operator.phase, obs))
        out = controller.step(sim.control_dt, command, 0.0, None, float("inf"))
        sim.set_targets(upper, out.upper_body)
        if sim.kinematic_base:
            sim.base_command = np.array([out.base.vx, out.base.vy, out.base.yaw_rate])
        elif legs is not None:
            q, v, _ = sim.joint_state()
            gyro, orientation, _ = sim.imu()
            leg_targets, _ = legs.step(LegInputs(q[spec.leg_indices], v[spec.leg_indices], orientation, gyro, out.base))
            sim.set_targets(spec.leg_indices, leg_targets)
        for event in sim.step():
            key = event.stage if event.kind == "stage" else event.kind
            stages.setdefault(key, float(sim.data.time))
            if event.kind == "failure":
                failure = str(event.detail.get("reason", ""))
        if "success" in stages or "failure" in stages or (operator.done and steps % OPERATOR_EVERY == 0):
            break
    return EpisodeResult(success="success" in stages, stages=stages, strategy=operator.strategy, steps=steps,
                         episode=episode, wall_s=time.perf_counter() - started, last_phase=operator.phase,
                         outcome=sim.task.outcome(), failure=failure)
