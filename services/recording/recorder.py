"""The recorder's core: validates raw samples and writes them to an MCAP file from a thread of its own.

``offer`` runs in Zenoh's callback thread and only appends to a byte-bounded queue, so a slow disk
can never stall the session; a sample that finds the queue full is counted as dropped (it is a lost
message, reported as such). The writer thread decodes each sample once, only to validate it and read
its header (capture time, sequence number): what is written is the payload exactly as received.
Undecodable samples are kept out of the file and counted by key and reason.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from schemas.codec import DecodeError, decode
from schemas.messages import SCHEMA_VERSION
from schemas.robot_spec import RobotSpec
from schemas.service_info import schema_hash
from schemas.topics import message_type_of
from services.bus import message_class, sequence_gap
from services.logs import RateLimitedLog, get_logger
from services.recording.mcap_log import RecordingWriter

DEFAULT_MAX_QUEUE_BYTES = 256 * 1024 * 1024


@dataclass
class KeyStats:
    recorded: int = 0
    bytes: int = 0
    sequence_gaps: int = 0
    rejected: dict[str, int] = field(default_factory=dict)


@dataclass
class RecorderStats:
    keys: dict[str, KeyStats]
    dropped: int  # samples that found the queue full: lost
    queued: int
    queue_peak_bytes: int

    @property
    def recorded(self) -> int:
        return sum(k.recorded for k in self.keys.values())

    @property
    def sequence_gaps(self) -> int:
        return sum(k.sequence_gaps for k in self.keys.values())

    @property
    def rejected(self) -> int:
        return sum(sum(k.rejected.values()) for k in self.keys.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "recorded": self.recorded, "sequence_gaps": self.sequence_gaps, "rejected": self.rejected,
            "dropped": self.dropped, "queue_peak_bytes": self.queue_peak_bytes,
            "keys": {key: {"recorded": s.recorded, "bytes": s.bytes, "sequence_gaps": s.sequence_gaps,
                           "rejected": dict(s.rejected)} for key, s in sorted(self.keys.items())},
        }


def recording_metadata(robot: str, spec: RobotSpec, topics: list[str], recorder: str) -> dict[str, str]:
    return {
        "robot": robot, "robot_spec_name": spec.name, "robot_spec_hash": spec.hash,
        "schema_version": str(SCHEMA_VERSION), "schema_hash": schema_hash(), "topics": json.dumps(topics),
        "recorder": recorder, "started_ns": str(time.time_ns()),
    }


class Recorder:
    def __init__(self, path: str | Path, spec: RobotSpec, metadata: dict[str, str], flush_interval_s: float = 0.5,
                 max_queue_bytes: int = DEFAULT_MAX_QUEUE_BYTES) -> None:
        self.path = Path(path)
        self._spec = spec
        self._writer = RecordingWriter(self.path, metadata, flush_interval_s)
        self._flush_interval_s = flush_interval_s
        self._max_queue_bytes = max_queue_bytes
        self._queue: deque[tuple[str, str, bytes, int]] = deque()
        self._queue_bytes = 0
        self._queue_peak_bytes = 0
        self._dropped = 0
        self._cond = threading.Condition()
        self._closing = False
        self._stats_lock = threading.Lock()
        self._keys: dict[str, KeyStats] = {}
        self._last_seq: dict[tuple[str, str], int] = {}
        self._log = RateLimitedLog(get_logger("recorder"))
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    # -- Zenoh's thread -------------------------------------------------------------------------------

    def offer(self, key: str, encoding: str, payload: bytes, received_ns: int) -> None:
        """Queue one sample; never blocks beyond a short lock."""
        with self._cond:
            if self._closing:
                return
            if self._queue_bytes + len(payload) > self._max_queue_bytes:
                self._dropped += 1
                return
            self._queue.append((key, encoding, payload, received_ns))
            self._queue_bytes += len(payload)
            self._queue_peak_bytes = max(self._queue_peak_bytes, self._queue_bytes)
            self._cond.notify()

    # -- the writer thread ----------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            while True:
                with self._cond:
                    if not self._queue and not self._closing:
                        self._cond.wait(self._flush_interval_s)
                    batch = list(self._queue)
                    self._queue.clear()
                    self._queue_bytes = 0
                    done = self._closing and not batch
                for item in batch:
                    self._write(*item)
                if done:
                    return
                self._writer.maybe_flush()
        except BaseException as error:  # a full disk: stop taking samples, report it on close
            self._error = error
            with self._cond:
                self._closing = True
                self._queue.clear()

    def _write(self, key: str, encoding: str, payload: bytes, received_ns: int) -> None:
        cls = message_class(encoding) or message_type_of(key)
        if cls is None:
            self._reject(key, "unknown_type", f"no message type for encoding {encoding!r} on {key}")
            return
        known = self._writer.channel_type(key)
        if known is not None and known is not cls:
            self._reject(key, "type_mismatch", f"{cls.type_name()} on a key that carried {known.type_name()}")
            return
        try:
            header = decode(payload, cls, self._spec).header
        except DecodeError as error:
            self._reject(key, error.reason, error.detail)
            return
        self._writer.write(key, cls, payload, received_ns, header.stamp_ns, header.seq)
        stream = (key, header.producer)
        with self._stats_lock:
            stats = self._keys.setdefault(key, KeyStats())
            stats.recorded += 1
            stats.bytes += len(payload)
            gap = sequence_gap(self._last_seq.get(stream), header.seq)
            self._last_seq[stream] = header.seq
            stats.sequence_gaps += gap
        if gap:
            self._log.log((key, "gap"), logging.WARNING, "recorder.sequence_gap", topic=key, producer=header.producer,
                          missing=gap, seq=header.seq)

    def _reject(self, key: str, reason: str, detail: str) -> None:
        with self._stats_lock:
            rejected = self._keys.setdefault(key, KeyStats()).rejected
            rejected[reason] = rejected.get(reason, 0) + 1
        self._log.log((key, reason), logging.WARNING, "recorder.rejected", topic=key, reason=reason, detail=detail)

    # -- any thread -----------------------------------------------------------------------------------

    def stats(self) -> RecorderStats:
        with self._cond:
            dropped, queued, peak = self._dropped, len(self._queue), self._queue_peak_bytes
        with self._stats_lock:
            keys = {k: KeyStats(s.recorded, s.bytes, s.sequence_gaps, dict(s.rejected)) for k, s in self._keys.items()}
        return RecorderStats(keys, dropped, queued, peak)

    def close(self) -> RecorderStats:
        """Write what is queued, then the stats and the summary; the file is complete afterwards."""
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join()
        stats = self.stats()
        if self._error is not None:
            raise RuntimeError(f"recording to {self.path} failed: {self._error!r}") from self._error
        self._writer.close({"stats": json.dumps(stats.to_dict()), "stopped_ns": str(time.time_ns())})
        return stats
