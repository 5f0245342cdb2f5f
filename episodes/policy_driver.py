"""A trained policy as the driver of an in-process episode (inprocess.Driver), through the policy
service's own tick (policy_service/executor.py): the same derived inputs, chunking and clipping."""

from __future__ import annotations

import numpy as np

from episodes.inprocess import DriverTick
from policy_service.executor import PolicyExecutor
from policy_service.policy import Policy
from schemas.messages import SCHEMA_VERSION, Header, PolicyCommand
from schemas.robot_spec import RobotSpec
from wbc_service.mux import policy_source

POLICY_NAME, POLICY_VERSION = "policy", "eval"
RATE_HZ = 20.0


class PolicyDriver:
    """A policy at 20 Hz; records which proposal was executed at each prediction (Choice)."""

    def __init__(self, policy: Policy, spec: RobotSpec, execute_steps: int | None = None,
                 temporal_ensemble: float | None = None) -> None:
        self.policy, self.spec = policy, spec
        self.executor = PolicyExecutor(policy, spec, RATE_HZ, execute_steps, temporal_ensemble)
        self.source = policy_source(POLICY_NAME, POLICY_VERSION)
        self.strategy: dict = {"driver": f"policy:{policy.config.policy}", "selection": policy.selection}
        self.done = False
        self.phase = "policy"
        self.records = True
        self.seen: dict[str, np.ndarray] = {}
        self.chosen: list[tuple[int, int]] = []  # (time ns, executed proposal) per prediction

    def __call__(self, tick: DriverTick) -> PolicyCommand:
        self.seen = tick.arrays

        def predict(inputs: dict[str, np.ndarray]) -> np.ndarray:
            prediction = self.policy.predict(inputs)
            if prediction.index is not None:
                self.chosen.append((tick.time_ns, prediction.index))
            return prediction.chunk

        upper_body, base = self.executor.step(tick.arrays, predict)
        return PolicyCommand(header=Header(seq=tick.seq, stamp_ns=tick.time_ns, producer="policy",
                                           schema_version=SCHEMA_VERSION),
                             robot_spec_hash=self.spec.hash, policy=POLICY_NAME, version=POLICY_VERSION,
                             upper_body=upper_body.astype(np.float64), base=base)



def episode_observations(policy: Policy, task: str, seed: int, seconds: float,
                         driven_by_policy: bool = False) -> list[dict[str, np.ndarray]]:
    """The observations ``policy`` reads (its cameras at its own image size) at each 20 Hz tick of
    ``seconds`` of an in-process episode of ``task``, in order, to replay: driven by the task's scripted
    operator (as in a demonstration dataset), or by ``policy`` itself, synchronously."""
    from episodes.inprocess import Recording, ScriptedDriver, play
    from robots import DEFAULT_SPEC_PATH
    from teleop_service.scripted.harness import OPERATORS

    seen: list[dict[str, np.ndarray]] = []

    class Recorded:
        """The driver, keeping the arrays of each of its ticks."""

        def __init__(self, driver: object) -> None:
            self.driver = driver

        def __getattr__(self, name: str) -> object:
            return getattr(self.driver, name)

        def __call__(self, tick: DriverTick) -> object:
            seen.append(tick.arrays)
            return self.driver(tick)

    def make_driver(spec: RobotSpec, _: dict) -> Recorded:
        if driven_by_policy:
            return Recorded(PolicyDriver(policy, spec))
        return Recorded(ScriptedDriver(OPERATORS[task](spec, seed, None, DEFAULT_SPEC_PATH)))

    encoder = policy.config.encoder
    play(task, seed, make_driver, seconds, Recording(None, list(encoder.cameras), encoder.image_size, scene=True))
    return seen
