"""``chorus foxglove``: the live stack served to Foxglove over its WebSocket protocol (foxglove-sdk), for
those who prefer it to Rerun: the same messages as ``chorus export foxglove`` writes (camera images,
calibrations, the robot's frame transforms, every other message as JSON), as they arrive.

Zenoh's callback thread only appends the raw sample to a bounded queue (a slow server must never stall
the session, DESIGN §9); ``run`` decodes, converts and logs on the caller's thread, dropping the oldest
samples (counted) when it falls behind. A topic's channels are opened on its first message; after that
a topic nobody in Foxglove subscribes to is not converted at all.
"""

from __future__ import annotations

import json
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import foxglove
import zenoh

from schemas.codec import DecodeError, decode
from schemas.topics import Topics, message_type_of
from services.bus import Bus
from services.recording.foxglove import FoxgloveConverter, FoxgloveMessage

DEFAULT_PORT = 8765  # Foxglove's own default for a WebSocket connection
QUEUE_CAPACITY = 1000
IDLE_WAIT_S = 0.01


@dataclass
class BridgeReport:
    received: int = 0
    logged: Counter[str] = field(default_factory=Counter)  # Foxglove topic -> messages logged
    unwatched: int = 0  # messages not converted: nobody subscribed to what they become
    dropped: int = 0  # the bridge fell behind and lost these
    rejected: Counter[str] = field(default_factory=Counter)  # "key: reason" -> count


class FoxgloveBridge:
    def __init__(self, bus: Bus, topics: Topics, converter: FoxgloveConverter, host: str = "127.0.0.1",
                 port: int = DEFAULT_PORT, capacity: int = QUEUE_CAPACITY) -> None:
        """Starts the server (raises if it cannot bind) and subscribes to every topic of the robot."""
        self._converter = converter
        self._context = foxglove.Context()  # this bridge's channels and server only, not the SDK's global one
        self.server = foxglove.start_server(name="chorus", host=host, port=port, context=self._context)
        self._channels: dict[str, foxglove.Channel] = {}
        self._outputs: dict[str, list[str]] = {}  # bus key -> the Foxglove topics its messages become
        self._samples: deque[tuple[str, bytes, int]] = deque(maxlen=capacity)
        self.report = BridgeReport()
        bus.raw_subscriber(topics.all, self._on_sample)

    @property
    def url(self) -> str:
        """What Foxglove's "Open connection" dialog takes."""
        return f"ws://localhost:{self.server.port}"

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if len(self._samples) == self._samples.maxlen:
            self.report.dropped += 1
        self._samples.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def run(self, duration_s: float | None) -> BridgeReport:
        """Serve what arrives until ``duration_s`` has passed (or forever; Ctrl-C stops it too)."""
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while deadline is None or time.monotonic() < deadline:
            if not self._samples:
                time.sleep(IDLE_WAIT_S)
            for _ in range(len(self._samples)):
                self._serve(*self._samples.popleft())
        return self.report

    def close(self) -> None:
        self.server.stop()

    def _serve(self, key: str, payload: bytes, received_ns: int) -> None:
        cls = message_type_of(key)
        if cls is None:
            return  # not a topic of the table (another tool's key)
        self.report.received += 1
        outputs = self._outputs.get(key)
        if outputs is not None and not any(self._channels[topic].has_sinks() for topic in outputs):
            self.report.unwatched += 1
            return
        try:
            message = decode(payload, cls)
        except DecodeError as error:
            self.report.rejected[f"{key}: {error.reason}"] += 1
            return
        converted_all = self._converter.convert(key, message)
        for converted in converted_all:
            self._channel(converted).log(json.dumps(converted.body).encode(), log_time=received_ns)
            self.report.logged[converted.topic] += 1
        self._outputs[key] = [converted.topic for converted in converted_all]

    def _channel(self, converted: FoxgloveMessage) -> foxglove.Channel:
        channel = self._channels.get(converted.topic)
        if channel is None:
            schema = foxglove.Schema(name=converted.schema_name, encoding="jsonschema",
                                     data=json.dumps(converted.schema).encode())
            channel = foxglove.Channel(converted.topic, schema=schema, message_encoding="json", context=self._context)
            self._channels[converted.topic] = channel
        return channel
