"""The robot spec: the single source of joint names, order, groups, limits, default pose, PD gains,
end-effector frames and cameras. Every joint vector on the bus follows its order and carries its hash."""

from __future__ import annotations

import hashlib
import json
from functools import cached_property
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

Name = str  # identifiers: letters, digits, underscores


class JointSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    name: Name = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")
    group: Name
    lower: float = Field(description="position limit, rad")
    upper: float = Field(description="position limit, rad")
    velocity_limit: float = Field(gt=0, description="rad/s")
    effort_limit: float = Field(gt=0, description="N·m")
    default: float = Field(description="default (home) position, rad")
    kp: float = Field(ge=0, description="PD stiffness, N·m/rad")
    kd: float = Field(ge=0, description="PD damping, N·m·s/rad")

    @model_validator(mode="after")
    def _limits_ordered(self) -> JointSpec:
        if not self.lower < self.upper:
            raise ValueError(f"joint {self.name}: lower limit {self.lower} must be below upper {self.upper}")
        if not self.lower <= self.default <= self.upper:
            raise ValueError(f"joint {self.name}: default {self.default} outside [{self.lower}, {self.upper}]")
        return self


class FrameSpec(BaseModel):
    """A named frame of the description (an MJCF site), e.g. a hand's end-effector."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    name: Name
    site: Name


class CameraSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    name: Name
    kind: Literal["rgb", "depth"]
    camera: Name = Field(description="camera name in the MJCF")
    width: int = Field(gt=0, le=4096)
    height: int = Field(gt=0, le=4096)
    fovy_deg: float = Field(gt=0, lt=180)
    rate_hz: float = Field(gt=0, le=120)


class RobotSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    name: Name
    description: str = ""
    variants: dict[Name, str] = Field(description="variant name -> MJCF path relative to the spec file")
    joints: tuple[JointSpec, ...]
    upper_body_groups: tuple[Name, ...] = Field(description="groups of the upper-body action, in order")
    leg_groups: tuple[Name, ...] = ()
    end_effectors: tuple[FrameSpec, ...] = ()
    head_frame: Name | None = None
    base_frame: Name | None = None
    cameras: tuple[CameraSpec, ...] = ()

    @model_validator(mode="after")
    def _consistent(self) -> RobotSpec:
        names = [j.name for j in self.joints]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"duplicate joint names: {duplicates}")
        groups = {j.group for j in self.joints}
        for field in ("upper_body_groups", "leg_groups"):
            missing = [g for g in getattr(self, field) if g not in groups]
            if missing:
                raise ValueError(f"{field} names groups with no joints: {missing}; groups are {sorted(groups)}")
        # Groups must be contiguous so that a group is a slice of the joint vector.
        seen: list[str] = []
        for j in self.joints:
            if not seen or seen[-1] != j.group:
                if j.group in seen:
                    raise ValueError(f"joints of group {j.group!r} are not contiguous")
                seen.append(j.group)
        camera_names = [c.name for c in self.cameras]
        if len(set(camera_names)) != len(camera_names):
            raise ValueError(f"duplicate camera names: {camera_names}")
        if not self.variants:
            raise ValueError("at least one variant (MJCF file) is required")
        return self

    # -- derived views ------------------------------------------------------------------------------------

    @cached_property
    def hash(self) -> str:
        """Stable across runs and machines: sha256 of the canonical JSON of the spec, 16 hex digits."""
        canonical = json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()[:16]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def groups(self) -> dict[str, tuple[str, ...]]:
        out: dict[str, list[str]] = {}
        for j in self.joints:
            out.setdefault(j.group, []).append(j.name)
        return {g: tuple(n) for g, n in out.items()}

    def indices(self, groups: tuple[str, ...] | list[str]) -> np.ndarray:
        """Indices into the full joint vector of the given groups' joints, in the given group order."""
        by_group = {g: [] for g in self.groups}
        for i, j in enumerate(self.joints):
            by_group[j.group].append(i)
        unknown = [g for g in groups if g not in by_group]
        if unknown:
            raise KeyError(f"unknown joint groups {unknown}; known: {list(by_group)}")
        return np.array([i for g in groups for i in by_group[g]], dtype=np.int64)

    @cached_property
    def upper_body_indices(self) -> np.ndarray:
        return self.indices(self.upper_body_groups)

    @cached_property
    def leg_indices(self) -> np.ndarray:
        return self.indices(self.leg_groups)

    @property
    def num_upper_body(self) -> int:
        return len(self.upper_body_indices)

    @property
    def num_legs(self) -> int:
        return len(self.leg_indices)

    @cached_property
    def joint_set_sizes(self) -> dict[str, int]:
        """Length of a joint vector of each joint set a message can name (Message.joint_vectors)."""
        return {"all": self.num_joints, "upper_body": self.num_upper_body, "legs": self.num_legs}

    def default_positions(self) -> np.ndarray:
        return np.array([j.default for j in self.joints])

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([j.lower for j in self.joints]), np.array([j.upper for j in self.joints])
