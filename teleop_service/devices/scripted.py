"""The scripted operator as a device: it watches the simulation's ground truth on the bus (robot state,
the task's object poses, episode events) and answers each poll with the controller state a person's
device would report.

An episode's operator is made when its ``episode_start`` event arrives, from the seed and the strategy
the reset asked for (so the strategy stored with the episode is the one that was played); a device
started mid-episode (a restarted operator) joins the running one (``join``). Until then, and while the
ground truth is missing, the device reports itself disconnected and the whole-body controller holds the
robot. Without hand-eye coordination (the paper's ablation) the operator's head
buttons never reach the robot: the head stays where it starts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

from geometry.rotations import pose_matrix
from robots import variant_path
from schemas.messages import RobotState, SceneState, TaskEvent
from schemas.robot_spec import RobotSpec
from schemas.topics import Topics
from services.bus import Bus
from teleop_service.devices.base import DeviceState
from teleop_service.scripted.observation import observation_in_base_frame
from teleop_service.scripted.operator import DT, ScriptedOperator
from wbc_service.ik import ArmIK

OperatorFactory = Callable[[RobotSpec, int, dict | None, Path], ScriptedOperator]


def fixed_world_T_base(mjcf: Path) -> np.ndarray:
    """Where a robot bolted to its stand has its pelvis: the base pose is not streamed for a fixed base."""
    model = mujoco.MjModel.from_xml_path(str(mjcf))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body("pelvis").id
    return pose_matrix(data.xpos[body], data.xquat[body])


class ScriptedDevice:
    name = "scripted"

    def __init__(self, bus: Bus, topics: Topics, spec: RobotSpec, spec_path: Path, task: str, variant: str,
                 make_operator: OperatorFactory, hand_eye: bool = True) -> None:
        self.spec, self.spec_path, self.task = spec, spec_path, task
        mjcf = variant_path(spec_path, spec, variant)
        self.fk = ArmIK(spec, mjcf)
        self.fixed_base = fixed_world_T_base(mjcf) if variant == "shelf" else None
        self.make_operator = make_operator
        self.hand_eye = hand_eye
        self.operator: ScriptedOperator | None = None
        self.episode: int | None = None
        self.episode_start_ns = 0
        self._last: DeviceState | None = None  # the last answer, and the simulated time it was made at
        self._last_time = 0.0
        self.episodes_played = 0
        self.joined_episode: int | None = None  # an episode joined mid-way (see ``join``)
        self.state = bus.subscriber(topics.state, RobotState, spec=spec)
        self.scene = bus.subscriber(topics.sim_scene, SceneState)
        self.events = bus.subscriber(topics.task_events, TaskEvent, depth=64)

    def _newest_start(self) -> TaskEvent | None:
        """The newest episode_start of this task since the last poll, if any."""
        started = None
        while (received := self.events.get(timeout=0)) is not None:
            if received.message.kind == "episode_start" and received.message.task == self.task:
                started = received.message
        return started

    @property
    def phase(self) -> str:
        return self.operator.phase if self.operator is not None else "waiting"

    @property
    def done(self) -> bool:
        return self.operator is not None and self.operator.done

    def join(self, started: TaskEvent) -> None:
        """Play the episode that ``started`` began before this device existed (a restarted operator):
        its seed and strategy, its plan from the beginning, from wherever the robot stands now, as an
        operator taking over from a policy does."""
        self._begin(started)
        self.joined_episode = started.episode

    def _begin(self, started: TaskEvent) -> None:
        same = started.episode == self.episode and started.header.stamp_ns == self.episode_start_ns
        if self.operator is not None and same:
            return  # the start this device joined, delivered once more by the subscription
        seed = int(started.detail.get("seed", 0))
        self.operator = self.make_operator(self.spec, seed, started.strategy, self.spec_path)
        self.episode = started.episode
        self.episode_start_ns = started.header.stamp_ns
        self._last, self._last_time = None, 0.0
        self.episodes_played += 1

    def poll(self) -> DeviceState | None:
        started = self._newest_start()
        if started is not None:
            self._begin(started)
        state, scene = self.state.latest(), self.scene.latest()
        if self.operator is None or state is None or scene is None or scene.message.episode != self.episode:
            return None
        robot: RobotState = state.message
        elapsed_s = (robot.header.stamp_ns - self.episode_start_ns) / 1e9
        # The plan advances with simulated time, one operator tick per 50 ms of it: a simulator slower
        # than the wall clock (a loaded machine) then slows the operator down instead of leaving the
        # physics behind its hands. In lockstep every call is exactly one tick.
        if self._last is not None and elapsed_s - self._last_time < 0.9 * DT:
            return self._last
        if robot.ground_truth is not None:
            world_T_base = pose_matrix(robot.ground_truth.world_T_base.position, robot.ground_truth.world_T_base.orientation)
        elif self.fixed_base is not None:
            world_T_base = self.fixed_base
        else:
            return None  # a free base without ground truth: the operator cannot see where it stands
        world_scene = {name: (pose.position, pose.orientation) for name, pose in scene.message.objects.items()}
        observation = observation_in_base_frame(elapsed_s, robot.position, world_T_base, world_scene, self.fk,
                                                robot.base_mode)
        device = self.operator(observation)
        self._last, self._last_time = device, elapsed_s
        if not self.hand_eye:
            device.head_track_left = device.head_track_right = device.head_track_off = False
        return device

    def close(self) -> None:
        """Nothing to release: the subscriptions close with the bus."""
