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
from schemas.codec import encode
from schemas.messages import Heartbeat, RobotState, UpperBodyTargets
from schemas.service_info import ServiceInfo
from schemas.topics import Topics
from services.bus import (WRONG_KEY, BusConfig, EndpointInUse, endpoint_in_use, free_tcp_port, loopback_endpoint,
                          open_router)
from tests.conftest import ROOT, chorus, client, peer, wait_for
from tests.test_codec import header, robot_state

pytestmark = pytest.mark.integration
TOPICS = Topics("bustest")


def test_typed_messages_arrive_decoded_with_sequence_and_stamp(router):
    with peer(router, "pub") as pub_bus, peer(router, "sub") as sub_bus:
        subscriber = sub_bus.subscriber(TOPICS.heartbeat("a"), Heartbeat, depth=100)
        publisher = pub_bus.publisher(TOPICS.heartbeat("a"), Heartbeat)
        # Waiting for the route, not a fixed time: on loaded cores the declaration can take over a second.
        wait_for(lambda: publisher.has_subscribers, 10, what="the subscriber's declaration to reach the publisher")
        time.sleep(0.2)  # matching is known to the publisher's session; give the router's route a moment too
        for i in range(20):
            publisher.publish(value=float(i))
        wait_for(lambda: sub_bus.stats.received.get(TOPICS.heartbeat("a"), 0) == 20, 15, what="20 messages")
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
    this process still gets the stream, in order, with no gap, and the publisher never blocks."""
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
            # A publisher blocked by the frozen subscriber would never get here. The stream is a real-time
            # one (congestion drops, never blocks), so Zenoh may drop a message now and then (1 in 1,000
            # in some runs here); what the frozen process must not cause is a stall or a gap.
            wait_for(lambda: live_bus.stats.received.get(TOPICS.heartbeat("c"), 0) >= count - 10, 30,
                     what="the messages at the live subscriber")
            time.sleep(0.5)  # any still on their way
            values = [r.message.value for r in live.drain()]
            assert values == sorted(set(values)) and len(values) >= count - 10, values
            lost = sorted(set(range(count)) - set(int(v) for v in values))
            assert all(b - a > 1 for a, b in zip(lost, lost[1:])), f"a run of lost messages: {lost}"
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


def test_a_put_on_a_wildcard_key_is_counted_and_never_delivered(router):
    """Zenoh hands a subscriber every sample whose key intersects its own: a valid UpperBodyTargets put on
    chorus/** or ** reached the simulator's cmd/upper subscriber, past an access-control rule written for
    chorus/*/cmd/** (issue 23). Each subscriber drops and counts those, under the key it declared."""
    spec = default_spec()
    with peer(router, "robot") as robot_bus, client(router, "intruder") as intruder:
        upper = robot_bus.subscriber(TOPICS.cmd_upper, UpperBodyTargets, spec=spec, depth=100)
        beats_key = f"{TOPICS.prefix}/heartbeat/*"  # a wildcard declaration takes the concrete keys it names
        beats = robot_bus.subscriber(beats_key, Heartbeat, depth=100)
        time.sleep(0.5)
        targets = encode(UpperBodyTargets(header=header(), robot_spec_hash=spec.hash, source="teleop",
                                          position=spec.default_positions()[spec.upper_body_indices]))
        # Each reaches the subscribers whose keys it intersects: upper 4 of them, beats 5.
        for key in ("**", "chorus/**", f"{TOPICS.prefix}/*/upper", f"{TOPICS.prefix}/cmd/up$*",
                    f"{TOPICS.prefix}/heartbeat/**", beats_key):
            intruder.session.put(key, targets)
        intruder.session.put(TOPICS.cmd_upper, targets)  # the declared keys themselves still arrive
        intruder.session.put(TOPICS.heartbeat("a"), encode(Heartbeat(header=header(), value=1.0)))
        wait_for(lambda: upper.latest() and beats.latest(), 5, what="the messages on the declared keys")
        wait_for(lambda: robot_bus.stats.rejected_total() == 9, 5, what="nine rejections")
        assert robot_bus.stats.rejected == {TOPICS.cmd_upper: {WRONG_KEY: 4}, beats_key: {WRONG_KEY: 5}}
        assert [r.key for r in upper.drain()] == [TOPICS.cmd_upper]
        assert [r.key for r in beats.drain()] == [TOPICS.heartbeat("a")]
        assert robot_bus.stats.received == {TOPICS.cmd_upper: 1, TOPICS.heartbeat("a"): 1}


