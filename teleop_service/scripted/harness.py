"""The scripted operators by task, in process (episodes/inprocess.py): Simulation + WholeBodyController
+ ScriptedOperator (and, on a free-standing robot, either a kinematic base or the locomotion policy's leg
controller) at their real rates (physics/controllers 100 Hz, operator 20 Hz), no bus. The controller
sees the operator's newest TeleopCommand with age 0, and its outputs go to the simulator every tick."""

from __future__ import annotations

from episodes.inprocess import KINEMATIC, EpisodeResult, ScriptedDriver, play
from robots import DEFAULT_SPEC_PATH
from sim_service.tasks import TASKS
from teleop_service.scripted.dishwasher import make_dishwasher_operator
from teleop_service.scripted.reach import make_reach_operator
from teleop_service.scripted.wiping import make_wiping_operator

# task -> make_<task>_operator(spec, seed, strategy, spec_path)
OPERATORS = {"dishwasher": make_dishwasher_operator, "wiping": make_wiping_operator, "reach": make_reach_operator}

__all__ = ["KINEMATIC", "OPERATORS", "EpisodeResult", "default_episode_s", "run_episode"]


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
    return play(task, seed, lambda spec, _: ScriptedDriver(OPERATORS[task](spec, seed, strategy, DEFAULT_SPEC_PATH)),
                max_seconds, trace=trace, base=base)
