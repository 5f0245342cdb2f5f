"""Drives joints with slow sines around the default pose: bring-up of a robot's joints (or a simulator)
without a controller, and a controller stand-in that follows the lockstep clock. Time is the stamp clock
(sim time in lockstep), so in lockstep its targets are a function of the tick alone."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from schemas.messages import LegTargets, UpperBodyTargets
from services.rate_loop import Tick
from services.service import Service


class ExerciserParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    amplitude: float = Field(default=0.2, ge=0.0, le=1.0, description="rad, before clipping to limits")
    frequency_hz: float = Field(default=0.5, gt=0.0, le=5.0)
    legs: bool = Field(default=False, description="also drive the legs (a fixed-base robot only!)")


class JointExerciser(Service):
    kind = "joint_exerciser"
    Params = ExerciserParams
    default_rates = {"loop": 100.0}
    lockstep_role = "follow"

    def setup(self) -> None:
        self.upper = self.bus.publisher(self.topics.cmd_upper, UpperBodyTargets)
        self.legs = self.bus.publisher(self.topics.cmd_legs, LegTargets) if self.params.legs else None
        self.default = self.spec.default_positions()
        self.lower, self.upper_limit = self.spec.limits()
        self.phase = np.linspace(0.0, 2 * np.pi, self.spec.num_joints, endpoint=False)

    def targets(self, t: float) -> np.ndarray:
        wave = self.params.amplitude * np.sin(2 * np.pi * self.params.frequency_hz * t + self.phase)
        return np.clip(self.default + wave, self.lower, self.upper_limit)

    def step(self, tick: Tick) -> None:
        targets = self.targets(self.now_ns() / 1e9)
        self.upper.publish(robot_spec_hash=self.spec.hash, source=self.name,
                           position=targets[self.spec.upper_body_indices])
        if self.legs is not None:
            self.legs.publish(robot_spec_hash=self.spec.hash, position=targets[self.spec.leg_indices])
