"""A trained policy as the driver of an in-process episode (inprocess.Driver), through the same chunking,
clipping and command path as the policy service."""

from __future__ import annotations

import numpy as np

from episodes.inprocess import DriverTick, policy_command
from policy_service.chunking import ActionChunker
from policy_service.derived import VELOCITY_KEY, StateHistory
from policy_service.policy import Policy
from schemas.messages import BaseCommand, PolicyCommand
from schemas.robot_spec import RobotSpec
from wbc_service.mux import policy_source

POLICY_NAME, POLICY_VERSION = "policy", "eval"


class PolicyDriver:
    """A policy at 20 Hz: predict a chunk, execute its first N steps (or ensemble), clip to the joint
    limits; records which proposal was executed at each prediction (Choice)."""

    def __init__(self, policy: Policy, spec: RobotSpec, execute_steps: int | None = None,
                 temporal_ensemble: float | None = None) -> None:
        config = policy.config
        self.policy, self.spec = policy, spec
        self.chunker = ActionChunker(config.horizon, execute_steps or config.execute_steps,
                                     temporal_ensemble if temporal_ensemble is not None else config.temporal_ensemble)
        self.slices = policy.action_slices()
        if "action" not in self.slices:
            raise ValueError(f"the policy predicts {list(self.slices)}; it needs 'action' (upper body)")
        lower, upper = spec.limits()
        self.lower, self.upper = lower[spec.upper_body_indices], upper[spec.upper_body_indices]
        self.source = policy_source(POLICY_NAME, POLICY_VERSION)
        self.strategy: dict = {"driver": f"policy:{config.policy}", "selection": policy.selection}
        self.done = False
        self.phase = "policy"
        self.seen: dict[str, np.ndarray] = {}
        self.history = StateHistory(20.0) if VELOCITY_KEY in policy.meta.state_dims else None
        self.chosen: list[tuple[int, int]] = []  # (time ns, executed proposal) per prediction

    def __call__(self, tick: DriverTick) -> PolicyCommand:
        self.seen = tick.arrays if self.history is None else self.history.add(tick.arrays)

        def predict() -> np.ndarray:
            prediction = self.policy.predict(self.seen)
            if prediction.index is not None:
                self.chosen.append((tick.time_ns, prediction.index))
            return prediction.chunk

        action = self.chunker.next(predict)
        upper_body = np.clip(action[self.slices["action"]], self.lower, self.upper)
        base = None
        if "action.base" in self.slices:
            vx, vy, yaw_rate, move = (float(v) for v in action[self.slices["action.base"]])
            base = BaseCommand(vx=float(np.clip(vx, -5, 5)), vy=float(np.clip(vy, -5, 5)),
                               yaw_rate=float(np.clip(yaw_rate, -5, 5)), move=move > 0.5)
        return policy_command(upper_body, base, POLICY_NAME, POLICY_VERSION, self.spec.hash, tick.seq, tick.time_ns)
