"""Turns time-stamped bus messages into episodes of fixed-rate steps, the same way live (the episode
recorder service) and offline (``chorus data build`` from an MCAP).

Time is capture time (``header.stamp_ns``), never arrival order or a frame index. Messages pass
through a short reorder buffer so that a camera frame arriving after a later-stamped state still
counts at its own time. The policy ticks of an episode are t0 + k/rate, t0 the first moment (at or
after the episode's start) at which every required stream has a sample; each tick takes the latest
sample of every stream at or before it, and records that sample's capture time beside it. Episodes are
delimited by TaskEvents (episode_start / episode_end; stage, success and failure are kept as events),
or, for a recording without any, the whole input is one episode.

Arrays of a step:
- ``observation.state`` [29] float32: the upper-body joint positions (spec order), from RobotState
- ``observation.imu.{orientation,angular_velocity,linear_acceleration}`` float32
- ``observation.ground_truth.{base_pose,base_velocity}`` float32, simulation only, when present
- ``observation.images.<camera>`` the image as sent (rgb8 uint8 HxWx3, depth float32 m or uint16 mm)
- ``action`` [29] float32: UpperBodyTargets (or PolicyCommand.upper_body)
- ``action.base`` [4] float32: vx, vy, yaw_rate, move (stand, 0 0 0 0, before the first command)
- ``capture_ns.<stream>`` int64: capture time of the sample used (-1: none yet)
"""

from __future__ import annotations

import heapq
import itertools
import logging
from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np

from schemas.messages import (BaseCommand, BaseVelocity, CameraFrame, Message, PolicyCommand, RobotState, TaskEvent,
                              UpperBodyTargets)
from schemas.robot_spec import RobotSpec
from services.logs import get_logger, log_event
from services.recording.episodes import DatasetWriter, EpisodeEvent, EpisodeWriter, Strategy

ActionSource = Literal["cmd/upper", "policy"]
BASE_FIELDS = ("vx", "vy", "yaw_rate", "move")
STATE, ACTION, BASE = "state", "action", "action.base"
log = get_logger("recording.assembler")


def camera_stream(name: str) -> str:
    return f"camera.{name}"


def state_arrays(state: RobotState, spec: RobotSpec) -> dict[str, np.ndarray]:
    imu = state.imu
    arrays = {
        "observation.state": state.position[spec.upper_body_indices].astype(np.float32),
        "observation.imu.orientation": imu.orientation.astype(np.float32),
        "observation.imu.angular_velocity": imu.angular_velocity.astype(np.float32),
        "observation.imu.linear_acceleration": imu.linear_acceleration.astype(np.float32),
    }
    truth = state.ground_truth
    if truth is not None:
        pose = truth.world_T_base
        arrays["observation.ground_truth.base_pose"] = np.concatenate([pose.position, pose.orientation]).astype(np.float32)
        arrays["observation.ground_truth.base_velocity"] = np.concatenate(
            [truth.linear_velocity, truth.angular_velocity]).astype(np.float32)
    return arrays


def base_array(command: BaseCommand) -> np.ndarray:
    return np.array([command.vx, command.vy, command.yaw_rate, float(command.move)], dtype=np.float32)


STAND = np.zeros(4, dtype=np.float32)


@dataclass
class AssemblyReport:
    committed: list[int] = field(default_factory=list)  # dataset episode indices
    dropped: list[str] = field(default_factory=list)  # why each dropped episode was dropped
    ignored_messages: int = 0
    late_messages: int = 0  # older than the stream's latest sample when released: beyond the reorder window


MAX_GAP_NS = 600 * 10**9  # no episode has ten minutes without a single sample


