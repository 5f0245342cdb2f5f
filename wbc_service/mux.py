"""Which source drives the robot — the teleoperator or a policy NAME@VERSION — and how a switch happens:
the new source's targets are blended in from the targets of the moment of the switch, over a fixed time,
so the robot never jumps and no control tick is skipped."""

from __future__ import annotations

import re

import numpy as np

TELEOP = "teleop"
_POLICY = re.compile(r"^policy:([A-Za-z0-9_.\-]+)@([A-Za-z0-9_.\-]+)$")


def parse_source(source: str) -> tuple[str, str] | None:
    """None for teleop, (name, version) for 'policy:NAME@VERSION'; ValueError for anything else."""
    if source == TELEOP:
        return None
    match = _POLICY.match(source)
    if match is None:
        raise ValueError(f"source {source!r} is neither 'teleop' nor 'policy:NAME@VERSION'")
    return match.group(1), match.group(2)


def policy_source(name: str, version: str) -> str:
    return f"policy:{name}@{version}"


class SourceMux:
    def __init__(self, initial: str, blend_s: float) -> None:
        parse_source(initial)
        self.active = initial
        self.blend_s = blend_s
        self.switches = 0
        self._from: np.ndarray | None = None
        self._elapsed = 0.0

    def switch(self, source: str, current_targets: np.ndarray) -> bool:
        """Make ``source`` active, blending from ``current_targets``. False when it already is."""
        parse_source(source)
        if source == self.active:
            return False
        self.active = source
        self._from = np.array(current_targets, dtype=float)
        self._elapsed = 0.0
        self.switches += 1
        return True

    def blend(self, targets: np.ndarray, dt: float) -> np.ndarray:
        """The active source's ``targets`` for this tick, mixed with the pre-switch targets while blending."""
        if self._from is None:
            return targets
        self._elapsed += dt
        alpha = min(1.0, self._elapsed / self.blend_s) if self.blend_s > 0 else 1.0
        mixed = (1.0 - alpha) * self._from + alpha * np.asarray(targets, float)
        if alpha >= 1.0:
            self._from = None
        return mixed

    @property
    def blending(self) -> bool:
        return self._from is not None
