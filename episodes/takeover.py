"""A policy drives, then the scripted operator takes over and finishes the episode: demonstrations that
start where a policy's own mistakes lead (DAgger's idea, as an operator who presses takeover does it).

Policies trained on clean demonstrations see only the states the operator visits; in closed loop, a
small error (a plate slid a few centimetres too far) leads to states no demonstration shows, and the
policy extrapolates (slides it off the table). Recorded from the takeover on, these episodes show the
operator's answer to those states. The takeover goes through the controller as on the real robot: the
operator's first command holds the takeover button, and the arms blend from the policy's targets."""

from __future__ import annotations

import numpy as np

from episodes.inprocess import DriverTick, ScriptedDriver
from episodes.policy_driver import PolicyDriver
from schemas.messages import PolicyCommand, TeleopCommand


class TakeoverDriver:
    """``policy`` until the simulated time ``takeover_s``, ``operator`` from then on; only the operator's
    part is recorded (``records``)."""

    def __init__(self, policy: PolicyDriver, operator: ScriptedDriver, takeover_s: float) -> None:
        self.policy, self.operator, self.takeover_s = policy, operator, takeover_s
        self.taken_over = False
        self.strategy = {**operator.strategy, "takeover_s": takeover_s, "takeover_from": policy.strategy["driver"]}

    @property
    def source(self) -> str:
        return self.operator.source if self.taken_over else self.policy.source

    @property
    def records(self) -> bool:
        return self.taken_over

    @property
    def done(self) -> bool:
        return self.taken_over and self.operator.done

    @property
    def phase(self) -> str:
        return self.operator.phase if self.taken_over else self.policy.phase

    @property
    def seen(self) -> object:
        return self.operator.seen if self.taken_over else self.policy.seen

    def __call__(self, tick: DriverTick) -> TeleopCommand | PolicyCommand:
        operator = self.operator.operator
        if operator.home_hands is None:  # the episode's start: where the operator's hands park later
            operator.home_hands = {side: hand.copy() for side, hand in tick.observe_scripted().hands.items()}
        if not self.taken_over and tick.time_ns / 1e9 < self.takeover_s:
            return self.policy(tick)
        if not self.taken_over:
            self.taken_over = True
            operator.press("takeover")  # the controller switches its source on the button's rising edge
        return self.operator(tick)


def draw_takeover_s(seed: int, window_s: tuple[float, float]) -> float:
    """The takeover time of episode ``seed``: uniform in ``window_s``, independent of the scene's and the
    operator's draws from the same seed."""
    return float(np.random.default_rng([seed, 0x7A4E]).uniform(*window_s))
