"""A reader that knows nothing of Chorus but what the bus says: it fetches the message schemas and the
robot spec from their queryables and decodes a RobotState and a camera frame with them. It imports only
zenoh, msgpack and the standard library, and the test runs it in an isolated interpreter (``python -I``)
so that it cannot import the project even by accident.

    python -I tests/third_party_reader.py tcp/127.0.0.1:7447 sim0   # prints what it decoded, as JSON
"""

from __future__ import annotations

import hashlib
import json
import operator
import re
import struct
import sys
import time
from typing import Any

import msgpack
import zenoh

# Element layout of each dtype name the schemas allow (every array on the bus is little-endian).
STRUCT_CODES = {"bool": "?", "uint8": "B", "uint16": "H", "int32": "i", "int64": "q", "float32": "f", "float64": "d"}
# JSON Schema's numeric bounds: keyword -> whether a value meets it.
BOUNDS = {"minimum": operator.ge, "maximum": operator.le, "exclusiveMinimum": operator.gt, "exclusiveMaximum": operator.lt}


class SchemaError(ValueError):
    pass


class Array:
    """An n-d array as the wire gives it: dtype name, shape, and the elements flat in C order."""

    def __init__(self, dtype: str, shape: list[int], data: bytes) -> None:
        count = 1
        for n in shape:
            count *= n
        code = STRUCT_CODES[dtype]
        if len(data) != count * struct.calcsize(code):
            raise SchemaError(f"{dtype} array of shape {shape} needs {count * struct.calcsize(code)} bytes, got {len(data)}")
        self.dtype, self.shape, self.data = dtype, shape, data
        self.values = struct.unpack(f"<{count}{code}", data)


def decode(value: Any, schema: dict[str, Any], root: dict[str, Any], where: str = "$") -> Any:
    """``value`` (unpacked msgpack) checked against ``schema`` and returned with every array map turned
    into an Array; SchemaError says where and what did not match."""
    if "$ref" in schema:
        name = schema["$ref"].removeprefix("#/$defs/")
        return decode(value, {**root["$defs"][name], **{k: v for k, v in schema.items() if k != "$ref"}}, root, where)
    if "anyOf" in schema:
        errors = []
        for option in schema["anyOf"]:
            try:
                return decode(value, option, root, where)
            except SchemaError as error:
                errors.append(str(error))
        raise SchemaError(f"{where}: matches none of its alternatives: {errors}")
    if "const" in schema and value != schema["const"]:
        raise SchemaError(f"{where}: must be {schema['const']!r}, got {value!r}")
    if "enum" in schema and value not in schema["enum"]:
        raise SchemaError(f"{where}: must be one of {schema['enum']}, got {value!r}")
    if schema.get("x-msgpack") == "bin":
        if not isinstance(value, bytes):
            raise SchemaError(f"{where}: must be msgpack bin, got {type(value).__name__}")
        return value
    kind = schema.get("type")
    checks = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}
    if kind in checks and not isinstance(value, checks[kind]):
        raise SchemaError(f"{where}: must be {kind}, got {type(value).__name__}")
    if kind in ("integer", "number"):
        wanted = int if kind == "integer" else (int, float)
        if isinstance(value, bool) or not isinstance(value, wanted):
            raise SchemaError(f"{where}: must be {kind}, got {type(value).__name__}")
        for bound, holds in BOUNDS.items():
            if bound in schema and not holds(value, schema[bound]):
                raise SchemaError(f"{where}: {value} breaks {bound} {schema[bound]}")
    if kind == "string":
        if "pattern" in schema and not re.search(schema["pattern"], value):
            raise SchemaError(f"{where}: {value!r} does not match {schema['pattern']}")
    if kind == "array":
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value)):
            raise SchemaError(f"{where}: {len(value)} items, outside [{schema.get('minItems', 0)}, {schema.get('maxItems')}]")
        prefix = schema.get("prefixItems", [])
        return [decode(item, prefix[i] if i < len(prefix) else schema.get("items", {}), root, f"{where}[{i}]")
                for i, item in enumerate(value)]
    if kind == "object":
        properties = schema.get("properties", {})
        missing = [name for name in schema.get("required", []) if name not in value]
        if missing:
            raise SchemaError(f"{where}: missing {missing}")
        extra = schema.get("additionalProperties", {})
        out = {}
        for name, item in value.items():
            if name in properties:
                out[name] = decode(item, properties[name], root, f"{where}.{name}")
            elif extra is False:
                raise SchemaError(f"{where}: unknown field {name!r}")
            else:
                out[name] = decode(item, extra if isinstance(extra, dict) else {}, root, f"{where}.{name}")
        if "x-chorus-array" in schema:
            return Array(out["dtype"], out["shape"], out["data"])
        return out
    return value


