"""Episodes in one process: the simulator, the whole-body controller and a driver — the scripted
operator or a trained policy — at their real rates (physics and controller 100 Hz, driver 20 Hz), no bus.

The same service logic runs as on the bus (``WholeBodyController``, ``ActionChunker``, ``Policy``,
the scripted operator), several times faster than the lockstep stack, which is what makes hundreds of
demonstrations and closed-loop evaluations affordable on a few cores. What differs from the bus is
timing only: here a driver's command reaches the controller in the same tick (on the bus one tick
later), and every camera renders at the driver's tick (on the bus each on its own phase of the 20 Hz
period). An episode can be recorded into an episode dataset with the recorder's arrays, plus the
simulator's object poses as ``observation.scene.<name>`` (position and quaternion w x y z, world frame;
simulation only, never a default policy input).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from episodes.noise import ExecutionNoise, NoiseConfig
from schemas.messages import SCHEMA_VERSION, BaseCommand, Header, PolicyCommand, TeleopCommand
from schemas.robot_spec import CameraSpec
from services.recording.assembler import STAND, base_array
from services.recording.episodes import EpisodeEvent, EpisodeWriter
from teleop_service.scripted.harness import OPERATOR_EVERY, EpisodeResult, _stack, observe
from wbc_service.controller import ControllerConfig, WholeBodyController
from wbc_service.mux import TELEOP

SCENE_PREFIX = "observation.scene."
IMAGE_PREFIX = "observation.images."


class Driver(Protocol):
    """What commands the robot at 20 Hz: the scripted operator (a TeleopCommand, through the clutch
    semantics) or a policy (a PolicyCommand of joint targets)."""

    source: str  # the controller's source: "teleop" or "policy:NAME@VERSION"
    strategy: dict
    done: bool  # nothing more to do this episode (the scripted plan ended)
    phase: str

    def __call__(self, tick: "DriverTick") -> TeleopCommand | PolicyCommand | None: ...


@dataclass
class DriverTick:
    """One 20 Hz moment as a driver may see it: the simulator's ground truth for the scripted operator,
    the recorded observation arrays for a policy."""

    time_ns: int
    seq: int
    observe_scripted: Callable[[], object]
    arrays: dict[str, np.ndarray]


@dataclass
class Recording:
    """Where an episode goes and what it keeps; ``cameras`` at ``resolution`` are rendered at 20 Hz."""

    writer: EpisodeWriter | None = None
    cameras: list[str] = field(default_factory=list)
    resolution: int = 96
    scene: bool = True


def camera_specs(spec, names: list[str], resolution: int) -> list[CameraSpec]:
    known = {c.name: c for c in spec.cameras}
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise ValueError(f"cameras {unknown} are not in robot spec {spec.name}; it has {sorted(known)}")
    return [known[n].model_copy(update={"width": resolution, "height": resolution}) for n in names]


def observation_arrays(sim, spec, cameras: list[CameraSpec], scene: bool) -> dict[str, np.ndarray]:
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


def play(task: str, seed: int, make_driver: Callable[[object, dict], Driver], max_seconds: float,
         recording: Recording | None = None, noise: NoiseConfig | None = None, trace: list | None = None,
         out_of_distribution: bool = False, ood_kind: str | None = None) -> EpisodeResult:
    """One episode of ``task`` with seed ``seed``. ``make_driver(spec, episode_info)`` builds the driver
    after the reset. With ``noise``, the simulator executes the controller's targets plus an execution
    offset (episodes/noise.py) and the recording keeps the clean targets as the action. ``trace``
    collects (time, phase, driver inputs) per driver tick."""
    started = time.perf_counter()
    stack = _stack(task)
    sim, spec = stack.sim, stack.spec
    if sim.task is not None:
        sim.task.out_of_distribution = out_of_distribution
        if hasattr(sim.task, "ood_kind"):
            sim.task.ood_kind = ood_kind
    episode = sim.reset(seed)
    driver = make_driver(spec, episode)
    controller = WholeBodyController(spec, stack.ik, ControllerConfig(robot_R_device=np.eye(3)), sim.joint_state()[0],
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
        driver_tick = (steps - 1) % OPERATOR_EVERY == 0
        arrays: dict[str, np.ndarray] = {}
        if driver_tick:
            if writer is not None or driver.source != TELEOP:
                arrays = observation_arrays(sim, spec, cameras, recording.scene)
            tick = DriverTick(time_ns=sim.time_ns, seq=seq, observe_scripted=lambda: observe(stack), arrays=arrays)
            command = driver(tick)
            seq += 1
            if isinstance(command, TeleopCommand):
                teleop = command
            elif command is not None:
                policy = command
            if trace is not None:
                trace.append((sim.data.time, driver.phase, tick))
        out = controller.step(sim.control_dt, teleop, 0.0, policy, 0.0 if policy is not None else float("inf"))
        if driver_tick and writer is not None:
            writer.append(sim.time_ns, {**arrays, "action": out.upper_body.astype(np.float32),
                                        "action.base": base_array(out.base) if out.base is not None else STAND})
        sim.set_targets(upper, execution(out.upper_body))
        if sim.kinematic_base:
            sim.base_command = np.array([out.base.vx, out.base.vy, out.base.yaw_rate])
        for event in sim.step():
            key = event.stage if event.kind == "stage" else event.kind
            stages.setdefault(key, float(sim.data.time))
            if event.kind == "failure":
                failure = str(event.detail.get("reason", ""))
            if writer is not None:
                writer.add_event(EpisodeEvent(stamp_ns=sim.time_ns, kind=event.kind, stage=event.stage,
                                              success=True if event.kind == "success" else None,
                                              detail=dict(event.detail)))
        if "success" in stages or "failure" in stages or (driver.done and steps % OPERATOR_EVERY == 0):
            break
    if writer is not None:
        writer.add_event(EpisodeEvent(stamp_ns=sim.time_ns, kind="episode_end", success="success" in stages))
    return EpisodeResult(success="success" in stages, stages=stages, strategy=driver.strategy, steps=steps,
                         episode=episode, wall_s=time.perf_counter() - started, last_phase=driver.phase,
                         outcome=sim.task.outcome(), failure=failure)


def policy_command(upper_body: np.ndarray, base: BaseCommand | None, name: str, version: str, spec_hash: str,
                   seq: int, stamp_ns: int) -> PolicyCommand:
    return PolicyCommand(header=Header(seq=seq, stamp_ns=stamp_ns, producer="policy", schema_version=SCHEMA_VERSION),
                         robot_spec_hash=spec_hash, policy=name, version=version,
                         upper_body=np.asarray(upper_body, dtype=np.float64), base=base)
