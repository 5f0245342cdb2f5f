"""The service shells: ``recorder`` (raw MCAP) and ``episode_recorder`` (an episode dataset, live).

Both keep their work off Zenoh's callback thread: the recorder's core queues raw samples for its own
writer thread; the episode recorder's subscribers buffer decoded messages that its loop drains into the
assembler, which writes steps to disk.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, field_validator

from schemas.messages import BaseVelocity, CameraFrame, PolicyCommand, RobotState, TaskEvent, UpperBodyTargets
from schemas.topics import ROOT, Topics
from services.bus import zenoh_reason
from services.logs import log_event
from services.rate_loop import Tick
from services.recording.assembler import EpisodeAssembler
from services.recording.episodes import DatasetWriter
from services.recording.recorder import Recorder, RecorderStats, recording_metadata
from services.service import Service


def resolve_key(key: str, topics: Topics) -> str:
    """Keys not starting with ``chorus/`` are relative to ``chorus/<robot>/``."""
    return key if key.startswith(f"{ROOT}/") else f"{topics.prefix}/{key}"


class RecorderParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    output: str = Field(description="MCAP file to create; '{time}' becomes the start time (YYYYmmdd-HHMMSS)")
    topics: list[str] = Field(default=["**"], min_length=1,
                              description="key expressions, relative to chorus/<robot>/ unless they start with chorus/")
    duration_s: float | None = Field(default=None, gt=0, description="stop after this long")
    flush_interval_s: float = Field(default=0.5, gt=0, le=10, description="at most this much is lost to a crash")

    @field_validator("topics")
    @classmethod
    def _key_expressions(cls, topics: list[str]) -> list[str]:
        for topic in topics:
            try:
                zenoh.KeyExpr(topic)
            except Exception as error:  # zenoh raises ZError
                raise ValueError(f"{topic!r} is not a valid key expression: {zenoh_reason(error)}") from None
        return topics


class RecorderService(Service):
    kind = "recorder"
    Params = RecorderParams
    default_rates = {"loop": 10.0}

    def setup(self) -> None:
        self.keys = [resolve_key(t, self.topics) for t in self.params.topics]
        self.output = Path(self.params.output.replace("{time}", time.strftime("%Y%m%d-%H%M%S")))
        self.output.parent.mkdir(parents=True, exist_ok=True)  # a fresh checkout has no .chorus/ yet
        metadata = recording_metadata(self.context.robot, self.spec, self.keys, self.name)
        self.recorder = Recorder(self.output, self.spec, metadata, self.params.flush_interval_s)
        self.final: RecorderStats | None = None
        self._subscribers = [self.bus.raw_subscriber(key, self._on_sample) for key in self.keys]
        self._started = time.monotonic()
        log_event(self.log, logging.INFO, "recorder.recording", output=str(self.output), topics=",".join(self.keys))

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self.recorder.offer(str(sample.key_expr), str(sample.encoding), sample.payload.to_bytes(), time.time_ns())

    def step(self, tick: Tick) -> None:
        if self.params.duration_s is not None and time.monotonic() - self._started >= self.params.duration_s:
            self.request_stop()

    def teardown(self) -> None:
        if not hasattr(self, "recorder"):
            return  # setup failed before the file existed
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self.final = self.recorder.close()
        log_event(self.log, logging.INFO, "recorder.closed", output=str(self.output), recorded=self.final.recorded,
                  sequence_gaps=self.final.sequence_gaps, rejected=self.final.rejected, dropped=self.final.dropped)

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        if not hasattr(self, "recorder"):
            return {}  # asked before setup finished
        stats = self.recorder.stats()
        out: dict[str, float | int | str | bool] = {
            "output": str(self.output), "recorded": stats.recorded, "sequence_gaps": stats.sequence_gaps,
            "rejected": stats.rejected, "dropped": stats.dropped, "queued": stats.queued,
            "queue_peak_bytes": stats.queue_peak_bytes,
        }
        for key, key_stats in stats.keys.items():
            out[f"recorded:{key}"] = key_stats.recorded
            out[f"gaps:{key}"] = key_stats.sequence_gaps
        return out


class EpisodeRecorderParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    output: str = Field(description="dataset directory (created, or appended to)")
    policy_rate_hz: float = Field(default=20.0, gt=0, le=1000, description="steps per second of the episodes")
    cameras: list[str] | None = Field(default=None, description="cameras to keep (default: every camera of the spec)")
    action_source: Literal["cmd/upper", "policy"] = "cmd/upper"
    task: str | None = Field(default=None, description="task label overriding the TaskEvents'")
    strategy: str | None = Field(default=None, description="operator strategy, unless episode_start says one")
    reorder_s: float = Field(default=0.25, ge=0, le=5, description="capture-time reordering window")
    depth: int = Field(default=2000, ge=10, description="messages buffered per subscription between loop ticks")
    keep: Literal["all", "successful"] = Field(default="all", description="which finished episodes to commit")


class EpisodeRecorderService(Service):
    kind = "episode_recorder"
    Params = EpisodeRecorderParams
    default_rates = {"loop": 50.0}

    def setup(self) -> None:
        params = self.params
        cameras = params.cameras if params.cameras is not None else [c.name for c in self.spec.cameras]
        self.dataset = DatasetWriter(params.output, self.spec)
        for name in self.dataset.removed_partials:
            log_event(self.log, logging.WARNING, "episode.removed_interrupted", episode=name)
        self.assembler = EpisodeAssembler(self.dataset, params.policy_rate_hz, cameras, params.action_source,
                                          task=params.task, strategy=params.strategy, reorder_s=params.reorder_s,
                                          source={"recorder": self.name}, successful_only=params.keep == "successful")
        t, depth = self.topics, params.depth
        streams = [(t.state, RobotState), (f"{t.prefix}/camera/*", CameraFrame), (t.task_events, TaskEvent)]
        if params.action_source == "cmd/upper":
            streams += [(t.cmd_upper, UpperBodyTargets), (t.cmd_base_velocity, BaseVelocity)]
        else:
            streams.append((f"{t.prefix}/policy/*/*/command", PolicyCommand))
        self.subscriptions = [self.bus.subscriber(key, cls, spec=self.spec, depth=depth) for key, cls in streams]

    def step(self, tick: Tick) -> None:
        received = [r for subscription in self.subscriptions for r in subscription.drain()]
        for item in received:
            self.assembler.add(item.message)

    def teardown(self) -> None:
        if hasattr(self, "assembler"):
            self.step(Tick(0, 0, 0))
            self.assembler.finish()  # an episode still open has no end: it is dropped

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        if not hasattr(self, "assembler"):
            return {}
        report = self.assembler.report
        return {"output": str(self.dataset.root), "episodes_committed": len(report.committed),
                "episodes_dropped": len(report.dropped), "current_episode_steps": self.assembler.episode_steps,
                "buffer_overflows": sum(s.dropped for s in self.subscriptions)}
