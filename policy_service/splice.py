"""Chunks planned while others execute (asynchronous inference), transport-free and clock-free: the
caller passes the time of every call.

A chunk is placed on the time line of the observation it was predicted from: step i is due at
``capture_ns + i * period``. When it arrives the steps already due are dropped, and from then on one step
is executed per tick, so within a chunk no step is repeated or skipped. The splice with the chunk that
was executing is blended over ``blend_steps`` ticks (linearly, from the old chunk's steps at the same
ticks to the new chunk's), which bounds the joint-target step at the boundary by the gap between the two
plans divided by ``blend_steps + 1`` (fewer where the old chunk has fewer steps left: a plan that ran
out cannot be blended from). A chunk whose every step is already due, or that was planned from
an observation older than the executing chunk's, is dropped whole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.messages import TraceHop


@dataclass(frozen=True)
class PlannedChunk:
    chunk: np.ndarray  # [T, A]: step i is due at capture_ns + i * period
    capture_ns: int  # when the observation it was predicted from was captured
    trace: tuple[TraceHop, ...] = ()  # that observation's trace


@dataclass(frozen=True)
class SplicedStep:
    action: np.ndarray  # [A]
    chunk: int  # which chunk since the last reset (1, 2, ...) provides it; in a blend, the new one
    index: int  # the step of that chunk
    due_ns: int  # when that step was due
    blend: float  # the new chunk's weight: 1 outside a blend
    boundary: bool  # the first step of a newly spliced chunk
    held: bool  # the chunk ran out before the next arrived: its last step is held
    trace: tuple[TraceHop, ...]


class ChunkSplicer:
    def __init__(self, horizon: int, period_ns: int, execute_steps: int, lead_steps: int, blend_steps: int) -> None:
        """``execute_steps`` N: a chunk's successor is planned so that it takes over after about N steps;
        ``lead_steps``: it is requested at the tick that executes step N - lead_steps (the expected
        inference latency, in ticks: at least the one tick until its result is looked for);
        ``blend_steps``: ticks over which a splice is blended."""
        if not 1 <= execute_steps <= horizon:
            raise ValueError(f"execute_steps must be in [1, horizon={horizon}], got {execute_steps}")
        if not 1 <= lead_steps <= execute_steps:
            raise ValueError(f"lead_steps must be in [1, execute_steps={execute_steps}], got {lead_steps}")
        if not 0 <= blend_steps < horizon:
            raise ValueError(f"blend_steps must be in [0, horizon={horizon}), got {blend_steps}")
        if period_ns <= 0:
            raise ValueError(f"the tick period must be positive, got {period_ns} ns")
        self.horizon, self.period_ns = horizon, period_ns
        self.execute_steps, self.lead_steps, self.blend_steps = execute_steps, lead_steps, blend_steps
        self.counts = {"chunks": 0, "dropped_late": 0, "dropped_stale": 0, "steps_dropped": 0, "held_ticks": 0}
        self.reset()

    def reset(self) -> None:
        """Forget every chunk (a new episode, or inputs that went stale); the counts stay."""
        self._active: PlannedChunk | None = None
        self._cursor = 0  # the active chunk's next step
        self._previous: PlannedChunk | None = None  # the chunk being blended out
        self._previous_cursor = 0
        self._blend_length = 0  # ticks the current splice is blended over
        self._blend_done = 0
        self._chunk_number = 0
        self._fresh = False  # the active chunk has not given a step yet

    @property
    def active(self) -> bool:
        """Whether a chunk is executing."""
        return self._active is not None

    @property
    def wants_prediction(self) -> bool:
        """Whether the next chunk should be planned now: nothing executes, or the step just executed is
        ``lead_steps`` short of the executing chunk's N-th."""
        return self._active is None or self._cursor > self.execute_steps - self.lead_steps

    def due_index(self, capture_ns: int, now_ns: int) -> int:
        """The step of a chunk captured at ``capture_ns`` that is due at ``now_ns``."""
        return max(0, (now_ns - capture_ns) // self.period_ns)

    def offer(self, planned: PlannedChunk, now_ns: int) -> bool:
        """Splice in a chunk that arrived at ``now_ns``; False when it is dropped (too late or stale)."""
        if planned.chunk.ndim != 2 or planned.chunk.shape[0] != self.horizon:
            raise ValueError(f"a chunk must be [{self.horizon}, A]; got {planned.chunk.shape}")
        if self._active is not None and planned.capture_ns < self._active.capture_ns:
            self.counts["dropped_stale"] += 1
            return False
        first = self.due_index(planned.capture_ns, now_ns)
        if first >= self.horizon:
            self.counts["dropped_late"] += 1
            return False
        self.counts["chunks"] += 1
        self.counts["steps_dropped"] += first
        self._previous = None
        if self._active is not None:
            self._blend_length = min(self.blend_steps, self.horizon - self._cursor)
            if self._blend_length:
                self._previous, self._previous_cursor, self._blend_done = self._active, self._cursor, 0
        self._active, self._cursor = planned, first
        self._chunk_number += 1
        self._fresh = True
        return True

    def next(self) -> SplicedStep | None:
        """This tick's step; None before the first chunk."""
        active = self._active
        if active is None:
            return None
        held = self._cursor >= self.horizon
        if held:  # the successor is late: hold the last target rather than run off the plan's end
            self.counts["held_ticks"] += 1
        index = min(self._cursor, self.horizon - 1)
        action = active.chunk[index]
        weight = 1.0
        if self._previous is not None:
            weight = (self._blend_done + 1) / (self._blend_length + 1)
            action = (1.0 - weight) * self._previous.chunk[self._previous_cursor] + weight * action
            self._previous_cursor += 1
            self._blend_done += 1
            if self._blend_done == self._blend_length:
                self._previous = None
        step = SplicedStep(action=action, chunk=self._chunk_number, index=index,
                           due_ns=active.capture_ns + index * self.period_ns, blend=weight, boundary=self._fresh,
                           held=held, trace=active.trace)
        self._fresh = False
        self._cursor += 0 if held else 1
        return step
