"""Lockstep (DESIGN §5a): the simulator is the clock.

Before control tick k the simulator publishes its state and ``clock`` (k, sim time). A service in the loop
steps on it and publishes its outputs, then ``clock/done/<name>`` listing the sequence numbers of what it
published. Zenoh does not promise an order between different keys, so nobody trusts arrival order: the
simulator waits until it holds the outputs every TickDone announced before it applies them, and each
clock announces what the simulator published for that tick and what the services published at the
previous one, so a service likewise waits until it holds the inputs it consumes. A service at rate r acts
on every (control rate / r)-th tick, on everything announced since its last step: without that, a camera
rendered on another phase of the period would reach it early or late as the machine's load decides, and
two runs of one episode would part.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

from schemas.messages import Clock, TickDone
from schemas.topics import SERVICES, Topics, parse_service_token
from services.bus import Bus
from services.rate_loop import Tick


class LockstepTimeout(RuntimeError):
    pass


def await_outputs(bus: Bus, expect: dict[str, dict[str, int]], timeout_s: float, tick: int) -> None:
    """Wait until this bus's subscribers hold every announced output they subscribe to."""
    for producer, outputs in expect.items():
        for key, seq in outputs.items():
            for subscriber in bus.subscribers:
                if subscriber.covers(key) and not subscriber.wait_for_seq(key, producer, seq, timeout_s):
                    raise LockstepTimeout(f"lockstep tick {tick}: {key} #{seq} from {producer} never arrived")


class ClockFollower:
    """Drives a service's step from the simulator's clock instead of the wall clock. A clock tick seen
    twice (the leader repeats a tick it is still waiting for) is answered again but stepped once."""

    def __init__(self, bus: Bus, topics: Topics, name: str, rate_hz: float, control_hz: float,
                 timeout_s: float = 5.0) -> None:
        self.name = name
        self.every = int(round(control_hz / rate_hz))
        self.timeout_s = timeout_s
        self.sim_time_ns = 0
        self.ticks = 0
        self.last_tick = -1
        self._bus = bus
        self._clock = bus.subscriber(topics.clock, Clock, depth=10_000)
        self._done = bus.publisher(topics.clock_done(name), TickDone)
        self._outputs: dict[str, int] = {}
        self._horizon: dict[tuple[str, str], int] = {}  # everything the clock has announced so far
        self._since_last_step: dict[str, dict[str, int]] = {}  # what the clocks announced since the last step

    def run(self, step: Callable[[Tick], None], stop: threading.Event) -> None:
        while not stop.is_set():
            received = self._clock.get(timeout=0.1)
            if received is None:
                continue
            clock = received.message
            if clock.tick > self.last_tick:
                # Outputs announced on the ticks this service skips (a camera on another phase of the
                # period, an episode's first event) are inputs of its next step all the same.
                for producer, outputs in clock.expect.items():
                    announced = self._since_last_step.setdefault(producer, {})
                    announced.update({key: max(seq, announced.get(key, -1)) for key, seq in outputs.items()})
            if clock.tick % self.every:
                continue
            if clock.tick > self.last_tick:
                await_outputs(self._bus, self._since_last_step, self.timeout_s, clock.tick)
                for producer, outputs in self._since_last_step.items():
                    self._horizon.update({(key, producer): seq for key, seq in outputs.items()})
                self._since_last_step = {}
                self._bus.horizon = self._horizon
                self.sim_time_ns = clock.sim_time_ns
                before = {p.key: p.last_seq for p in self._bus.publishers}
                woke = time.monotonic_ns()
                step(Tick(index=clock.tick // self.every, due_ns=woke, woke_ns=woke))
                self.ticks += 1
                self.last_tick = clock.tick
                self._outputs = {p.key: p.last_seq for p in self._bus.publishers
                                 if p is not self._done and p.last_seq != before[p.key]}
            self._done.publish(service=self.name, tick=clock.tick, outputs=self._outputs)


class ClockLeader:
    """The simulator's side: publish the clock, wait for every follower's TickDone of that tick and for
    the outputs they announce, repeating the clock while it waits (a lost sample must not stall the loop)."""

    REPEAT_S = 0.5

    def __init__(self, bus: Bus, topics: Topics, followers: dict[str, float], control_hz: float, timeout_s: float) -> None:
        self.every = {name: int(round(control_hz / rate)) for name, rate in followers.items()}
        self.timeout_s = timeout_s
        self._bus = bus
        self._clock = bus.publisher(topics.clock, Clock)
        self._done = bus.subscriber(f"{topics.prefix}/clock/done/*", TickDone, depth=100_000)
        self._pending: dict[int, dict[str, TickDone]] = {}
        self._expect: dict[str, dict[str, int]] = {}
        self._announced: dict[str, int] = {}

    def wait_for_followers(self, timeout_s: float, stop: threading.Event) -> None:
        """Before tick 0: every follower is up (its liveliness token is declared after its subscribers)."""
        deadline = time.monotonic() + timeout_s
        while not stop.is_set():
            alive = {token.name for token in map(parse_service_token, self._bus.alive(f"{SERVICES}/**", 0.5)) if token}
            missing = set(self.every) - alive
            if not missing:
                # What was published before everyone listened cannot be waited for.
                self._announced = {p.key: p.last_seq for p in self._bus.publishers}
                return
            if time.monotonic() > deadline:
                raise LockstepTimeout(f"lockstep: {', '.join(sorted(missing))} did not start within {timeout_s:g}s")
            time.sleep(0.1)

    @property
    def cycle_ticks(self) -> int:
        """Ticks after which every follower is due at once: episodes start on such a tick, so that a
        20 Hz service sees the same phase of every episode whenever the reset request arrived."""
        return math.lcm(*self.every.values()) if self.every else 1

    def due(self, tick: int) -> set[str]:
        return {name for name, every in self.every.items() if tick % every == 0}

    def tick(self, tick: int, sim_time_ns: int, stop: threading.Event) -> None:
        """Publish clock ``tick``; return once every follower due at it has answered and this bus holds
        the outputs they announced."""
        waiting = self.due(tick)
        if self._pending:  # answers to repeats of ticks already done
            self._pending = {t: done for t, done in self._pending.items() if t >= tick}
        # What the clock itself published for this tick (state, images) is announced like any output.
        own = {p.key: p.last_seq for p in self._bus.publishers
               if p is not self._clock and p.last_seq != self._announced.get(p.key, -1)}
        self._announced.update(own)
        expect = {**self._expect, self._clock.producer: own} if own else self._expect
        clock = self._clock.publish(stamp_ns=sim_time_ns, tick=tick, sim_time_ns=sim_time_ns, expect=expect)
        started = time.monotonic()
        deadline, repeat_at = started + self.timeout_s, started + self.REPEAT_S
        answers: dict[str, TickDone] = {}
        while not stop.is_set():
            answers.update(self._pending.pop(tick, {}))
            if waiting <= set(answers):
                break
            if time.monotonic() > repeat_at:
                self._clock.send(clock)
                repeat_at += self.REPEAT_S
            received = self._done.get(timeout=max(0.0, min(0.1, deadline - time.monotonic())))
            if received is not None:
                done = received.message
                self._pending.setdefault(done.tick, {})[done.service] = done
            elif time.monotonic() > deadline:
                late = sorted(waiting - set(answers))
                raise LockstepTimeout(f"lockstep tick {tick}: no answer within {self.timeout_s:g}s from {', '.join(late)}")
        self._expect = {name: done.outputs for name, done in answers.items() if done.outputs}
        await_outputs(self._bus, self._expect, self.timeout_s, tick)
