"""Episodes in one process: the simulator, the whole-body controller (and, on a free-standing robot, a
kinematic base or the locomotion policy's leg controller) and a driver — the scripted operator or a
trained policy — at their real rates (physics and controllers 100 Hz, driver 20 Hz), no bus.

The same service logic runs as on the bus (``WholeBodyController``, ``LegController``, the scripted
operator, and for a policy ``ActionChunker`` and ``Policy``), several times faster than the lockstep
stack, which is what makes hundreds of demonstrations and closed-loop evaluations affordable on a few
cores. What differs from the bus is timing only: here a driver's command reaches the controller in the
same tick (on the bus one tick later), and every camera renders at the driver's tick (on the bus each on
its own phase of the 20 Hz period). An episode can be recorded into an episode dataset with the
recorder's arrays, plus the simulator's object poses as ``observation.scene.<name>`` (position and
quaternion w x y z, world frame; simulation only, never a default policy input).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from episodes.noise import ExecutionNoise, NoiseConfig
from geometry.rotations import pose_matrix
from locomotion_service.legs import LegController, LegInputs
from locomotion_service.policy import load_policy
from locomotion_service.service import resolve_policy
from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from schemas.messages import SCHEMA_VERSION, Header, PolicyCommand, TeleopCommand
from schemas.robot_spec import CameraSpec, RobotSpec
from services.recording.assembler import STAND, base_array
from services.recording.episodes import EpisodeEvent, EpisodeWriter
from sim_service.simulation import Simulation
from sim_service.tasks import TASKS
from teleop_service.scripted.observation import observation_in_base_frame
from teleop_service.scripted.operator import Observation, ScriptedOperator
from teleop_service.service import command_fields
from wbc_service.controller import ControllerConfig, WholeBodyController
from wbc_service.ik import ArmIK
from wbc_service.mux import TELEOP

DRIVER_EVERY = 5  # 100 Hz ticks per 20 Hz driver tick
# How a free-standing robot's base moves: "kinematic" (it follows the walking command exactly, within
# acceleration limits) or a locomotion policy's name or directory (the legs walk it).
KINEMATIC = "kinematic"
SCENE_PREFIX = "observation.scene."
IMAGE_PREFIX = "observation.images."


@dataclass
class EpisodeResult:
    success: bool
    stages: dict[str, float]  # stage (or "failure") -> sim time it was reached
    strategy: dict
    steps: int
    sim_s: float = 0.0  # simulated seconds the episode lasted
    episode: dict = field(default_factory=dict)
    wall_s: float = 0.0
    last_phase: str = ""
    outcome: dict[str, float] = field(default_factory=dict)  # the task's continuous measure at the end
    failure: str = ""  # the task's reason, when it failed


class Stack:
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


_STACKS: dict[tuple[str, str], Stack] = {}


def stack(task: str = "dishwasher", base: str = KINEMATIC) -> Stack:
    if (task, base) not in _STACKS:
        _STACKS[task, base] = Stack(task, base)
    return _STACKS[task, base]


def observe(built: Stack) -> Observation:
    """What the scripted operator sees now: hands and scene objects in the base frame."""
    sim = built.sim
    q, _, _ = sim.joint_state()
    world_T_base = pose_matrix(sim.data.xpos[sim.base_body], sim.data.xquat[sim.base_body])
    return observation_in_base_frame(float(sim.data.time), q, world_T_base, sim.scene_poses(), built.fk,
                                     sim.base_mode)


class Driver(Protocol):
    """What commands the robot at 20 Hz: the scripted operator (a TeleopCommand, through the clutch
    semantics) or a policy (a PolicyCommand of joint targets)."""

    source: str  # the controller's source: "teleop" or "policy:NAME@VERSION"
    strategy: dict
    done: bool  # nothing more to do this episode (the scripted plan ended)
    phase: str
    seen: object  # what it saw at its last tick (for traces)
    records: bool  # what the robot does now goes into the episode's recording

    def __call__(self, tick: "DriverTick") -> TeleopCommand | PolicyCommand | None: ...


@dataclass
class DriverTick:
    """One 20 Hz moment as a driver may see it: the simulator's ground truth for the scripted operator,
    the recorded observation arrays for a policy."""

    time_ns: int
    seq: int
    observe_scripted: Callable[[], Observation]
    arrays: dict[str, np.ndarray]


class ScriptedDriver:
    def __init__(self, operator: ScriptedOperator, hand_eye: bool = True) -> None:
        """``hand_eye`` False: the head buttons are never pressed, the head stays where it starts (the
        paper's ablation, as the bus's scripted device does it)."""
        self.operator, self.hand_eye = operator, hand_eye
        self.source = TELEOP
        self.strategy = operator.strategy if hand_eye else {**operator.strategy, "hand_eye": False}
        self.seen: Observation | None = None
        self.records = True

    @property
    def done(self) -> bool:
        return self.operator.done

    @property
    def phase(self) -> str:
        return self.operator.phase

    def __call__(self, tick: DriverTick) -> TeleopCommand:
        self.seen = tick.observe_scripted()
        state = self.operator(self.seen)
        if not self.hand_eye:
            state.head_track_left = state.head_track_right = state.head_track_off = False
        return TeleopCommand(header=Header(seq=tick.seq, stamp_ns=tick.time_ns, producer="scripted_operator",
                                           schema_version=SCHEMA_VERSION), **command_fields(state, "scripted"))


@dataclass
class Recording:
    """Where an episode goes and what it keeps; ``cameras`` at ``resolution`` are rendered at 20 Hz."""

    writer: EpisodeWriter | None = None
    cameras: list[str] = field(default_factory=list)
    resolution: int = 96
    scene: bool = True


def camera_specs(spec: RobotSpec, names: list[str], resolution: int) -> list[CameraSpec]:
    known = {c.name: c for c in spec.cameras}
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise ValueError(f"cameras {unknown} are not in robot spec {spec.name}; it has {sorted(known)}")
    return [known[n].model_copy(update={"width": resolution, "height": resolution}) for n in names]


def observation_arrays(sim: Simulation, spec: RobotSpec, cameras: list[CameraSpec], scene: bool) -> dict[str, np.ndarray]:
    """The recorder's observation arrays of this moment (assembler.state_arrays' layout), rendered."""
    q, _, _ = sim.joint_state()
    gyro, orientation, accel = sim.imu()
    arrays = {"observation.state": q[spec.upper_body_indices].astype(np.float32),
              "observation.imu.orientation": orientation.astype(np.float32),
              "observation.imu.angular_velocity": gyro.astype(np.float32),
              "observation.imu.linear_acceleration": accel.astype(np.float32)}
    for camera in cameras:
        arrays[IMAGE_PREFIX + camera.name] = sim.render_spec_camera(camera).image
    if scene:
        for name, (position, quat) in sim.scene_poses().items():
            arrays[SCENE_PREFIX + name] = np.concatenate([position, quat]).astype(np.float32)
    return arrays


def play(task: str, seed: int, make_driver: Callable[[RobotSpec, dict], Driver], max_seconds: float,
         recording: Recording | None = None, noise: NoiseConfig | None = None, trace: list | None = None,
         out_of_distribution: bool = False, ood_kind: str | None = None, base: str = KINEMATIC,
         watch: Callable[[Simulation, dict[str, float]], None] | None = None) -> EpisodeResult:
    """One episode of ``task`` with seed ``seed``. ``make_driver(spec, episode_info)`` builds the driver
    after the reset. With ``noise``, the simulator executes the controller's targets plus an execution
    offset (episodes/noise.py) and the recording keeps the clean targets as the action. ``trace``
    collects (time, phase, what the driver saw) per driver tick. ``base``: how a free-standing robot
    moves (KINEMATIC or a locomotion policy). ``watch(sim, stages so far)`` is called at every driver
    tick (a rollout video draws its frames there)."""
    started = time.perf_counter()
    built = stack(task, base)
    sim, spec = built.sim, built.spec
    if sim.task is not None:
        sim.task.out_of_distribution = out_of_distribution
        if hasattr(sim.task, "ood_kind"):
            sim.task.ood_kind = ood_kind
    episode = sim.reset(seed)
    legs = LegController(spec, built.walking_policy, 1.0 / sim.control_dt) if built.walking_policy else None
    if legs is not None:
        episode["locomotion_policy"] = base
    driver = make_driver(spec, episode)
    controller = WholeBodyController(spec, built.ik, ControllerConfig(robot_R_device=np.eye(3)), sim.joint_state()[0],
                                     source=driver.source)
    execution = ExecutionNoise(spec, noise or NoiseConfig(), np.random.default_rng([seed, 0xDA27]), sim.control_dt)
    recording = recording or Recording()
    cameras = camera_specs(spec, recording.cameras, recording.resolution)
    writer = recording.writer
    upper = spec.upper_body_indices
    stages: dict[str, float] = {}
    failure = ""
    teleop, policy, seq, steps = None, None, 0, 0
    if writer is not None:
        writer.add_event(EpisodeEvent(stamp_ns=sim.time_ns, kind="episode_start", detail={
            k: v for k, v in episode.items() if isinstance(v, (bool, int, float, str))}))
    for steps in range(1, int(round(max_seconds / sim.control_dt)) + 1):
        driver_tick = (steps - 1) % DRIVER_EVERY == 0
        arrays: dict[str, np.ndarray] = {}
        if driver_tick:
            if writer is not None or driver.source != TELEOP or cameras:  # someone reads the observation
                arrays = observation_arrays(sim, spec, cameras, recording.scene)
            tick = DriverTick(time_ns=sim.time_ns, seq=seq, observe_scripted=lambda: observe(built), arrays=arrays)
            command = driver(tick)
            seq += 1
            if isinstance(command, TeleopCommand):
                teleop = command
            elif command is not None:
                policy = command
            if trace is not None:
                trace.append((tick.time_ns / 1e9, driver.phase, driver.seen))
            if watch is not None:
                watch(sim, stages)
        out = controller.step(sim.control_dt, teleop, 0.0, policy, 0.0 if policy is not None else float("inf"))
        if driver_tick and writer is not None and driver.records:
            writer.append(sim.time_ns, {**arrays, "action": out.upper_body.astype(np.float32),
                                        "action.base": base_array(out.base) if out.base is not None else STAND})
        sim.set_targets(upper, execution(out.upper_body))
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
            if writer is not None:
                writer.add_event(EpisodeEvent(stamp_ns=sim.time_ns, kind=event.kind, stage=event.stage,
                                              success=True if event.kind == "success" else None,
                                              detail=dict(event.detail)))
        if "success" in stages or "failure" in stages or (driver.done and steps % DRIVER_EVERY == 0):
            break
    if writer is not None:
        writer.add_event(EpisodeEvent(stamp_ns=sim.time_ns, kind="episode_end", success="success" in stages))
    return EpisodeResult(success="success" in stages, stages=stages, strategy=driver.strategy, steps=steps,
                         sim_s=steps * sim.control_dt, episode=episode, wall_s=time.perf_counter() - started,
                         last_phase=driver.phase, outcome=sim.task.outcome(), failure=failure)

