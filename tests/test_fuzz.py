"""10,000 random and mutated messages into a running service's input topic: it stays up, rejects each
one with a counted reason, and valid messages sent afterwards still arrive."""

import random
import time
from collections import Counter

import msgpack
import numpy as np
import pytest
import zenoh

from robots import default_spec
from schemas.codec import DecodeError, decode, encode
from schemas.messages import RobotState
from schemas.service_info import ServiceStats
from schemas.topics import Topics
from tests.conftest import client, start_service, wait_for, write_manifest
from tests.test_codec import robot_state

pytestmark = pytest.mark.integration
SPEC = default_spec()
COUNT = 10_000


def _random_value(rng: random.Random):
    return rng.choice([None, -1, 3.5, "text", b"\x00\x01", [1, 2], {"a": 1}, True])


def mutations(rng: random.Random):
    """Endless stream of payloads, each made by one kind of damage to a valid RobotState."""
    valid = msgpack.unpackb(encode(robot_state()))
    arrays = [("position",), ("velocity",), ("effort",), ("imu", "orientation"), ("imu", "angular_velocity"),
              ("ground_truth", "linear_velocity")]

    def at(data, path):
        for part in path:
            data = data[part]
        return data

    while True:
        data = msgpack.unpackb(msgpack.packb(valid))
        kind = rng.randrange(11)
        if kind == 0:
            yield bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 300)))
            continue
        if kind == 1:
            yield msgpack.packb(_random_value(rng))
            continue
        if kind == 2:
            payload = encode(robot_state())
            yield payload[: rng.randrange(len(payload))]
            continue
        if kind == 3:
            data.pop(rng.choice(list(data)))
        elif kind == 4:
            data[rng.choice(list(data))] = _random_value(rng)
        elif kind == 5:
            array = at(data, rng.choice(arrays))
            values = np.frombuffer(array["data"], np.float64).copy()
            values[rng.randrange(len(values))] = rng.choice([np.nan, np.inf, -np.inf])
            array["data"] = values.tobytes()
        elif kind == 6:
            at(data, rng.choice(arrays))["shape"] = [rng.randrange(0, 100)]
        elif kind == 7:
            at(data, rng.choice(arrays))["dtype"] = rng.choice(["float32", "int64", "complex64", "f8", 7])
        elif kind == 8:
            data["header"]["schema_version"] = rng.choice([0, 2, 99, "1", None])
        elif kind == 9:
            data["robot_spec_hash"] = rng.choice(["0" * 16, "deadbeefdeadbeef", "short", ""])
        else:
            data[f"unexpected_{rng.randrange(100)}"] = _random_value(rng)
        yield msgpack.packb(data)


def rejected_locally(payload: bytes) -> str | None:
    try:
        decode(payload, RobotState, SPEC)
    except DecodeError as error:
        return error.reason
    return None


def stats_of(bus, name: str) -> ServiceStats | None:
    replies = bus.query(f"chorus/services/local/{name}/stats", timeout=1.0)
    return replies[0][1] if replies else None


def settled_stats(bus, name: str) -> ServiceStats:
    """A service busy with 10,000 messages may let a query time out: ask again."""
    return wait_for(lambda: stats_of(bus, name), 30, what=f"{name} to answer a stats query")


def test_fuzzed_input_is_rejected_counted_and_survived(tmp_path, router):
    rng = random.Random(20261213)
    payloads, reasons = [], Counter()
    for payload in mutations(rng):
        reason = rejected_locally(payload)
        if reason is not None:  # the rare mutation that is still a valid message is not fuzz
            payloads.append(payload)
            reasons[reason] += 1
        if len(payloads) == COUNT:
            break
    assert len(reasons) >= 7, reasons  # the fuzz covers many kinds of damage

    manifest = write_manifest(tmp_path / "fuzz.yaml", router,
                              [{"name": "monitor", "kind": "stream_monitor", "params": {"topic": "state"}}])
    service = start_service(manifest, "monitor")
    key = Topics("sim0").state
    try:
        with client(router, "fuzzer") as bus:
            wait_for(lambda: stats_of(bus, "monitor"), 30, what="the service to answer")
            # BLOCK: every fuzz message must reach the service, none dropped on a congested link.
            raw = bus.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            for payload in payloads:
                raw.put(payload)
            wait_for(lambda: settled_stats(bus, "monitor").rejected.get(key, {}) == dict(reasons), 60, interval=0.5,
                     what=f"all {COUNT} rejections counted by reason")
            assert service.poll() is None

            before = settled_stats(bus, "monitor").received.get(key, 0)
            # Lossless, and declared a moment before use: a just-declared publisher's first samples can
            # leave before the route to the subscriber exists.
            publisher = bus.publisher(key, RobotState, block_when_congested=True)
            time.sleep(0.5)
            template = robot_state()
            fields = {name: getattr(template, name) for name in RobotState.model_fields if name != "header"}
            for _ in range(20):
                publisher.publish(**fields)
            wait_for(lambda: settled_stats(bus, "monitor").received.get(key, 0) == before + 20, 30,
                     what="the valid messages after the fuzz")
            stats = stats_of(bus, "monitor")
            assert stats.custom["last_seq"] == 19
            assert sum(stats.rejected[key].values()) == COUNT
    finally:
        service.terminate()
        out, _ = service.communicate(timeout=10)
    assert service.returncode == 0
    # Rejections are logged, rate-limited: far fewer lines than messages, each with a reason.
    lines = [line for line in out.splitlines() if "message.rejected" in line]
    assert 0 < len(lines) < 200 and all("reason=" in line for line in lines)
