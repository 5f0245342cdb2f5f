"""What a service says about itself: its info, stats and configuration (answers to its queryable)."""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from typing import Any

from pydantic import Field

from schemas.messages import MESSAGE_TYPES, SCHEMA_VERSION, Message, Model


@lru_cache(maxsize=1)
def schema_hash() -> str:
    """Hash of every message's JSON schema: two services with the same hash speak the same language."""
    schemas = {name: cls.model_json_schema() for name, cls in sorted(MESSAGE_TYPES.items())}
    canonical = json.dumps({"version": SCHEMA_VERSION, "messages": schemas}, sort_keys=True)
    return hashlib.sha256(canonical.encode()).hexdigest()[:12]


class ServiceInfo(Message):
    name: str
    kind: str
    version: str
    host: str
    robot: str
    pid: int
    started_ns: int = Field(description="wall clock, ns since the epoch")
    schema_hash: str
    robot_spec_hash: str | None = None
    rates_hz: dict[str, float] = {}


class LoopStats(Model):
    target_hz: float
    ticks: int
    measured_hz: float = Field(description="over the last window")
    period_error_mean_us: float = Field(description="wake-up lateness relative to the ideal grid")
    period_error_p99_us: float
    overruns: int = Field(description="ticks whose work took longer than a period")
    missed_ticks: int = Field(description="grid points skipped because the loop was late")
    work_mean_us: float
    work_max_us: float


class ServiceStats(Message):
    uptime_s: float
    loop: LoopStats | None = None
    published: dict[str, int] = {}
    received: dict[str, int] = {}
    sequence_gaps: dict[str, int] = {}
    rejected: dict[str, dict[str, int]] = Field(default={}, description="topic -> reason -> count")
    custom: dict[str, float | int | str | bool] = {}


class ServiceConfig(Message):
    config: dict[str, Any]


INTROSPECTION_TYPES: dict[str, type[Message]] = {
    "info": ServiceInfo, "stats": ServiceStats, "config": ServiceConfig,
}
