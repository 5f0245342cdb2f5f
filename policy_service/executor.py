"""A policy at its control tick, transport-free: the inputs derived from the previous tick, the chunk
executed step by step (or ensembled), the targets clipped to the joint limits and the base command to
its bounds. The policy service on the bus and the in-process driver both run it.

``PolicyExecutor`` predicts inside the tick (synchronous); ``OverlappedExecutor`` predicts the next chunk
while the current one executes and splices it in on its observation's time line (policy_service/splice.py)."""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from policy_service.chunking import ActionChunker
from policy_service.derived import VELOCITY_KEY, StateHistory
from policy_service.policy import Policy
from policy_service.splice import ChunkSplicer, PlannedChunk, SplicedStep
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
        inputs = self.inputs(observation)

        def plan() -> np.ndarray:
            chunk = predict(inputs)
            self.planned_from = observed
            return chunk

        return self.command(self.chunker.next(plan))

    def inputs(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The policy's inputs: the observation, with what is derived from the previous tick's."""
        return observation if self.history is None else self.history.add(observation)

    def command(self, action: np.ndarray) -> tuple[np.ndarray, BaseCommand | None]:
        """An action as (upper-body targets within the joint limits, base command within its bounds or None)."""
        upper_body = np.clip(action[self.slices["action"]], self.lower, self.upper)
        if "action.base" not in self.slices:
            return upper_body, None
        vx, vy, yaw_rate, move = (float(np.clip(v, -BASE_BOUND, BASE_BOUND)) for v in action[self.slices["action.base"]])
        return upper_body, BaseCommand(vx=vx, vy=vy, yaw_rate=yaw_rate, move=move > 0.5)


class ChunkSource(Protocol):
    """Where the next chunk is predicted meanwhile (policy_service/inference.py)."""

    @property
    def busy(self) -> bool: ...

    def submit(self, inputs: dict[str, np.ndarray], capture_ns: int, trace: tuple[TraceHop, ...] = (),
               now_ns: int = 0) -> None: ...

    def take(self, now_ns: int = 0) -> PlannedChunk | None: ...

    def reset(self) -> None: ...

    def close(self, timeout_s: float = 5.0) -> None: ...


class OverlappedExecutor:
    """The policy's tick with inference that overlaps execution: the executing chunk gives this tick's
    step while ``source`` predicts its successor from a newer observation. Only the first chunk of an
    episode (nothing executes yet to overlap with) is predicted in the tick, by ``predict``."""

    def __init__(self, shaping: PolicyExecutor, source: ChunkSource,
                 predict: Callable[[dict[str, np.ndarray]], np.ndarray], rate_hz: float, lead_steps: int,
                 blend_steps: int) -> None:
        """``shaping``: the synchronous executor whose inputs and command shaping this one shares."""
        chunker = shaping.chunker
        if chunker.temporal_ensemble is not None:
            raise ValueError("temporal ensembling predicts every tick: it has nothing to overlap; use inference sync")
        self.shaping, self.source, self.predict = shaping, source, predict
        # A policy that executes no more steps than the lead plans each successor as soon as a chunk starts.
        self.splicer = ChunkSplicer(chunker.horizon, int(round(1e9 / rate_hz)), chunker.execute_steps,
                                    min(lead_steps, chunker.execute_steps), blend_steps)
        self.last: SplicedStep | None = None
        self.planned_from: tuple[TraceHop, ...] = ()
        self.predictions = 0  # started, in the tick or by the source; a chunk dropped as late counts too

    def reset(self) -> None:
        """A new episode, or inputs that went stale: no chunk, in flight or executing, survives."""
        self.source.reset()
        self.splicer.reset()
        self.shaping.reset()
        self.last = None
        self.planned_from = ()

    def step(self, observation: dict[str, np.ndarray], capture_ns: int, now_ns: int,
             observed: tuple[TraceHop, ...] = ()) -> tuple[np.ndarray, BaseCommand | None] | None:
        """This tick's (upper-body targets, base command or None), or None when no step is due yet.
        ``capture_ns``: when the observation was captured, on the clock of ``now_ns``."""
        inputs = self.shaping.inputs(observation)
        arrived = self.source.take(now_ns)
        if arrived is not None:
            self.splicer.offer(arrived, now_ns)
        if not self.splicer.active:
            self.predictions += 1
            self.splicer.offer(PlannedChunk(self.predict(inputs), capture_ns, observed), now_ns)
        step = self.splicer.next()
        if step is None:  # even the chunk predicted now was due before its observation was fresh
            return None
        if self.splicer.wants_prediction and not self.source.busy:
            self.predictions += 1
            self.source.submit(inputs, capture_ns, observed, now_ns)
        self.last = step
        self.planned_from = step.trace
        return self.shaping.command(step.action)

    def close(self) -> None:
        self.source.close()
