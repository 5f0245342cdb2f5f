"""The rate loop on a simulated clock: exact, and free of the machine's timing noise."""

import threading

from services.rate_loop import RateLoop, Tick


class FakeTime:
    """A clock that only moves when the loop sleeps or a step 'works'."""

    def __init__(self) -> None:
        self.now = 1_000_000_000

    def clock_ns(self) -> int:
        return self.now


class FakeStop(threading.Event):
    def __init__(self, time: FakeTime) -> None:
        super().__init__()
        self.time = time

    def wait(self, timeout=None) -> bool:
        self.time.now += int(round(timeout * 1e9))
        return self.is_set()


def run(work_ns_of_tick, ticks: int, rate_hz: float = 100.0):
    time = FakeTime()
    loop = RateLoop(rate_hz, clock_ns=time.clock_ns)
    seen: list[Tick] = []

    def step(tick: Tick) -> None:
        seen.append(tick)
        time.now += work_ns_of_tick(len(seen) - 1)

    start = time.now
    loop.run(step, FakeStop(time), max_ticks=ticks)
    return loop, seen, start


def test_ticks_stay_on_the_grid_whatever_each_tick_costs():
    loop, seen, start = run(lambda i: (i % 3) * 3_000_000, ticks=50)
    assert [t.due_ns - start for t in seen] == [i * 10_000_000 for i in range(50)]
    assert all(t.woke_ns == t.due_ns for t in seen)  # no drift accumulates
    stats = loop.stats()
    assert stats.overruns == 0 and stats.missed_ticks == 0 and stats.ticks == 50
    assert abs(stats.measured_hz - 100.0) < 1e-6


def test_a_long_tick_is_an_overrun_and_the_missed_grid_points_are_skipped():
    loop, seen, start = run(lambda i: 25_000_000 if i == 5 else 1_000_000, ticks=10)
    indices = [t.index for t in seen]
    # Tick 5 ends at 7.5 periods: grid point 6 is gone, 7 (half a period ago) runs at once, late.
    assert indices == [0, 1, 2, 3, 4, 5, 7, 8, 9, 10]
    assert loop.overruns == 1 and loop.missed_ticks == 1
    assert seen[6].due_ns - start == 70_000_000 and seen[6].woke_ns - start == 75_000_000
    assert seen[7].woke_ns == seen[7].due_ns  # and the loop is back on the grid


def test_a_tick_slightly_over_its_period_runs_the_next_one_late_but_skips_nothing():
    loop, seen, start = run(lambda i: 12_000_000 if i == 0 else 0, ticks=3)
    assert [t.index for t in seen] == [0, 1, 2]
    assert seen[1].woke_ns - seen[1].due_ns == 2_000_000
    assert loop.missed_ticks == 0 and loop.overruns == 1
    assert loop.stats().period_error_p99_us > 0


def test_stop_ends_the_loop():
    time = FakeTime()
    loop = RateLoop(50.0, clock_ns=time.clock_ns)
    stop = FakeStop(time)
    loop.run(lambda tick: stop.set() if tick.index == 3 else None, stop)
    assert loop.ticks == 4
