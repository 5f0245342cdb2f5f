"""Executing action chunks: predict T steps, execute the first N, predict again. Or, with temporal
ensembling (ACT), predict every tick and execute the weighted average of every chunk that covers the
current tick, weights exp(-m i) with i = 0 for the oldest, which smooths the switches between chunks."""

from __future__ import annotations

from collections import deque
from typing import Callable

import numpy as np


class ActionChunker:
    def __init__(self, horizon: int, execute_steps: int, temporal_ensemble: float | None = None) -> None:
        if not 1 <= execute_steps <= horizon:
            raise ValueError(f"execute_steps must be in [1, horizon={horizon}], got {execute_steps}")
        self.horizon = horizon
        self.execute_steps = execute_steps
        self.temporal_ensemble = temporal_ensemble
        self.predictions = 0
        self._queue: deque[np.ndarray] = deque()
        self._chunks: deque[tuple[int, np.ndarray]] = deque()  # (tick it was predicted at, chunk)
        self._tick = 0

    def reset(self) -> None:
        """Forget every pending step (a new episode, or inputs that went stale)."""
        self._queue.clear()
        self._chunks.clear()
        self._tick = 0

    @property
    def needs_prediction(self) -> bool:
        return self.temporal_ensemble is not None or not self._queue

    def next(self, predict: Callable[[], np.ndarray]) -> np.ndarray:
        """This tick's action; calls ``predict`` (-> chunk [T, A]) when a new chunk is due."""
        if self.temporal_ensemble is None:
            if not self._queue:
                self._queue.extend(self._checked(predict())[: self.execute_steps])
                self.predictions += 1
            return self._queue.popleft()
        self._chunks.append((self._tick, self._checked(predict())))
        self.predictions += 1
        while self._tick - self._chunks[0][0] >= self.horizon:
            self._chunks.popleft()
        steps = np.stack([chunk[self._tick - start] for start, chunk in self._chunks])  # oldest first
        weights = np.exp(-self.temporal_ensemble * np.arange(len(steps)))
        self._tick += 1
        return (weights[:, None] * steps).sum(axis=0) / weights.sum()

    def _checked(self, chunk: np.ndarray) -> np.ndarray:
        if chunk.ndim != 2 or chunk.shape[0] != self.horizon:
            raise ValueError(f"a chunk must be [{self.horizon}, A]; got {chunk.shape}")
        return chunk
