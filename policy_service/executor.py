"""A policy at its control tick, transport-free: the inputs derived from the previous tick, the chunk
executed step by step (or ensembled), the targets clipped to the joint limits and the base command to
its bounds. The policy service on the bus and the in-process driver both run it."""

from __future__ import annotations

from typing import Callable

import numpy as np

from policy_service.chunking import ActionChunker
from policy_service.derived import VELOCITY_KEY, StateHistory
from policy_service.policy import Policy
from schemas.messages import BaseCommand, TraceHop
from schemas.robot_spec import RobotSpec

BASE_BOUND = 5.0  # BaseCommand's bounds on each velocity


class PolicyExecutor:
    def __init__(self, policy: Policy, spec: RobotSpec, rate_hz: float, execute_steps: int | None = None,
                 temporal_ensemble: float | None = None) -> None:
        """``execute_steps``, ``temporal_ensemble``: None takes the policy's own."""
        config = policy.config
        self.chunker = ActionChunker(config.horizon, execute_steps or config.execute_steps,
                                     temporal_ensemble if temporal_ensemble is not None else config.temporal_ensemble)
        self.slices = policy.action_slices()
        if "action" not in self.slices:
            raise ValueError(f"the policy predicts {list(self.slices)}; it needs 'action' (upper body)")
        lower, upper = spec.limits()
        self.lower, self.upper = lower[spec.upper_body_indices], upper[spec.upper_body_indices]
        self.history = StateHistory(rate_hz) if VELOCITY_KEY in policy.meta.state_dims else None
        # The trace of the observation the newest chunk was predicted from: the targets of every step of
        # a chunk come from that observation, however many ticks later they are executed.
        self.planned_from: tuple[TraceHop, ...] = ()

    def reset(self) -> None:
        """Forget the pending chunk and the previous tick (a new episode, or inputs that went stale)."""
        self.chunker.reset()
        self.planned_from = ()
        if self.history is not None:
            self.history.reset()

    def step(self, observation: dict[str, np.ndarray], predict: Callable[[dict[str, np.ndarray]], np.ndarray],
             observed: tuple[TraceHop, ...] = ()) -> tuple[np.ndarray, BaseCommand | None]:
        """This tick's (upper-body targets, base command or None); ``predict(inputs)`` -> chunk [T, A] is
        called when a new chunk is due. ``observed`` is the observation's trace: the targets' trace is
        ``planned_from`` afterwards (with temporal ensembling, the newest of the chunks averaged)."""
        inputs = observation if self.history is None else self.history.add(observation)

        def plan() -> np.ndarray:
            chunk = predict(inputs)
            self.planned_from = observed
            return chunk

        action = self.chunker.next(plan)
        upper_body = np.clip(action[self.slices["action"]], self.lower, self.upper)
        if "action.base" not in self.slices:
            return upper_body, None
        vx, vy, yaw_rate, move = (float(np.clip(v, -BASE_BOUND, BASE_BOUND)) for v in action[self.slices["action.base"]])
        return upper_body, BaseCommand(vx=vx, vy=vy, yaw_rate=yaw_rate, move=move > 0.5)
