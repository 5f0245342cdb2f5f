"""The locomotion service: RobotState and BaseVelocity in, LegTargets (spec leg order) out at 100 Hz.

The bus shell of legs.py (which controller drives the legs, and its targets); every switch is logged.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from locomotion_service.legs import LegController, LegInputs
from locomotion_service.policy import load_policy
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
    settle_s: float = Field(default=0.0, ge=0.0, description="steps in place after walking, before the stand "
                                                             "command reaches the policy (0: none)")


class LocomotionService(Service):
    kind = "locomotion"
    Params = LocomotionParams
    default_rates = {"loop": 100.0}
    lockstep_role = "follow"

    def setup(self) -> None:
        params = self.params
        policy = load_policy(resolve_policy(params.policy)) if params.policy else None
        self.legs = LegController(self.spec, policy, self.rates["loop"], params.gait_period_s, params.stale_after_s,
                                  params.command_timeout_s, params.mode == "stand", params.blend_s,
                                  params.settle_s)
        self.leg_indices = self.spec.leg_indices
        self.state_sub = self.bus.subscriber(self.topics.state, RobotState, spec=self.spec)
        self.command_sub = self.bus.subscriber(self.topics.cmd_base_velocity, BaseVelocity)
        self.legs_pub = self.bus.publisher(self.topics.cmd_legs, LegTargets)
        self.published = 0

    def step(self, tick: Tick) -> None:
        state = self.state_sub.latest()
        if state is None:
            return  # nothing is published before the robot has been seen
        command = self.command_sub.latest()
        message = state.message
        targets, switch = self.legs.step(LegInputs(
            message.position[self.leg_indices], message.velocity[self.leg_indices], message.imu.orientation,
            message.imu.angular_velocity, command.message.command if command is not None else None,
            self.age_s(state), self.age_s(command) if command is not None else 0.0))
        if switch is not None:
            level = logging.INFO if switch.reason in ("ok", "no_policy", "requested") else logging.WARNING
            log_event(self.log, level, "locomotion.switch", previous=switch.previous, controller=switch.controller,
                      reason=switch.reason)
        self.legs_pub.publish(robot_spec_hash=self.spec.hash, position=targets)
        self.published += 1

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        legs = self.legs
        stats: dict[str, float | int | str | bool] = {
            "controller": legs.controller, "reason": legs.reason, "policy_loaded": legs.policy is not None,
            "published": self.published, "switches": sum(legs.switches.values())}
        stats.update({f"switch.{k}": v for k, v in legs.switches.items()})
        return stats