class EpisodeAssembler:
    def __init__(self, dataset: DatasetWriter, rate_hz: float, cameras: Sequence[str],
                 action_source: ActionSource = "cmd/upper", task: str | None = None, strategy: Strategy = None,
                 whole_input: bool = False, reorder_s: float = 0.25,
                 source: dict[str, str | int | float | bool | None] | None = None,
                 successful_only: bool = False) -> None:
        """``successful_only`` drops every episode that did not end in success (demonstrations)."""
        if not rate_hz > 0:
            raise ValueError(f"rate must be positive, got {rate_hz}")
        if whole_input and not task:
            raise ValueError("a task name is needed when the whole input is one episode (no TaskEvents)")
        self.dataset = dataset
        self.spec = dataset.spec
        self.rate_hz = rate_hz
        self.period_ns = int(round(1e9 / rate_hz))
        self.cameras = list(cameras)
        self.action_source = action_source
        self.task = task
        self.strategy = strategy
        self.whole_input = whole_input
        self.reorder_ns = int(reorder_s * 1e9)
        self.source = source or {}
        self.successful_only = successful_only
        self.required = [STATE, *map(camera_stream, self.cameras), ACTION]
        self.report = AssemblyReport()
        self._heap: list[tuple[int, int, str, object]] = []
        self._order = itertools.count()
        self._newest_ns: int | None = None
        self._latest: dict[str, tuple[int, dict[str, np.ndarray]]] = {}
        self._episode: EpisodeWriter | None = None
        self._episode_name = ""
        self._success: bool | None = None
        self._next_tick: int | None = None
        self._last_stamp: int | None = None

    @property
    def episode_steps(self) -> int:
        return self._episode.num_steps if self._episode else 0

    # -- input ----------------------------------------------------------------------------------------

    def add(self, message: Message) -> None:
        """Take one decoded message; what it is follows from its type (and a camera frame's name)."""
        item = self._item(message)
        if item is None:
            self.report.ignored_messages += 1
            return
        stream, payload = item
        stamp = message.header.stamp_ns
        heapq.heappush(self._heap, (stamp, next(self._order), stream, payload))
        self._newest_ns = stamp if self._newest_ns is None else max(self._newest_ns, stamp)
        while self._heap and self._heap[0][0] <= self._newest_ns - self.reorder_ns:
            self._pop()

    def finish(self) -> AssemblyReport:
        """End of input: release everything; the whole-input episode is committed, an episode without
        its episode_end is dropped."""
        while self._heap:
            self._pop()
        if self._episode is not None:
            if self.whole_input:
                if self._next_tick is not None and self._last_stamp is not None:
                    self._emit_ticks_until(self._last_stamp + 1)
                self._commit()
            else:
                self._drop(f"{self._episode_name} has no episode_end before the input ended")
        return self.report

    def _item(self, message: Message) -> tuple[str, object] | None:
        if isinstance(message, TaskEvent):
            return "event", message
        if isinstance(message, RobotState):
            return STATE, state_arrays(message, self.spec)
        if isinstance(message, CameraFrame):
            if message.camera not in self.cameras:
                return None
            return camera_stream(message.camera), {f"observation.images.{message.camera}": message.image}
        if self.action_source == "cmd/upper":
            if isinstance(message, UpperBodyTargets):
                return ACTION, {"action": message.position.astype(np.float32)}
            if isinstance(message, BaseVelocity):
                return BASE, {"action.base": base_array(message.command)}
        elif isinstance(message, PolicyCommand):
            arrays = {"action": message.upper_body.astype(np.float32)}
            if message.base is not None:
                arrays["action.base"] = base_array(message.base)
            return ACTION, arrays
        return None

    # -- in capture-time order ------------------------------------------------------------------------

    def _pop(self) -> None:
        stamp, _, stream, payload = heapq.heappop(self._heap)
        self._emit_ticks_until(stamp)
        self._last_stamp = stamp if self._last_stamp is None else max(self._last_stamp, stamp)
        if stream == "event":
            self._on_event(stamp, payload)
            return
        latest = self._latest.get(stream)
        if latest is not None and stamp < latest[0]:
            self.report.late_messages += 1  # a newer sample is in use already: this one can no longer count
            return
        if stream == ACTION and "action.base" in payload:  # a PolicyCommand carries both
            self._latest[BASE] = (stamp, {"action.base": payload["action.base"]})
            payload = {"action": payload["action"]}
        self._latest[stream] = (stamp, payload)
        if self._episode is None and self.whole_input:
            self._begin(self.task, self.strategy, stamp, "the recording")
        self._maybe_start_ticks(stamp)

    def _maybe_start_ticks(self, stamp: int) -> None:
        if self._episode is not None and self._next_tick is None and all(s in self._latest for s in self.required):
            self._next_tick = stamp

    def _emit_ticks_until(self, stamp: int) -> None:
        """Every tick strictly before ``stamp``: all samples at or before those ticks are in."""
        if self._episode is not None and self._next_tick is not None and stamp - self._next_tick > MAX_GAP_NS:
            # Streams stamped by different clocks (sim time beside wall time) would otherwise fill the
            # disk with the ticks in between.
            self._drop(f"{self._episode_name}: capture times jump {(stamp - self._next_tick) / 1e9:.3g} s ahead "
                       f"(streams stamped by different clocks?)")
            return
        while self._episode is not None and self._next_tick is not None and self._next_tick < stamp:
            self._emit(self._next_tick)
            self._next_tick += self.period_ns

    def _emit(self, tick: int) -> None:
        arrays: dict[str, np.ndarray] = {}
        for stream in (*self.required, BASE):
            sample = self._latest.get(stream)
            if sample is None:  # only the base command is optional: stand until the first one
                arrays["action.base"] = STAND
                arrays[f"capture_ns.{stream}"] = np.int64(-1)
                continue
            arrays.update(sample[1])
            arrays[f"capture_ns.{stream}"] = np.int64(sample[0])
        self._episode.append(tick, arrays)

    def _on_event(self, stamp: int, event: TaskEvent) -> None:
        record = EpisodeEvent(stamp_ns=stamp, kind=event.kind, stage=event.stage, success=event.success,
                              detail=dict(event.detail))
        if event.kind == "episode_start" and not self.whole_input:
            if self._episode is not None:
                self._drop(f"{self._episode_name} was interrupted by the start of episode {event.episode}")
            strategy = self.strategy if self.strategy is not None else event.strategy
            self._begin(self.task or event.task, strategy, stamp, f"episode {event.episode} of {event.task}",
                        source_episode=event.episode)
            self._episode.add_event(record)
            return
        if self._episode is None:
            return  # events between episodes belong to none
        self._episode.add_event(record)
        if event.kind in ("success", "failure"):
            self._success = event.kind == "success"
        elif event.kind == "episode_end" and not self.whole_input:
            if event.success is not None:
                self._success = event.success
            self._commit()

    def _begin(self, task: str, strategy: Strategy, stamp: int, name: str, source_episode: int | None = None) -> None:
        source = {**self.source, "source_episode": source_episode} if source_episode is not None else dict(self.source)
        self._episode = self.dataset.begin_episode(task, self.rate_hz, strategy, source)
        self._episode_name = name
        self._success = None
        self._next_tick = None
        self._maybe_start_ticks(stamp)

    def _commit(self) -> None:
        episode, self._episode = self._episode, None
        if not episode.num_steps:
            missing = [s for s in self.required if s not in self._latest]
            episode.abort()
            self._dropped(f"{self._episode_name} has no steps: no {', '.join(missing) or 'tick'} before its end")
            return
        if self.successful_only and self._success is not True:
            episode.abort()
            self._dropped(f"{self._episode_name} did not succeed (success={self._success}) and only successful "
                          "episodes are kept")
            return
        episode.commit(self._success)
        self.report.committed.append(episode.index)
        log_event(log, logging.INFO, "episode.committed", index=episode.index, steps=episode.num_steps,
                  success=self._success, source=self._episode_name)

    def _drop(self, reason: str) -> None:
        self._episode.abort()
        self._episode = None
        self._dropped(reason)

    def _dropped(self, reason: str) -> None:
        self.report.dropped.append(reason)
        log_event(log, logging.WARNING, "episode.dropped", reason=reason)
