"""What a task is to the simulator: it adds its objects to the scene before compilation, randomises them
at reset, and detects its stages from physics state after every control tick (never from what a
controller intended)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, ClassVar

import mujoco
import numpy as np

from schemas.robot_spec import RobotSpec


@dataclass(frozen=True)
class StageEvent:
    """A stage reached (or the task succeeded or failed) at the current simulation time."""

    kind: str  # "stage" | "success" | "failure"
    stage: str | None = None
    detail: dict[str, float | int | str | bool] = field(default_factory=dict)


class Task:
    name: ClassVar[str]
    variant: ClassVar[str]  # robot variant the task needs: "shelf" (fixed base) or "free"
    stages: ClassVar[tuple[str, ...]]
    # Bodies and sites whose world poses the simulator publishes as ground truth (SceneState).
    scene_bodies: ClassVar[tuple[str, ...]] = ()
    scene_sites: ClassVar[tuple[str, ...]] = ()
    # Simulated seconds an episode may last; None: the usual length for the task's robot variant
    # (teleop_service.scripted.harness.default_episode_s).
    episode_s: ClassVar[float | None] = None

    def __init__(self, spec: RobotSpec, out_of_distribution: bool = False) -> None:
        self.spec = spec
        self.out_of_distribution = out_of_distribution
        self.next_stage = 0  # index into stages of the stage not reached yet
        self.done = False  # success or failure reported: nothing more this episode

    def start_episode(self) -> None:
        self.next_stage = 0
        self.done = False

    def sequence_stages(self, model: mujoco.MjModel, data: mujoco.MjData,
                        detectors: tuple[Callable[[mujoco.MjModel, mujoco.MjData], dict | None], ...],
                        success_detail: Callable[[], dict], failure_reason: str | None) -> list[StageEvent]:
        """Stage events from the task's detectors (one per stage, in order: each returns its details
        once its stage is reached, else None): every stage once, then success; or a failure."""
        if self.done:
            return []
        now = {"sim_time": float(data.time)}
        events: list[StageEvent] = []
        while self.next_stage < len(self.stages):
            detail = detectors[self.next_stage](model, data)
            if detail is None:
                break
            events.append(StageEvent(kind="stage", stage=self.stages[self.next_stage], detail={**detail, **now}))
            self.next_stage += 1
        if self.next_stage == len(self.stages):
            events.append(StageEvent(kind="success", detail={**success_detail(), **now}))
            self.done = True
        elif failure_reason is not None:
            events.append(StageEvent(kind="failure", detail={"reason": failure_reason, **now}))
            self.done = True
        return events

    def add_to_scene(self, scene: mujoco.MjSpec) -> None:
        """Add bodies, geoms, sites, lights and third-person cameras to the scene, before it compiles."""
        raise NotImplementedError

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Look up the ids this task needs in the compiled model."""
        raise NotImplementedError

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> dict[str, float | int | str | bool]:
        """Randomise the scene (object poses, colours, the robot's initial pose where the task asks) for a
        new episode, after the robot was put at its default pose; return what was drawn (episode metadata)."""
        raise NotImplementedError

    def update(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[StageEvent]:
        """Called after every control tick: the stage events reached since the last call (each stage is
        reported once per episode, in order), and success when the last stage is reached."""
        raise NotImplementedError

    def scene_marks(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """What is drawn in the scene that a person at the robot sees, as named world (position, orientation
        w x y z), published with the scene bodies (e.g. the ink left on a board); none by default."""
        return {}

    def outcome(self) -> dict[str, float]:
        """How far the episode got on the task's own continuous measure, read at its end (e.g. the
        fraction of the ink wiped): finer than the stages, which turn it into a pass or fail."""
        return {}
