"""The leg controller, transport-free: which controller drives the legs this tick, and its targets.

A trained policy drives the legs when one is loaded and everything is fresh; otherwise the stand
controller does (DESIGN.md §6): no policy, stale state, no command for the timeout, or a stand request.
With stale state the legs hold the plain default pose (old IMU readings are not fed back). Every switch
is counted, and the first targets of a new controller are blended in from the last ones sent so that a
switch never jumps. With ``settle_s``, a walking command that turns into a stand command first becomes
steps in place for that long (a zero-velocity walking command): the policy alone falls less often when it
stops that way, but near the wiping task's stand and board the steps cost more than they saved, so it
is off by default (BENCHMARKS.md, Locomotion). The service shell (service.py) and the in-process
harness both run this.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from locomotion_service.observation import ObservationBuilder, command_values
from locomotion_service.policy import Policy
from locomotion_service.stand import StandController
from schemas.robot_spec import RobotSpec


@dataclass
class LegInputs:
    """What one tick sees: leg joints in spec leg order, the IMU, and the newest base command (None if
    there is none) with the ages of the state and the command."""

    legs_q: np.ndarray
    legs_v: np.ndarray
    imu_orientation: np.ndarray
    imu_angular_velocity: np.ndarray
    command: object | None  # a BaseCommand (vx, vy, yaw_rate, move)
    state_age_s: float = 0.0
    command_age_s: float = 0.0


@dataclass
class Switch:
    previous: str
    controller: str
    reason: str


@dataclass
class LegController:
    spec: RobotSpec
    policy: Policy | None
    rate_hz: float = 100.0
    gait_period_s: float = 0.64
    stale_after_s: float = 0.05
    command_timeout_s: float = 0.2
    stand_only: bool = False
    blend_s: float = 0.1
    settle_s: float = 0.0  # off: with 1.28 s the wiping operator did worse (BENCHMARKS.md)
    controller: str = field(default="none", init=False)  # "policy", "stand" or "hold" once a tick has run
    reason: str = field(default="starting", init=False)
    switches: dict[str, int] = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        legs = self.spec.leg_indices
        self.default = self.spec.default_positions()[legs]
        lower, upper = self.spec.limits()
        self.lower, self.upper = lower[legs], upper[legs]
        self.stand = StandController(self.spec)
        self.observation = ObservationBuilder(self.default, self.gait_period_s, 1.0 / self.rate_hz)
        self.last_targets = self.default.copy()
        self.blend_from: np.ndarray | None = None
        self.blend_left = 0
        self.settle_left = 0  # ticks of stepping in place still to come

    @property
    def blend_steps(self) -> int:
        return int(round(self.blend_s * self.rate_hz))

    def _choose(self, inputs: LegInputs) -> tuple[str, str]:
        if inputs.state_age_s > self.stale_after_s:
            return "hold", "stale_state"
        if self.stand_only:
            return "stand", "requested"
        if self.policy is None:
            return "stand", "no_policy"
        if inputs.command is None or inputs.command_age_s > self.command_timeout_s:
            return "stand", "no_command"
        return "policy", "ok"

    def _switch(self, controller: str, reason: str) -> Switch | None:
        if controller == self.controller and reason == self.reason:
            return None
        switch = Switch(self.controller, controller, reason)
        key = f"{self.controller}->{controller}:{reason}"
        self.switches[key] = self.switches.get(key, 0) + 1
        if controller != self.controller and self.controller != "none":
            self.blend_from = self.last_targets.copy()
            self.blend_left = self.blend_steps
        self.controller, self.reason = controller, reason
        return switch

    def _settled(self, command):
        """The command the policy sees: a stand command right after walking becomes stepping in place
        until settle_s has passed."""
        if command_values(command)[3]:
            self.settle_left = int(round(self.settle_s * self.rate_hz))
            return command
        if self.settle_left > 0:
            self.settle_left -= 1
            return (0.0, 0.0, 0.0, True)
        return command

    def step(self, inputs: LegInputs) -> tuple[np.ndarray, Switch | None]:
        """Leg targets (spec leg order, within the joint limits) and the switch this tick made, if any."""
        switch = self._switch(*self._choose(inputs))
        controller = self.controller
        previous_action = self.last_targets - self.default
        if controller == "policy":
            command = self._settled(inputs.command)
        else:
            self.settle_left, command = 0, None
        if controller != "hold":
            # The history runs whichever controller is active, so a policy taking over sees a real past.
            obs = self.observation.step(inputs.legs_q, inputs.legs_v, inputs.imu_orientation,
                                        inputs.imu_angular_velocity, command, previous_action)
        if controller == "policy":
            targets = self.default + self.policy(obs)
        elif controller == "stand":
            targets = self.stand.targets(inputs.imu_orientation, inputs.imu_angular_velocity)
        else:
            targets = self.default.copy()
        if self.blend_left > 0 and self.blend_from is not None:
            alpha = 1.0 - self.blend_left / (self.blend_steps + 1)
            targets = (1 - alpha) * self.blend_from + alpha * targets
            self.blend_left -= 1
        targets = np.clip(targets, self.lower, self.upper)  # policy outputs never leave the joint limits
        self.last_targets = targets
        return targets, switch
