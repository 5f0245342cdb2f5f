"""Publishes a RobotState for the manifest's robot in which every joint follows a slow sine around its
default position, inside its limits. For bringing up the bus and tools before a simulator or robot is
connected; it says what it is in every message's producer field."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from schemas.messages import Imu, RobotState
from services.rate_loop import Tick
from services.service import Service


class SignalParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    amplitude: float = Field(default=0.1, ge=0.0, le=1.0, description="rad, before clipping to limits")
    frequency_hz: float = Field(default=0.5, gt=0.0, le=10.0)


class SignalGenerator(Service):
    kind = "signal_generator"
    Params = SignalParams
    default_rates = {"loop": 100.0}

    def setup(self) -> None:
        self.publisher = self.bus.publisher(self.topics.state, RobotState)
        n = self.spec.num_joints
        self.default = self.spec.default_positions()
        self.lower, self.upper = self.spec.limits()
        self.phase = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        self.imu = Imu(angular_velocity=np.zeros(3), orientation=np.array([1.0, 0.0, 0.0, 0.0]),
                       linear_acceleration=np.array([0.0, 0.0, 9.81]))
        self.zeros = np.zeros(n)

    def step(self, tick: Tick) -> None:
        t = tick.index / self.rates["loop"]
        omega = 2 * np.pi * self.params.frequency_hz
        position = np.clip(self.default + self.params.amplitude * np.sin(omega * t + self.phase),
                           self.lower, self.upper)
        velocity = self.params.amplitude * omega * np.cos(omega * t + self.phase)
        self.publisher.publish(robot_spec_hash=self.spec.hash, position=position, velocity=velocity,
                               effort=self.zeros, imu=self.imu, base_mode="fixed")
