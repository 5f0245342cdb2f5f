"""A drift-free fixed-rate loop: tick k is due at start + k·period, whatever the previous ticks took.

When the loop falls more than a whole period behind it skips the grid points it missed (counted) rather
than running a burst of late ticks, which would feed a robot stale commands in quick succession.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

from schemas.service_info import LoopStats


@dataclass(frozen=True)
class Tick:
    index: int  # grid index: skipped ticks leave gaps
    due_ns: int  # monotonic time the tick was due
    woke_ns: int  # monotonic time it actually started


class RateLoop:
    def __init__(self, rate_hz: float, clock_ns: Callable[[], int] = time.monotonic_ns, window: int = 1000) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate must be positive, got {rate_hz}")
        self.rate_hz = rate_hz
        self.period_ns = int(round(1e9 / rate_hz))
        self._clock_ns = clock_ns
        self._lateness_ns: deque[int] = deque(maxlen=window)
        self._work_ns: deque[int] = deque(maxlen=window)
        self._starts_ns: deque[int] = deque(maxlen=window)
        self._lock = threading.Lock()
        self.ticks = 0
        self.overruns = 0
        self.missed_ticks = 0

    def run(self, step: Callable[[Tick], None], stop: threading.Event, max_ticks: int | None = None) -> None:
        start = self._clock_ns()
        index = 0
        while not stop.is_set() and (max_ticks is None or self.ticks < max_ticks):
            due = start + index * self.period_ns
            now = self._clock_ns()
            if due > now and stop.wait((due - now) / 1e9):
                break
            woke = self._clock_ns()
            step(Tick(index, due, woke))
            done = self._clock_ns()
            work = done - woke
            with self._lock:
                self.ticks += 1
                self._lateness_ns.append(woke - due)
                self._work_ns.append(work)
                self._starts_ns.append(woke)
                if work > self.period_ns:
                    self.overruns += 1
            index += 1
            behind = (done - (start + index * self.period_ns)) // self.period_ns
            if behind >= 1:
                with self._lock:
                    self.missed_ticks += behind
                index += behind

    def stats(self) -> LoopStats:
        with self._lock:
            lateness = np.array(self._lateness_ns, dtype=np.float64)
            work = np.array(self._work_ns, dtype=np.float64)
            starts = np.array(self._starts_ns, dtype=np.float64)
            ticks, overruns, missed = self.ticks, self.overruns, self.missed_ticks
        measured = (len(starts) - 1) / ((starts[-1] - starts[0]) / 1e9) if len(starts) > 1 else 0.0
        return LoopStats(
            target_hz=self.rate_hz,
            ticks=ticks,
            measured_hz=measured,
            period_error_mean_us=float(lateness.mean() / 1e3) if lateness.size else 0.0,
            period_error_p99_us=float(np.percentile(lateness, 99) / 1e3) if lateness.size else 0.0,
            overruns=overruns,
            missed_ticks=missed,
            work_mean_us=float(work.mean() / 1e3) if work.size else 0.0,
            work_max_us=float(work.max() / 1e3) if work.size else 0.0,
        )