def test_a_raw_subscriber_passes_on_only_the_keys_it_declared(router):
    """Recorders, echo and hz read undecoded samples; a put on a wildcard key reaches them as well, and
    is counted there instead of being recorded."""
    with peer(router, "recorder") as bus, client(router, "intruder") as intruder:
        seen: list[str] = []
        recorded = f"{TOPICS.prefix}/**"
        bus.raw_subscriber(recorded, lambda sample: seen.append(str(sample.key_expr)))
        time.sleep(0.5)
        payload = encode(Heartbeat(header=header(), value=1.0))
        for key in ("**", "chorus/**", f"{TOPICS.prefix}/heartbeat/*"):
            intruder.session.put(key, payload)
        intruder.session.put(TOPICS.heartbeat("a"), payload)
        wait_for(lambda: seen and bus.stats.rejected_total() == 3, 5, what="the heartbeat and three rejections")
        assert seen == [TOPICS.heartbeat("a")]
        assert bus.stats.rejected == {recorded: {WRONG_KEY: 3}}


def test_a_router_on_a_taken_port_is_a_one_line_error_naming_it(taken_port, endpoint):
    with pytest.raises(EndpointInUse) as refused:
        open_router(BusConfig(mode="router", listen=[f"tcp/127.0.0.1:{taken_port}"]), "test-router", "--port")
    message = str(refused.value)
    assert f"port {taken_port} is already in use" in message and "--port" in message
    assert "\n" not in message and ".rs" not in message
    open_router(BusConfig(mode="router", listen=[endpoint]), "test-router", "--port").close()  # a free one opens


def test_a_drawn_port_is_one_a_router_can_listen_on():
    port = free_tcp_port()
    assert 1024 <= port <= 65535 and not endpoint_in_use(f"tcp/127.0.0.1:{port}")
    open_router(BusConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"]), "test-router", "--port").close()


def test_a_command_s_own_router_takes_the_endpoint_given_or_a_free_loopback_port(taken_port):
    assert loopback_endpoint("tcp/127.0.0.1:7447") == "tcp/127.0.0.1:7447"
    drawn = loopback_endpoint()
    assert drawn.startswith("tcp/127.0.0.1:") and drawn != f"tcp/127.0.0.1:{taken_port}"
    open_router(BusConfig(mode="router", listen=[drawn]), "test-router", "--endpoint").close()


@pytest.mark.parametrize("command, option", [
    (["collect", "--episodes", "1", "--port", "{port}", "--out", "{tmp}/out", "--log-dir", "{tmp}/logs"], "--port"),
    (["bench", "bus", "--quick", "--endpoint", "tcp/127.0.0.1:{port}"], "--endpoint"),
])
def test_commands_with_their_own_router_on_a_taken_port_name_it_and_the_option(command, option, taken_port, tmp_path):
    """Two commands with the same default router port (chorus collect and chorus bench bus both took 7460):
    the second says which port and how to choose another, without Zenoh's Rust paths, and starts nothing.
    (demo and policy eval open theirs as collect does.)"""
    result = chorus(*(arg.format(port=taken_port, tmp=tmp_path) for arg in command))
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr.strip() == (f"error: port {taken_port} is already in use (tcp/127.0.0.1:{taken_port}), by "
                                     f"another chorus command's router perhaps: choose another with {option}")
    assert not list(tmp_path.glob("logs/*.log"))  # no service was started
