"""The two drivers of an in-process episode (inprocess.Driver): the scripted operator, through the same
clutch semantics a person's device has, and a trained policy, through the same chunking, clipping and
command path as the policy service."""

from __future__ import annotations

import numpy as np

from episodes.inprocess import DriverTick, policy_command
from policy_service.chunking import ActionChunker
from policy_service.policy import Policy
from schemas.messages import SCHEMA_VERSION, BaseCommand, Header, PolicyCommand, TeleopCommand
from schemas.robot_spec import RobotSpec
from teleop_service.scripted.operator import ScriptedOperator
from teleop_service.service import command_fields
from wbc_service.mux import TELEOP, policy_source

POLICY_NAME, POLICY_VERSION = "policy", "eval"


class ScriptedDriver:
    def __init__(self, operator: ScriptedOperator, hand_eye: bool = True) -> None:
        """``hand_eye`` False: the head buttons are never pressed, the head stays where it starts (the
        paper's ablation, as the bus's scripted device does it)."""
        self.operator, self.hand_eye = operator, hand_eye
        self.source = TELEOP
        self.strategy = {**operator.strategy, "hand_eye": hand_eye}

    @property
    def done(self) -> bool:
        return self.operator.done

    @property
    def phase(self) -> str:
        return self.operator.phase

    def __call__(self, tick: DriverTick) -> TeleopCommand:
        state = self.operator(tick.observe_scripted())
        if not self.hand_eye:
            state.head_track_left = state.head_track_right = state.head_track_off = False
        return TeleopCommand(header=Header(seq=tick.seq, stamp_ns=tick.time_ns, producer="scripted_operator",
                                           schema_version=SCHEMA_VERSION), **command_fields(state, "scripted"))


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
        self.chosen: list[tuple[int, int]] = []  # (time ns, executed proposal) per prediction

    def __call__(self, tick: DriverTick) -> PolicyCommand:
        def predict() -> np.ndarray:
            prediction = self.policy.predict(tick.arrays)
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
