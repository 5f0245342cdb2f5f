"""Replay: the recorded bytes, on their recorded keys, with their recorded timing (scaled by ``rate``).

Timing follows the log times (when the recorder received each message), so the interleaving of
streams is the one that was seen live. The payloads are untouched: the receivers see the original
headers, stamps and sequence numbers.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import zenoh

from schemas.messages import MESSAGE_TYPES, Message
from services.recording.mcap_log import RecordingError, RecordingReader

Publish = Callable[[str, type[Message], bytes], None]


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    loops: int = 0
    late_max_ms: float = 0.0  # worst lateness of a publication against its schedule

    @property
    def total(self) -> int:
        return sum(self.published.values())


class Replayer:
    def __init__(self, path: str, publish: Publish, rate: float = 1.0, loop: bool = False,
                 topics: list[str] | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        if not rate > 0:
            raise ValueError(f"rate must be positive, got {rate}")
        self.reader = RecordingReader(path)
        self.summary = self.reader.check_usable()
        if not self.summary.message_count:
            raise RecordingError(path, "holds no messages")
        self.keys: set[str] | None = None
        if topics is not None:
            patterns = [zenoh.KeyExpr(t) for t in topics]
            self.keys = {k for k in self.summary.counts if any(p.includes(zenoh.KeyExpr(k)) for p in patterns)}
            if not self.keys:
                raise RecordingError(path, f"holds nothing on {topics}; its keys are {sorted(self.summary.counts)}")
        self.publish = publish
        self.rate = rate
        self.loop = loop
        self.clock = clock

    def key_types(self) -> dict[str, str]:
        """Each key that will be replayed, with its message type name."""
        types = {}
        for message in self.reader.messages(self.keys):
            types.setdefault(message.key, message.type_name)
            if len(types) == len(self.keys or self.summary.counts):
                break
        return types

    def run(self, stop: threading.Event) -> ReplayStats:
        """Publish until the end (or forever with ``loop``) or until ``stop`` is set."""
        stats = ReplayStats()
        span_ns = self.summary.last_log_ns - self.summary.first_log_ns
        # Between loops, one average message period: the last message does not land on the first.
        gap_ns = span_ns // max(self.summary.message_count - 1, 1)
        start = self.clock()
        offset_ns = 0
        while not stop.is_set():
            for message in self.reader.messages(self.keys):
                due = start + (offset_ns + message.log_time_ns - self.summary.first_log_ns) / 1e9 / self.rate
                wait = due - self.clock()
                if wait > 0 and stop.wait(wait):
                    return stats
                stats.late_max_ms = max(stats.late_max_ms, (self.clock() - due) * 1e3)
                self.publish(message.key, MESSAGE_TYPES[message.type_name], message.payload)
                stats.published[message.key] = stats.published.get(message.key, 0) + 1
            stats.loops += 1
            if not self.loop:
                break
            offset_ns += span_ns + gap_ns
        return stats
