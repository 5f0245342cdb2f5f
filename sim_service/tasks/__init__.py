"""The paper's simulated tasks, by name. Each is a Task (base.py): it adds its objects to the robot's
MjSpec, randomises them at reset and detects its stages from physics state."""

from __future__ import annotations

from sim_service.tasks.base import StageEvent, Task
from sim_service.tasks.dishwasher import DishwasherTask
from sim_service.tasks.reach import ReachTask
from sim_service.tasks.wiping import WipingTask

TASKS: dict[str, type[Task]] = {
    DishwasherTask.name: DishwasherTask,
    WipingTask.name: WipingTask,
    ReachTask.name: ReachTask,
}

__all__ = ["TASKS", "StageEvent", "Task", "DishwasherTask", "ReachTask", "WipingTask"]
