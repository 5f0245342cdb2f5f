"""Where a chunk is predicted while the current one executes: on a worker thread (real time), or, in
lockstep, in the tick but released only after a fixed sim-time latency, so that an episode is the same
bit for bit however long the prediction really took. Both answer ``submit``, ``take`` and ``reset``; a
result submitted before a ``reset`` is never taken."""

from __future__ import annotations

import threading
from typing import Callable

import numpy as np

from policy_service.splice import PlannedChunk
from schemas.messages import TraceHop

Predict = Callable[[dict[str, np.ndarray]], np.ndarray]


class InferenceWorker:
    """One prediction at a time on a thread of its own. An error of the prediction is raised by the
    next ``take``, in the caller's thread."""

    def __init__(self, predict: Predict, name: str = "policy-inference") -> None:
        self._predict = predict
        self._condition = threading.Condition()
        self._request: tuple[int, dict[str, np.ndarray], int, tuple[TraceHop, ...]] | None = None
        self._result: tuple[int, PlannedChunk] | None = None
        self._error: BaseException | None = None
        self._generation = 0
        self._busy = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        """A prediction is in flight, or its result has not been taken."""
        with self._condition:
            return self._busy

    def submit(self, inputs: dict[str, np.ndarray], capture_ns: int, trace: tuple[TraceHop, ...] = (),
               now_ns: int = 0) -> None:
        with self._condition:
            if self._busy:
                raise RuntimeError("a prediction is already in flight")
            self._request = (self._generation, inputs, capture_ns, trace)
            self._busy = True
            self._condition.notify_all()

    def take(self, now_ns: int = 0) -> PlannedChunk | None:
        """The finished prediction, once; None while it runs or when none was submitted."""
        with self._condition:
            if self._error is not None:
                error, self._error = self._error, None
                raise error
            if self._result is None:
                return None
            generation, planned = self._result
            self._result = None
            self._busy = False
            return planned if generation == self._generation else None

    def reset(self) -> None:
        """Whatever is in flight now will be discarded."""
        with self._condition:
            self._generation += 1
            if self._result is not None:
                self._result = None
                self._busy = False

    def close(self, timeout_s: float = 5.0) -> None:
        with self._condition:
            self._closed = True
            self._condition.notify_all()
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            with self._condition:
                while self._request is None and not self._closed:
                    self._condition.wait()
                if self._closed:
                    return
                generation, inputs, capture_ns, trace = self._request
                self._request = None
            try:
                planned = PlannedChunk(self._predict(inputs), capture_ns, trace)
            except Exception as error:  # noqa: BLE001 - handed to the caller's thread by take()
                with self._condition:
                    self._error, self._busy = error, False
                continue
            with self._condition:
                if generation == self._generation:
                    self._result = (generation, planned)
                else:  # reset while it ran: nobody wants it
                    self._busy = False


class DeferredInference:
    """Lockstep's asynchronous inference: the prediction runs at ``submit`` and its chunk is released
    to the first ``take`` at or after ``latency_ns`` of sim time, as if it had taken that long."""

    def __init__(self, predict: Predict, latency_ns: int) -> None:
        if latency_ns < 0:
            raise ValueError(f"the simulated inference latency must be >= 0, got {latency_ns} ns")
        self._predict = predict
        self.latency_ns = latency_ns
        self._pending: tuple[int, PlannedChunk] | None = None  # (ready at, chunk)

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def submit(self, inputs: dict[str, np.ndarray], capture_ns: int, trace: tuple[TraceHop, ...] = (),
               now_ns: int = 0) -> None:
        if self._pending is not None:
            raise RuntimeError("a prediction is already in flight")
        self._pending = (now_ns + self.latency_ns, PlannedChunk(self._predict(inputs), capture_ns, trace))

    def take(self, now_ns: int = 0) -> PlannedChunk | None:
        if self._pending is None or now_ns < self._pending[0]:
            return None
        planned, self._pending = self._pending[1], None
        return planned

    def reset(self) -> None:
        self._pending = None

    def close(self, timeout_s: float = 5.0) -> None:
        self._pending = None
