"""The lockstep follower over a real Zenoh router: a 20 Hz service steps on every fifth clock, and what the
clocks it skips announced (a camera rendered on another phase of the period, an episode's first event) is
its input all the same, however late the network delivers it."""

import threading
import time

import pytest

from schemas.messages import Clock, TaskEvent
from schemas.topics import Topics
from services.lockstep import ClockFollower
from services.rate_loop import Tick
from tests.conftest import client, wait_for

pytestmark = pytest.mark.integration
TOPICS = Topics("sim0")


@pytest.mark.parametrize("declared", [TOPICS.task_events, f"{TOPICS.prefix}/*/events"],
                         ids=["exact key", "wildcard (as the controller takes every policy's commands)"])
def test_a_follower_waits_for_outputs_announced_on_the_ticks_it_skips(router, declared):
    with client(router, "leader") as leader, client(router, "follower") as follower_bus:
        events = follower_bus.subscriber(declared, TaskEvent, depth=64)
        follower = ClockFollower(follower_bus, TOPICS, "policy", rate_hz=20.0, control_hz=100.0, timeout_s=30.0)
        clock = leader.publisher(TOPICS.clock, Clock)
        event = leader.publisher(TOPICS.task_events, TaskEvent)
        wait_for(lambda: clock.has_subscribers and event.has_subscribers, 10, what="routes to the follower")

        seen: list[tuple[int, list[str]]] = []

        def step(tick: Tick) -> None:
            kinds = []
            while (received := events.get(timeout=0)) is not None:
                kinds.append(received.message.kind)
            seen.append((tick.index, kinds))

        stop = threading.Event()
        runner = threading.Thread(target=follower.run, args=(step, stop), daemon=True)
        runner.start()
        try:
            # Tick 2 (skipped by a 20 Hz follower) announces an event that is only sent after tick 5's
            # clock: the follower's step at tick 5 must wait for it rather than run without it.
            for tick in range(6):
                expect = {event.producer: {TOPICS.task_events: event.last_seq + 1}} if tick == 2 else {}
                clock.publish(stamp_ns=tick * 10_000_000, tick=tick, sim_time_ns=tick * 10_000_000, expect=expect)
            time.sleep(0.5)  # tick 5 has arrived by now; its step waits on the event
            assert [index for index, _ in seen] == [0]
            event.publish(episode=0, task="dishwasher", kind="episode_start")
            wait_for(lambda: len(seen) == 2, 10, what="the step at tick 5")
        finally:
            stop.set()
            runner.join(timeout=5)
        assert seen == [(0, []), (1, ["episode_start"])]


def test_a_message_counts_as_held_only_once_its_callback_has_run(router):
    """A service that waits for an announced message then steps on what its callback made of it."""
    with client(router, "producer") as producer, client(router, "consumer") as consumer:
        handled: list[str] = []

        def slow_handler(received) -> None:
            time.sleep(0.3)  # Zenoh's thread is still in the handler when the sample is already buffered
            handled.append(received.message.kind)

        events = consumer.subscriber(TOPICS.task_events, TaskEvent, callback=slow_handler)
        publisher = producer.publisher(TOPICS.task_events, TaskEvent)
        wait_for(lambda: publisher.has_subscribers, 10, what="a route to the consumer")
        publisher.publish(episode=0, task="dishwasher", kind="episode_start")
        assert events.wait_for_seq(TOPICS.task_events, publisher.producer, publisher.last_seq, timeout=10)
        assert handled == ["episode_start"]


def test_a_message_refused_by_its_check_does_not_stall_lockstep(router):
    """The controller refuses policy targets beyond the joint limits; a follower waiting for that command
    must go on (without it) rather than wait for a message it will never hold."""
    from schemas.codec import DecodeError

    def refuse(message: TaskEvent) -> None:
        raise DecodeError("out_of_range", "refused by the test")

    with client(router, "producer") as producer, client(router, "consumer") as consumer:
        events = consumer.subscriber(TOPICS.task_events, TaskEvent, check=refuse)
        publisher = producer.publisher(TOPICS.task_events, TaskEvent)
        wait_for(lambda: publisher.has_subscribers, 10, what="a route to the consumer")
        publisher.publish(episode=0, task="dishwasher", kind="episode_start")
        assert events.wait_for_seq(TOPICS.task_events, publisher.producer, publisher.last_seq, timeout=10)
        assert events.latest() is None and consumer.stats.rejected