def fetch_json(session: zenoh.Session, key: str) -> dict[str, dict[str, Any]]:
    """Every reply to a query, by the key it came under, parsed as JSON."""
    return {str(reply.ok.key_expr): json.loads(reply.ok.payload.to_bytes())
            for reply in session.get(key, timeout=10.0) if reply.ok is not None}


def first_sample(session: zenoh.Session, key: str, timeout_s: float) -> zenoh.Sample:
    subscriber = session.declare_subscriber(key, zenoh.handlers.RingChannel(1))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sample = subscriber.try_recv()
        if sample is not None:
            subscriber.undeclare()
            return sample
        time.sleep(0.01)
    raise TimeoutError(f"nothing on {key} within {timeout_s} s")


def read(endpoint: str, robot: str, timeout_s: float = 60.0) -> dict[str, Any]:
    config = zenoh.Config()
    for setting, value in (("mode", "client"), ("connect/endpoints", [endpoint]), ("scouting/multicast/enabled", False)):
        config.insert_json5(setting, json.dumps(value))
    with zenoh.open(config) as session:
        schemas = {key.rsplit("/", 1)[1]: schema for key, schema in fetch_json(session, "chorus/schemas/**").items()}
        [spec] = fetch_json(session, f"chorus/{robot}/spec").values()
        out: dict[str, Any] = {"types": sorted(schemas), "spec": {"name": spec["name"], "hash": spec["hash"],
                                                                   "joint_names": spec["joint_names"]}}
        for type_name in ("RobotState", "CameraFrame"):
            # The schema says which keys carry the type, for any robot: the first one, for this robot.
            key = schemas[type_name]["x-chorus-keys"][0].replace("chorus/*/", f"chorus/{robot}/", 1)
            sample = first_sample(session, key, timeout_s)
            encoding = str(sample.encoding)
            schema = next(s for s in schemas.values() if s["x-chorus-encoding"] == encoding)
            message = decode(msgpack.unpackb(sample.payload.to_bytes()), schema, schema)
            out[type_name] = {"key": str(sample.key_expr), "encoding": encoding, "seq": message["header"]["seq"],
                              **summary(type_name, message, spec)}
    return out


def summary(type_name: str, message: dict[str, Any], spec: dict[str, Any]) -> dict[str, Any]:
    if type_name == "RobotState":
        if message["robot_spec_hash"] != spec["hash"]:
            raise SchemaError(f"state is for robot spec {message['robot_spec_hash']}, the bus's spec is {spec['hash']}")
        position = message["position"]
        return {"position": dict(zip(spec["joint_names"], position.values, strict=True)), "base_mode": message["base_mode"]}
    image = message["image"]
    return {"camera": message["camera"], "image_encoding": message["encoding"], "dtype": image.dtype,
            "shape": image.shape, "sha256": hashlib.sha256(image.data).hexdigest(),
            "intrinsics": message["intrinsics"], "camera_position": list(message["world_T_camera"]["position"].values)}


if __name__ == "__main__":
    print(json.dumps(read(sys.argv[1], sys.argv[2])))
