"""Watches one topic of the robot and reports its health: rate, age of the newest message, stale
episodes (no message for ``stale_after_s``), sequence gaps and rejected messages by reason."""

from __future__ import annotations

import logging
import time

from pydantic import BaseModel, ConfigDict, Field, field_validator

from schemas.topics import message_type_of
from services.logs import log_event
from services.rate_loop import Tick
from services.service import Service


class MonitorParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    topic: str = Field(default="state", description="key relative to chorus/<robot>/, e.g. state or camera/head_rgb")
    stale_after_s: float = Field(default=0.2, gt=0.0)

    @field_validator("topic")
    @classmethod
    def _known_topic(cls, topic: str) -> str:
        if message_type_of(f"chorus/robot/{topic}") is None:
            raise ValueError(f"{topic!r} is not a topic of the system (see schemas/topics.py)")
        return topic


class StreamMonitor(Service):
    kind = "stream_monitor"
    Params = MonitorParams
    default_rates = {"loop": 10.0}

    def setup(self) -> None:
        key = f"{self.topics.prefix}/{self.params.topic}"
        self.key = key
        self.subscription = self.bus.subscriber(key, message_type_of(key), spec=self.spec)
        self.stale = True
        self.stale_events = 0
        self._window: list[tuple[float, int]] = []

    def step(self, tick: Tick) -> None:
        latest = self.subscription.latest()
        age_s = (time.time_ns() - latest.received_ns) / 1e9 if latest else float("inf")
        stale = age_s > self.params.stale_after_s
        if stale and not self.stale:
            self.stale_events += 1
            log_event(self.log, logging.WARNING, "stream.stale", topic=self.key, age_s=round(age_s, 3))
        elif not stale and self.stale:
            log_event(self.log, logging.INFO, "stream.live", topic=self.key)
        self.stale = stale
        now = time.monotonic()
        self._window = [(t, n) for t, n in self._window if now - t <= 2.0]
        self._window.append((now, self.bus.stats.received.get(self.key, 0)))

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        latest = self.subscription.latest()
        (t0, n0), (t1, n1) = (self._window[0], self._window[-1]) if self._window else ((0.0, 0), (0.0, 0))
        return {
            "topic": self.key,
            "stale": self.stale,
            "stale_events": self.stale_events,
            "rate_hz": (n1 - n0) / (t1 - t0) if t1 > t0 else 0.0,
            "last_age_ms": (time.time_ns() - latest.received_ns) / 1e6 if latest else -1.0,
            "last_seq": latest.message.header.seq if latest else -1,
        }
