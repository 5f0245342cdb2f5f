"""Execution noise for demonstrations that teach recovery (DART: Laskey et al., 2017).

The robot executes the operator's targets plus a slowly varying offset, while the dataset records the
clean targets. A policy trained on such data sees states off the demonstrated path, labelled with the
command that leads back to it, instead of only the states a perfect demonstrator visits; and the
offset breaks the proprioception shortcut (next target = current position) that clean data invites.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from schemas.robot_spec import RobotSpec


class NoiseConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    sigma_rad: float = Field(default=0.0, ge=0.0, le=0.3, description="stationary standard deviation per joint")
    tau_s: float = Field(default=0.5, gt=0.0, le=10.0, description="correlation time of the offset")
    groups: tuple[str, ...] = Field(default=("left_arm", "right_arm"),
                                    description="upper-body joint groups the offset moves")

    @property
    def enabled(self) -> bool:
        return self.sigma_rad > 0.0


class ExecutionNoise:
    """An Ornstein-Uhlenbeck offset on the upper-body joints of ``config.groups``, one draw per control
    tick: smooth (a person's arm drifts, it does not vibrate) and stationary at ``sigma_rad``."""

    def __init__(self, spec: RobotSpec, config: NoiseConfig, rng: np.random.Generator, dt: float) -> None:
        unknown = sorted(set(config.groups) - set(spec.upper_body_groups))
        if unknown:
            raise ValueError(f"noise groups {unknown} are not upper-body groups of {spec.name}: "
                             f"{list(spec.upper_body_groups)}")
        upper = list(spec.upper_body_indices)
        self.columns = np.array([upper.index(i) for i in spec.indices(config.groups)], dtype=np.int64)
        self.config, self.rng = config, rng
        self.decay = math.exp(-dt / config.tau_s)
        self.kick = config.sigma_rad * math.sqrt(1.0 - self.decay ** 2)
        self.offset = rng.normal(0.0, config.sigma_rad, len(self.columns)) if config.enabled else np.zeros(len(self.columns))

    def __call__(self, upper_body_targets: np.ndarray) -> np.ndarray:
        """The targets to execute for this tick's clean ``upper_body_targets``."""
        if not self.config.enabled:
            return upper_body_targets
        self.offset = self.decay * self.offset + self.kick * self.rng.normal(size=len(self.columns))
        noisy = np.array(upper_body_targets, dtype=float)
        noisy[self.columns] += self.offset
        return noisy
