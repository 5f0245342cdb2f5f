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
from teleop_service.scripted.operator import Observation, ScriptedOperator
from teleop_service.service import command_fields
from wbc_service.controller import ControllerConfig, WholeBodyController
from wbc_service.ik import ArmIK
from wbc_service.transforms import quat_to_matrix

OPERATOR_EVERY = 5  # 100 Hz ticks per 20 Hz operator tick


@dataclass
class EpisodeResult:
    success: bool
    stages: dict[str, float]  # stage (or "failure") -> sim time it was reached
    strategy: dict
    steps: int
    episode: dict = field(default_factory=dict)
    wall_s: float = 0.0
    last_phase: str = ""


class _Stack:
    """Built once per process: compiling the scene and the IK models costs far more than an episode reset."""

    def __init__(self) -> None:
        self.spec = default_spec()
        self.sim = Simulation(self.spec, DEFAULT_SPEC_PATH, "shelf", TASKS["dishwasher"](self.spec))
        self.mjcf = variant_path(DEFAULT_SPEC_PATH, self.spec, "shelf")
        self.ik = ArmIK(self.spec, self.mjcf)  # the controller's
        self.fk = ArmIK(self.spec, self.mjcf)  # the operator's eyes: forward kinematics only


_STACK: _Stack | None = None


def _stack() -> _Stack:
    global _STACK
    if _STACK is None:
        _STACK = _Stack()
    return _STACK


def observe(stack: _Stack) -> Observation:
    sim = stack.sim
    q, _, _ = sim.joint_state()
    world_T_base = np.eye(4)
    world_T_base[:3, :3] = quat_to_matrix(sim.data.xquat[sim.base_body])
    world_T_base[:3, 3] = sim.data.xpos[sim.base_body]
    base_T_world = np.linalg.inv(world_T_base)
    frames = stack.fk.forward(q)
    scene = {}
    for name, (p, quat) in sim.scene_poses().items():
        R = base_T_world[:3, :3] @ quat_to_matrix(quat)
        from wbc_service.transforms import matrix_to_quat
        scene[name] = (base_T_world[:3, :3] @ p + base_T_world[:3, 3], matrix_to_quat(R))
    return Observation(time=float(sim.data.time), joint_positions=q,
                       hands={"left": frames["left_hand"], "right": frames["right_hand"]}, scene=scene)


def run_episode(seed: int, strategy: dict | None = None, max_seconds: float = 60.0,
                trace: list | None = None) -> EpisodeResult:
    """One dishwasher episode under the scripted operator. ``trace``, if given, collects per operator tick
    (time, phase, plate position in the base frame)."""
    started = time.perf_counter()
    stack = _stack()
    sim, spec = stack.sim, stack.spec
    episode = sim.reset(seed)
    controller = WholeBodyController(spec, stack.ik, ControllerConfig(robot_R_device=np.eye(3)), sim.joint_state()[0])
    operator: ScriptedOperator = make_dishwasher_operator(spec, seed, strategy)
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
                trace.append((obs.time, operator.phase, obs.scene["plate"][0].copy(), obs.hands, operator))
        out = controller.step(sim.control_dt, command, 0.0, None, float("inf"))
        sim.set_targets(upper, out.upper_body)
        for event in sim.step():
            key = event.stage if event.kind == "stage" else event.kind
            stages.setdefault(key, float(sim.data.time))
        if "success" in stages or "failure" in stages or (operator.done and steps % OPERATOR_EVERY == 0):
            break
    return EpisodeResult(success="success" in stages, stages=stages, strategy=operator.strategy, steps=steps,
                         episode=episode, wall_s=time.perf_counter() - started, last_phase=operator.phase)
