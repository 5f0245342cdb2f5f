"""When a row happened, on each of the view's timelines."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr

from view.entities import CAPTURE_TIME, LOG_TIME, SIM_TIME, STEP

# Stamps from the simulator count from 0; wall-clock stamps count from 1970. 10^17 ns is three years.
WALL_CLOCK_NS = 10**17


def stamp_timeline(stamp_ns: int) -> str:
    """The timeline of a capture stamp: sim time, or the wall clock of a real robot or a real-time service."""
    return CAPTURE_TIME if stamp_ns >= WALL_CLOCK_NS else SIM_TIME


@dataclass(frozen=True)
class When:
    stamp_ns: int  # header.stamp_ns, or a dataset step's timestamp_ns
    log_ns: int | None = None  # arrival at the view or at the recorder, wall clock
    step: int | None = None

    def timelines(self) -> tuple[str, ...]:
        names = [stamp_timeline(self.stamp_ns)]
        if self.log_ns is not None:
            names.append(LOG_TIME)
        if self.step is not None:
            names.append(STEP)
        return tuple(names)

    def set_on(self, rec: rr.RecordingStream) -> None:
        """Make this the time of the next ``rec.log`` calls (and only this: other timelines are cleared)."""
        rec.reset_time()
        timeline = stamp_timeline(self.stamp_ns)
        if timeline == SIM_TIME:
            rec.set_time(SIM_TIME, duration=np.timedelta64(self.stamp_ns, "ns"))
        else:
            rec.set_time(CAPTURE_TIME, timestamp=np.datetime64(self.stamp_ns, "ns"))
        if self.log_ns is not None:
            rec.set_time(LOG_TIME, timestamp=np.datetime64(self.log_ns, "ns"))
        if self.step is not None:
            rec.set_time(STEP, sequence=self.step)


def time_columns(rows: list[When]) -> list[rr.TimeColumn]:
    """Index columns of rows that share one set of timelines."""
    first = rows[0]
    columns = []
    stamps = np.array([r.stamp_ns for r in rows], dtype=np.int64)
    if stamp_timeline(first.stamp_ns) == SIM_TIME:
        columns.append(rr.TimeColumn(SIM_TIME, duration=stamps.astype("timedelta64[ns]")))
    else:
        columns.append(rr.TimeColumn(CAPTURE_TIME, timestamp=stamps.astype("datetime64[ns]")))
    if first.log_ns is not None:
        columns.append(rr.TimeColumn(LOG_TIME, timestamp=np.array([r.log_ns for r in rows], dtype="datetime64[ns]")))
    if first.step is not None:
        columns.append(rr.TimeColumn(STEP, sequence=np.array([r.step for r in rows], dtype=np.int64)))
    return columns
