"""In-process wiring for tests and measurement: Simulation + WholeBodyController + ScriptedOperator at
their real rates (physics/controller 100 Hz, operator 20 Hz), no bus. The controller sees the operator's
newest TeleopCommand with age 0, and its outputs go to the simulator every tick."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from schemas.messages import SCHEMA_VERSION, Header, TeleopCommand
from sim_service.simulation import Simulation
from sim_service.tasks import TASKS
from teleop_service.scripted.dishwasher import make_dishwasher_operator
from teleop_service.scripted.observation import observation_in_base_frame, pose_matrix
from teleop_service.scripted.operator import Observation, ScriptedOperator
from teleop_service.scripted.wiping import make_wiping_operator
from teleop_service.service import command_fields
from wbc_service.controller import ControllerConfig, WholeBodyController
from wbc_service.ik import ArmIK

OPERATOR_EVERY = 5  # 100 Hz ticks per 20 Hz operator tick
# task -> make_<task>_operator(spec, seed, strategy, spec_path)
OPERATORS = {"dishwasher": make_dishwasher_operator, "wiping": make_wiping_operator}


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


class _Stack:
    """Built once per task and process: compiling the scene and the IK models costs far more than an
    episode reset. A free-standing task's base is kinematic (it follows the base command exactly)."""

    def __init__(self, task: str) -> None:
        self.spec = default_spec()
        variant = TASKS[task].variant
        self.sim = Simulation(self.spec, DEFAULT_SPEC_PATH, variant, TASKS[task](self.spec),
                              kinematic_base=variant == "free")
        self.mjcf = variant_path(DEFAULT_SPEC_PATH, self.spec, variant)
        self.ik = ArmIK(self.spec, self.mjcf)  # the controller's
        self.fk = ArmIK(self.spec, self.mjcf)  # the operator's eyes: forward kinematics only


_STACKS: dict[str, _Stack] = {}


def _stack(task: str = "dishwasher") -> _Stack:
    if task not in _STACKS:
        _STACKS[task] = _Stack(task)
    return _STACKS[task]


def observe(stack: _Stack) -> Observation:
    sim = stack.sim
    q, _, _ = sim.joint_state()
    world_T_base = pose_matrix(sim.data.xpos[sim.base_body], sim.data.xquat[sim.base_body])
    return observation_in_base_frame(float(sim.data.time), q, world_T_base, sim.scene_poses(), stack.fk)


def run_episode(task: str, seed: int, strategy: dict | None = None, max_seconds: float = 60.0,
                trace: list | None = None) -> EpisodeResult:
    """One episode of ``task`` under its scripted operator. ``trace``, if given, collects per operator
    tick (time, phase, the observation)."""
    started = time.perf_counter()
    stack = _stack(task)
    sim, spec = stack.sim, stack.spec
    episode = sim.reset(seed)
    controller = WholeBodyController(spec, stack.ik, ControllerConfig(robot_R_device=np.eye(3)), sim.joint_state()[0])
    operator: ScriptedOperator = OPERATORS[task](spec, seed, strategy, DEFAULT_SPEC_PATH)
    upper = spec.upper_body_indices
    stages: dict[str, float] = {}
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
        for event in sim.step():
            key = event.stage if event.kind == "stage" else event.kind
            stages.setdefault(key, float(sim.data.time))
        if "success" in stages or "failure" in stages or (operator.done and steps % OPERATOR_EVERY == 0):
            break
    return EpisodeResult(success="success" in stages, stages=stages, strategy=operator.strategy, steps=steps,
                         episode=episode, wall_s=time.perf_counter() - started, last_phase=operator.phase,
                         outcome=sim.task.outcome())
