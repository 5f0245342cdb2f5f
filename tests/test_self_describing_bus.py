"""The bus describes itself: every message type's JSON schema for its msgpack form under chorus/schemas/**
and the robot spec under chorus/<robot>/spec, answered by the robot's driver (here the simulator as a
process over Zenoh) and enough for a reader with only zenoh and msgpack to decode state and images."""

import hashlib
import json
import subprocess
import sys

import msgpack
import numpy as np
import pytest
import zenoh

from robots import default_spec
from schemas.codec import encode
from schemas.messages import MESSAGE_TYPES, SCHEMA_VERSION, CameraFrame, RobotState
from schemas.self_description import BUS_TYPES, message_schema
from schemas.topics import Topics
from tests.conftest import ROOT, client, services_running, wait_for, write_manifest
from tests.test_codec import one_of_each
from tests.third_party_reader import Array, SchemaError, decode

SPEC = default_spec()
TOPICS = Topics("sim0")


# -- the schemas against the codec, without the bus ---------------------------------------------------------

@pytest.mark.parametrize("message", one_of_each(), ids=lambda m: type(m).__name__)
def test_every_message_encoded_by_the_codec_matches_its_msgpack_schema(message):
    schema = message_schema(type(message))
    decoded = decode(msgpack.unpackb(encode(message)), schema, schema)
    for name, value in type(message).model_fields.items():
        got = getattr(message, name)
        if isinstance(got, np.ndarray):
            array = decoded[name]
            assert isinstance(array, Array) and array.shape == list(got.shape) and array.dtype == str(got.dtype)
            assert np.array_equal(np.frombuffer(array.data, got.dtype.newbyteorder("<")).reshape(got.shape), got)


def test_the_schema_refuses_what_the_codec_refuses():
    state = msgpack.unpackb(encode(one_of_each()[0]))
    schema = message_schema(RobotState)
    short = {**state, "position": {**state["position"], "data": state["position"]["data"][:-8]}}
    with pytest.raises(SchemaError, match="needs .* bytes"):
        decode(short, schema, schema)
    with pytest.raises(SchemaError, match="unknown field 'extra'"):
        decode({**state, "extra": 1}, schema, schema)
    with pytest.raises(SchemaError, match="must be msgpack bin"):
        decode({**state, "position": {**state["position"], "data": "AAAA"}}, schema, schema)  # the JSON form


def test_schemas_name_their_encoding_and_keys_and_every_bus_type_has_one():
    assert set(MESSAGE_TYPES) <= set(BUS_TYPES) and {"ServiceInfo", "ServiceStats", "ServiceConfig"} <= set(BUS_TYPES)
    state = message_schema(RobotState)
    assert state["x-chorus-encoding"] == f"application/msgpack;chorus.RobotState.v{SCHEMA_VERSION}"
    assert state["x-chorus-keys"] == ["chorus/*/state"]
    assert message_schema(CameraFrame)["x-chorus-keys"] == ["chorus/*/camera/*"]
    json.dumps(message_schema(CameraFrame))  # plain JSON: nothing Python-only left in it


# -- over the bus -------------------------------------------------------------------------------------------

@pytest.fixture
def simulator(tmp_path, router):
    manifest = write_manifest(tmp_path / "sim.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": ["head_rgb"], "camera_resolution": [32, 24]}},
    ])
    with services_running(manifest, ("sim",)):
        yield router


@pytest.mark.integration
def test_a_reader_with_only_zenoh_and_msgpack_decodes_state_and_images_from_the_schemas_on_the_bus(simulator):
    with client(simulator, "observer") as bus:
        states = bus.subscriber(TOPICS.state, RobotState, spec=SPEC, depth=100_000)
        frames = bus.subscriber(TOPICS.camera("head_rgb"), CameraFrame, depth=10_000)
        wait_for(lambda: states.latest() and frames.latest(), 120, what="the simulator's state and images")
        # The reader runs isolated: no project directory on its path, no PYTHONPATH.
        reader = subprocess.run([sys.executable, "-I", str(ROOT / "tests" / "third_party_reader.py"), simulator, "sim0"],
                                capture_output=True, text=True, timeout=120, cwd="/")
        assert reader.returncode == 0, reader.stderr
        read = json.loads(reader.stdout)
        by_seq = {kind: {r.message.header.seq: r.message for r in subscriber.drain()}
                  for kind, subscriber in (("RobotState", states), ("CameraFrame", frames))}

    assert set(read["types"]) == set(BUS_TYPES)
    assert read["spec"] == {"name": SPEC.name, "hash": SPEC.hash, "joint_names": list(SPEC.joint_names)}
    state = read["RobotState"]
    assert state["key"] == TOPICS.state
    assert state["encoding"] == f"application/msgpack;chorus.RobotState.v{SCHEMA_VERSION}"
    ours = by_seq["RobotState"][state["seq"]]  # the same sample, as the project's own codec decoded it
    assert list(state["position"]) == list(SPEC.joint_names)
    assert np.array_equal(list(state["position"].values()), ours.position) and state["base_mode"] == ours.base_mode
    frame = read["CameraFrame"]
    assert frame["key"] == TOPICS.camera("head_rgb") and frame["image_encoding"] == "rgb8"
    ours = by_seq["CameraFrame"][frame["seq"]]
    assert frame["dtype"] == "uint8" and frame["shape"] == [24, 32, 3] == list(ours.image.shape)
    assert frame["sha256"] == hashlib.sha256(ours.image.tobytes()).hexdigest()
    assert frame["intrinsics"] == ours.intrinsics.model_dump()
    assert np.array_equal(frame["camera_position"], ours.world_T_camera.position)


@pytest.mark.integration
def test_the_simulator_alone_answers_schemas_and_spec_and_unknown_keys_get_nothing(simulator):
    config = zenoh.Config()
    for setting, value in (("mode", "client"), ("connect/endpoints", [simulator]), ("scouting/multicast/enabled", False)):
        config.insert_json5(setting, json.dumps(value))
    with client(simulator, "observer") as bus:
        wait_for(lambda: bus.query("chorus/services/local/sim/info"), 120, what="the simulator")
    with zenoh.open(config) as session:
        def replies(key: str) -> list[tuple[str, str, bytes]]:
            return [(str(r.ok.key_expr), str(r.ok.encoding), r.ok.payload.to_bytes())
                    for r in session.get(key, timeout=5.0) if r.ok is not None]

        everything = replies("chorus/schemas/**")
        assert sorted(key for key, _, _ in everything) == sorted(f"chorus/schemas/{name}" for name in BUS_TYPES)
        assert {encoding for _, encoding, _ in everything} == {"application/json"}
        [(_, _, state)] = replies("chorus/schemas/RobotState")
        assert json.loads(state) == json.loads(json.dumps(message_schema(RobotState)))
        assert replies("chorus/schemas/NoSuchType") == []
        [(key, _, spec)] = replies(TOPICS.spec)
        document = json.loads(spec)
        assert key == "chorus/sim0/spec" and document["hash"] == SPEC.hash
        assert document["groups"] == {group: list(names) for group, names in SPEC.groups.items()}
        assert document["upper_body_joints"] == [SPEC.joint_names[i] for i in SPEC.upper_body_indices]
        assert document["spec"]["joints"][0]["lower"] == SPEC.joints[0].lower
        assert replies("chorus/other_robot/spec") == []
