"""Typed publishers and subscribers over real Zenoh sessions through a router on loopback."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import zenoh

from robots import default_spec
from schemas.messages import Heartbeat, RobotState
from schemas.service_info import ServiceInfo
from schemas.topics import Topics
from tests.conftest import ROOT, client, peer, wait_for
from tests.test_codec import header, robot_state

pytestmark = pytest.mark.integration
TOPICS = Topics("bustest")


def test_typed_messages_arrive_decoded_with_sequence_and_stamp(router):
    with peer(router, "pub") as pub_bus, peer(router, "sub") as sub_bus:
        subscriber = sub_bus.subscriber(TOPICS.heartbeat("a"), Heartbeat, depth=100)
        publisher = pub_bus.publisher(TOPICS.heartbeat("a"), Heartbeat)
        time.sleep(0.5)
        for i in range(20):
            publisher.publish(value=float(i))
        wait_for(lambda: sub_bus.stats.received.get(TOPICS.heartbeat("a"), 0) == 20, 5, what="20 messages")
        got = subscriber.drain()
        assert [r.message.value for r in got] == [float(i) for i in range(20)]
        assert [r.message.header.seq for r in got] == list(range(20))
        assert all(r.message.header.producer == "pub" and r.message.header.stamp_ns > 0 for r in got)
        assert sub_bus.stats.gaps == {}


def test_latest_keeps_only_the_newest_and_queues_drop_the_oldest(router):
    with peer(router, "pub") as pub_bus, peer(router, "sub") as sub_bus:
        latest = sub_bus.subscriber(TOPICS.heartbeat("b"), Heartbeat)
        queue = sub_bus.subscriber(TOPICS.heartbeat("b"), Heartbeat, depth=5)
        publisher = pub_bus.publisher(TOPICS.heartbeat("b"), Heartbeat)
        time.sleep(0.5)
        for i in range(12):
            publisher.publish(value=float(i))
        for subscriber in (latest, queue):  # each subscriber's callback runs on its own
            wait_for(lambda: subscriber.latest() and subscriber.latest().message.value == 11.0, 5, what="the last message")
        assert latest.latest().message.value == 11.0 and latest.latest() is latest.latest()
        assert [r.message.value for r in queue.drain()] == [7.0, 8.0, 9.0, 10.0, 11.0]
        assert queue.dropped == 7
        assert queue.get(timeout=0.05) is None


def test_robot_spec_mismatch_and_garbage_are_counted_by_reason(router):
    spec = default_spec()
    with peer(router, "sub") as sub_bus, client(router, "raw") as raw_bus:
        subscriber = sub_bus.subscriber(TOPICS.state, RobotState, spec=spec)
        good = robot_state()
        wrong_robot = good.model_copy(update={"robot_spec_hash": "0123456789abcdef"})
        typed = raw_bus.publisher(TOPICS.state, RobotState)
        time.sleep(0.5)
        raw_bus.session.put(TOPICS.state, b"not msgpack \xc1")
        typed.send(wrong_robot)
        typed.send(good)
        wait_for(lambda: subscriber.latest(), 5, what="the valid message")
        wait_for(lambda: sub_bus.stats.rejected_total() == 2, 5, what="two rejections")
        assert sub_bus.stats.rejected[TOPICS.state] == {"malformed": 1, "robot_spec": 1}
        assert subscriber.latest().message.header.seq == good.header.seq


def test_a_stopped_subscriber_process_does_not_stall_others(router, tmp_path):
    """One subscriber process is frozen with SIGSTOP while messages keep flowing: the live subscriber in
    this process still gets every message and the publisher never blocks."""
    script = tmp_path / "frozen_sub.py"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from tests.conftest import peer
        from schemas.messages import Heartbeat
        bus = peer({router!r}, "frozen")
        bus.subscriber("{TOPICS.heartbeat('c')}", Heartbeat, depth=10)
        print("ready", flush=True)
        time.sleep(60)
    """))
    frozen = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert frozen.stdout.readline().strip() == "ready"
        os.kill(frozen.pid, signal.SIGSTOP)
        with peer(router, "pub") as pub_bus, peer(router, "live") as live_bus:
            live = live_bus.subscriber(TOPICS.heartbeat("c"), Heartbeat, depth=10_000)
            publisher = pub_bus.publisher(TOPICS.heartbeat("c"), Heartbeat)
            time.sleep(0.5)
            count = 1000
            for i in range(count):  # a 500 Hz stream, well past what the frozen socket buffers hold
                publisher.publish(value=float(i))
                time.sleep(0.002)
            # A publisher blocked by the frozen subscriber would never get here.
            wait_for(lambda: live_bus.stats.received.get(TOPICS.heartbeat("c"), 0) == count, 30,
                     what="every message at the live subscriber")
            assert [r.message.value for r in live.drain()] == [float(i) for i in range(count)]
    finally:
        os.kill(frozen.pid, signal.SIGCONT)
        frozen.kill()
        frozen.wait()


def test_liveliness_and_queries(router):
    with peer(router, "svc") as service_bus, client(router, "tool") as tool_bus:
        info = ServiceInfo(header=header(), name="svc", kind="test", version="1", host="h", robot="r", pid=1,
                           started_ns=0, schema_hash="x")
        service_bus.queryable("chorus/services/h/svc/info", lambda: info)
        token = service_bus.declare_token("chorus/services/h/svc/1/1/x")
        time.sleep(0.3)
        assert tool_bus.alive("chorus/services/**") == ["chorus/services/h/svc/1/1/x"]
        [(key, reply)] = tool_bus.query("chorus/services/*/svc/info")
        assert key == "chorus/services/h/svc/info" and reply.name == "svc"
        token.undeclare()
        wait_for(lambda: tool_bus.alive("chorus/services/**") == [], 5, what="the token to go")


def test_a_failing_answer_is_an_error_reply_not_a_crash(router):
    with peer(router, "svc") as service_bus, client(router, "tool") as tool_bus:
        service_bus.queryable("chorus/services/h/broken/stats", lambda: 1 / 0)
        time.sleep(0.3)
        assert tool_bus.query("chorus/services/h/broken/stats") == []


def test_close_is_idempotent_and_a_process_with_callbacks_exits(router, tmp_path):
    bus = peer(router, "x")
    bus.subscriber(TOPICS.heartbeat("d"), Heartbeat, callback=lambda r: None)
    bus.close()
    bus.close()
    assert bus.session.is_closed()
    # A session left open with a callback subscriber hangs the interpreter at exit; Bus must not.
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); from tests.conftest import peer; "
            f"from schemas.messages import Heartbeat\nwith peer({router!r}) as b:\n"
            f"    b.subscriber('{TOPICS.heartbeat('d')}', Heartbeat, callback=print)")
    subprocess.run([sys.executable, "-c", code], timeout=20, check=True)


def test_an_unreachable_router_is_reported_by_zenoh_for_clients():
    with pytest.raises(zenoh.ZError):
        client("tcp/127.0.0.1:1", "nobody")
