"""The locomotion service: RobotState and BaseVelocity in, LegTargets (spec leg order) out at 100 Hz.

A trained policy drives the legs when one is loaded and everything is fresh; otherwise the stand
controller does (DESIGN.md §6): no policy, stale state, no command for command_timeout_s, or mode
"stand". With stale state the legs hold the plain default pose (old IMU readings are not fed back).
Every switch is logged and counted, and the first targets of a new controller are blended in from the
last ones sent so that a switch never jumps.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from locomotion_service.observation import ObservationBuilder
from locomotion_service.policy import Policy, load_policy
from locomotion_service.stand import StandController
from schemas.messages import BaseVelocity, LegTargets, RobotState
from services.logs import log_event
from services.rate_loop import Tick
from services.service import Service


SHIPPED_POLICIES = Path(__file__).parent / "policies"


def resolve_policy(name_or_path: str) -> Path:
    """A shipped policy by name, else the path as given (so a manifest needs no absolute paths)."""
    shipped = SHIPPED_POLICIES / name_or_path
    return shipped if "/" not in name_or_path and shipped.is_dir() else Path(name_or_path)


class LocomotionParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    policy: str | None = Field(default=None, description="a shipped policy's name (locomotion_service/policies/NAME) "
                                                         "or an exported policy directory; none: stand only")
    gait_period_s: float = Field(default=0.64, gt=0.0, le=5.0)
    stale_after_s: float = Field(default=0.05, gt=0.0)
    command_timeout_s: float = Field(default=0.2, gt=0.0)
    mode: Literal["auto", "stand"] = "auto"
    blend_s: float = Field(default=0.1, ge=0.0, description="blend time from the old controller's targets")


class LocomotionService(Service):
    kind = "locomotion"
    Params = LocomotionParams
    default_rates = {"loop": 100.0}
    lockstep_role = "follow"

    def setup(self) -> None:
        spec = self.spec
        self.leg_indices = spec.leg_indices
        self.default = spec.default_positions()[self.leg_indices]
        lower, upper = spec.limits()
        self.lower, self.upper = lower[self.leg_indices], upper[self.leg_indices]
        self.policy: Policy | None = load_policy(resolve_policy(self.params.policy)) if self.params.policy else None
        self.stand = StandController(spec)
        self.observation = ObservationBuilder(self.default, self.params.gait_period_s, 1.0 / self.rates["loop"])
        self.state_sub = self.bus.subscriber(self.topics.state, RobotState, spec=spec)
        self.command_sub = self.bus.subscriber(self.topics.cmd_base_velocity, BaseVelocity)
        self.legs_pub = self.bus.publisher(self.topics.cmd_legs, LegTargets)
        self.controller = "none"  # "policy", "stand" or "hold" once the first state arrives
        self.reason = "starting"
        self.switches: dict[str, int] = {}
        self.published = 0
        self.last_targets = self.default.copy()
        self.blend_from: np.ndarray | None = None
        self.blend_left = 0

    def _choose(self, state, command) -> tuple[str, str]:
        if self.age_s(state) > self.params.stale_after_s:
            return "hold", "stale_state"
        if self.params.mode == "stand":
            return "stand", "requested"
        if self.policy is None:
            return "stand", "no_policy"
        if command is None or self.age_s(command) > self.params.command_timeout_s:
            return "stand", "no_command"
        return "policy", "ok"

    def _switch(self, controller: str, reason: str) -> None:
        if controller == self.controller and reason == self.reason:
            return
        key = f"{self.controller}->{controller}:{reason}"
        self.switches[key] = self.switches.get(key, 0) + 1
        level = logging.INFO if reason in ("ok", "no_policy", "requested") else logging.WARNING
        log_event(self.log, level, "locomotion.switch", previous=self.controller, controller=controller, reason=reason)
        if controller != self.controller and self.controller != "none":
            self.blend_from = self.last_targets.copy()
            self.blend_left = int(round(self.params.blend_s * self.rates["loop"]))
        self.controller, self.reason = controller, reason

    def step(self, tick: Tick) -> None:
        state = self.state_sub.latest()
        if state is None:
            return  # nothing is published before the robot has been seen
        command = self.command_sub.latest()
        controller, reason = self._choose(state, command)
        self._switch(controller, reason)
        message = state.message
        imu = message.imu
        legs_q, legs_v = message.position[self.leg_indices], message.velocity[self.leg_indices]
        previous_action = self.last_targets - self.default
        if controller != "hold":
            # The history runs whichever controller is active, so a policy taking over sees a real past.
            obs = self.observation.step(legs_q, legs_v, imu.orientation, imu.angular_velocity,
                                        command.message.command if controller == "policy" else None,
                                        previous_action)
        if controller == "policy":
            targets = self.default + self.policy(obs)
        elif controller == "stand":
            targets = self.stand.targets(imu.orientation, imu.angular_velocity)
        else:
            targets = self.default.copy()
        if self.blend_left > 0 and self.blend_from is not None:
            steps = int(round(self.params.blend_s * self.rates["loop"]))
            alpha = 1.0 - self.blend_left / (steps + 1)
            targets = (1 - alpha) * self.blend_from + alpha * targets
            self.blend_left -= 1
        targets = np.clip(targets, self.lower, self.upper)  # policy outputs never leave the joint limits
        self.legs_pub.publish(robot_spec_hash=self.spec.hash, position=targets)
        self.last_targets = targets
        self.published += 1

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        stats: dict[str, float | int | str | bool] = {
            "controller": self.controller, "reason": self.reason, "policy_loaded": self.policy is not None,
            "published": self.published, "switches": sum(self.switches.values())}
        stats.update({f"switch.{k}": v for k, v in self.switches.items()})
        return stats
