"""What the bus says about itself, for a reader that has only zenoh and msgpack: every message type's JSON
schema for its msgpack form (answered under ``chorus/schemas/<Type>``) and the robot spec
(``chorus/<robot>/spec``), both as JSON documents.

The msgpack form of a message is its model dumped to plain values: a map with string keys per model,
None as nil, and every numpy array as a map {dtype, shape, data} whose data is msgpack bin holding the
elements little-endian in C order (schemas/arrays.py). Its schema is pydantic's JSON schema of the model
with each array's data described as bin instead of the JSON form's base64 text."""

from __future__ import annotations

import json
from typing import Any

from schemas.agent import AGENT_TYPES
from schemas.arrays import ARRAY_MARKER, binary_array_data
from schemas.codec import encoding_of
from schemas.messages import MESSAGE_TYPES, SCHEMA_VERSION, Message
from schemas.robot_spec import RobotSpec
from schemas.service_info import INTROSPECTION_TYPES
from schemas.topics import schema_key, topic_patterns_of

# Every type that travels with a chorus encoding: topics, requests and their replies, introspection,
# host agents.
BUS_TYPES: dict[str, type[Message]] = {**MESSAGE_TYPES, **{cls.type_name(): cls for cls in INTROSPECTION_TYPES.values()},
                                       **AGENT_TYPES}


def message_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON schema of ``cls``'s msgpack form, with the Zenoh encoding its samples carry, the schema
    version, and the key expressions that carry it."""
    schema = cls.model_json_schema(mode="serialization")
    _describe_arrays_as_binary(schema)
    schema["x-chorus-encoding"] = encoding_of(cls)
    schema["x-chorus-schema-version"] = SCHEMA_VERSION
    schema["x-chorus-keys"] = topic_patterns_of(cls)
    return schema


def _describe_arrays_as_binary(node: Any) -> None:
    if isinstance(node, dict):
        if ARRAY_MARKER in node:
            node["properties"]["data"] = binary_array_data()
        for value in node.values():
            _describe_arrays_as_binary(value)
    elif isinstance(node, list):
        for value in node:
            _describe_arrays_as_binary(value)


def schema_documents() -> dict[str, bytes]:
    """Key -> JSON schema document, for every type in ``BUS_TYPES``."""
    return {schema_key(name): _json(message_schema(cls)) for name, cls in sorted(BUS_TYPES.items())}


def spec_document(spec: RobotSpec) -> bytes:
    """The robot spec as JSON: the full spec (``spec``, whose ``hash`` every joint stream carries as
    ``robot_spec_hash``) and, ready to use, the joint names in the order of every joint vector, the
    groups, and the joints of the upper-body action and of the legs in their vectors' order."""
    names = spec.joint_names
    return _json({
        "name": spec.name,
        "hash": spec.hash,
        "joint_names": list(names),
        "groups": {group: list(joints) for group, joints in spec.groups.items()},
        "upper_body_joints": [names[i] for i in spec.upper_body_indices],
        "leg_joints": [names[i] for i in spec.leg_indices],
        "spec": spec.model_dump(mode="json"),
    })


def _json(document: dict[str, Any]) -> bytes:
    return json.dumps(document, sort_keys=True).encode()
