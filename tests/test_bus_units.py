"""The bus's guards without a Zenoh session: which sample keys a subscriber admits, and how a taken
router port is recognised."""

import socket

import pytest
import zenoh

from schemas.topics import Topics
from services.bus import admitted, endpoint_in_use, tcp_address

TOPICS = Topics("sim0")
POLICIES = f"{TOPICS.prefix}/policy/*/*/command"  # the controller's wildcard subscription


@pytest.mark.parametrize("declared, key, admit", [
    (TOPICS.cmd_upper, TOPICS.cmd_upper, True),
    (TOPICS.cmd_upper, "**", False),  # each of these intersects the declared key: Zenoh delivers it
    (TOPICS.cmd_upper, "chorus/**", False),
    (TOPICS.cmd_upper, "chorus/*/cmd/upper", False),
    (TOPICS.cmd_upper, f"{TOPICS.prefix}/cmd/*", False),
    (TOPICS.cmd_upper, f"{TOPICS.prefix}/cmd/up$*", False),
    (POLICIES, TOPICS.policy_command("choice", "v2"), True),
    (POLICIES, POLICIES, False),  # included, but a wildcard: no one publishes on one
    (POLICIES, f"{TOPICS.prefix}/policy/**", False),
    (POLICIES, f"{TOPICS.prefix}/policy/ch$*/v2/command", False),
    (POLICIES, "**", False),
])
def test_a_subscriber_admits_only_concrete_keys_it_declared(declared, key, admit):
    assert admitted(zenoh.KeyExpr(declared), key) is admit


@pytest.mark.parametrize("endpoint, address", [
    ("tcp/127.0.0.1:7460", ("127.0.0.1", 7460)),
    ("tls/robot.local:7447", ("robot.local", 7447)),
    ("tcp/[::1]:7447#iface=lo", ("::1", 7447)),
    ("udp/127.0.0.1:7447", None),
    ("tcp/127.0.0.1", None),
])
def test_tcp_endpoints_are_parsed_into_host_and_port(endpoint, address):
    assert tcp_address(endpoint) == address


def test_a_port_is_in_use_while_a_plain_socket_listens_on_it():
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        assert endpoint_in_use(f"tcp/127.0.0.1:{port}")
        assert not endpoint_in_use(f"udp/127.0.0.1:{port}") and not endpoint_in_use("tcp/127.0.0.1:0")
    assert not endpoint_in_use(f"tcp/127.0.0.1:{port}")
