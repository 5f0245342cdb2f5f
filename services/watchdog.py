"""The command watchdog of DESIGN §6, transport-free: an input stream is stale when nothing has arrived
or its newest message is older than the timeout (200 ms by default). The whole-body controller watches
its active source with it, the simulator its base-velocity commands; the caller measures the age (sim
time in lockstep, wall time otherwise) and logs the events.

It has no grace and no hysteresis, on purpose. A grace before tripping would follow a command older than
the 200 ms the rule allows; asking for several fresh commands before following again would not trip
less, only hold longer each time, which is the stutter itself. A loaded machine is kept from tripping by
scheduling instead: control services run at a higher priority than tools (services.priority)."""

from __future__ import annotations

from typing import Literal

WatchdogEvent = Literal["watchdog.tripped", "watchdog.recovered"]


class Watchdog:
    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        # Stale until the first input: a stream that has not started yet is not a trip.
        self.stale = True
        self.trips = 0

    def update(self, age_s: float) -> WatchdogEvent | None:
        """Judge this tick's newest input by its age (infinite when none has arrived); the event, once,
        when the verdict changes, and None while it holds."""
        stale = age_s > self.timeout_s
        if stale == self.stale:
            return None
        self.stale = stale
        if stale:
            self.trips += 1
            return "watchdog.tripped"
        return "watchdog.recovered"
