"""A running stack shown as it runs: every topic of one robot, decoded and logged on the caller's thread.

Zenoh's callback thread only appends the raw sample to a bounded queue (a slow viewer must never stall
the session, DESIGN §9); when the view falls behind, the oldest samples are dropped and counted."""

from __future__ import annotations

import time
from collections import Counter, deque
from dataclasses import dataclass, field

import zenoh

from schemas.codec import DecodeError, decode
from schemas.topics import Topics, message_type_of
from services.bus import Bus
from view.logger import ViewLogger
from view.timing import When

QUEUE_CAPACITY = 1000
FLUSH_INTERVAL_S = 0.2  # how far the viewer may lag behind the batched columns
IDLE_WAIT_S = 0.01


@dataclass
class LiveReport:
    received: int = 0
    shown: int = 0
    dropped: int = 0  # the view fell behind and lost these
    rejected: Counter[str] = field(default_factory=Counter)  # "key: reason" -> count


class LiveSource:
    def __init__(self, bus: Bus, topics: Topics, capacity: int = QUEUE_CAPACITY) -> None:
        self._samples: deque[tuple[str, bytes, int]] = deque(maxlen=capacity)
        self.report = LiveReport()
        bus.raw_subscriber(topics.all, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if len(self._samples) == self._samples.maxlen:
            self.report.dropped += 1
        self._samples.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def run(self, logger: ViewLogger, duration_s: float | None) -> LiveReport:
        """Log what arrives until ``duration_s`` has passed (or forever); Ctrl-C stops it too."""
        deadline = None if duration_s is None else time.monotonic() + duration_s
        next_flush = time.monotonic() + FLUSH_INTERVAL_S
        try:
            while deadline is None or time.monotonic() < deadline:
                if not self._samples:
                    time.sleep(IDLE_WAIT_S)
                for _ in range(len(self._samples)):  # what is here now: the deadline is checked between batches
                    self._log(logger, *self._samples.popleft())
                if time.monotonic() >= next_flush:
                    logger.flush()
                    next_flush = time.monotonic() + FLUSH_INTERVAL_S
        finally:
            logger.flush()
        return self.report

    def _log(self, logger: ViewLogger, key: str, payload: bytes, received_ns: int) -> None:
        cls = message_type_of(key)
        if cls is None:
            return  # not a topic of the table (another tool's key)
        self.report.received += 1
        try:
            message = decode(payload, cls, logger.spec)
        except DecodeError as error:
            self.report.rejected[f"{key}: {error.reason}"] += 1
            return
        if logger.message(message, When(message.header.stamp_ns, log_ns=received_ns)):
            self.report.shown += 1
