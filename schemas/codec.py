"""msgpack codec for bus messages. Decoding validates structure, types, array dtype/shape/finiteness,
schema version and (given a robot spec) the spec hash and joint-vector lengths, and raises DecodeError
with a short ``reason`` (for counters) and a message that says what was wrong."""

from __future__ import annotations

import threading
from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel, ValidationError

from schemas.arrays import array_to_msgpack
from schemas.config_files import field_path
from schemas.messages import READABLE_SCHEMA_VERSIONS, SCHEMA_VERSION, Message
from schemas.robot_spec import RobotSpec
from schemas.wire_form import WireArrayError, wire_form

M = TypeVar("M", bound=Message)

ENCODING_PREFIX = "application/msgpack;chorus."

_REASON_OF_ERROR_TYPE = {
    "array_not_finite": "not_finite",
    "finite_number": "not_finite",
    "array_shape": "shape",
    "array_ndim": "shape",
    "array_size": "shape",
    "array_dtype": "dtype",
    "missing": "missing_field",
    "extra_forbidden": "unknown_field",
}


class DecodeError(ValueError):
    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


_packers = threading.local()


def encode(message: Message) -> bytes:
    """The message's msgpack payload: the bytes of ``msgpack.packb(message.model_dump())``, packed
    straight from the (frozen, validated when built) message: each model as its fields, each array as
    its wire map."""
    packer = getattr(_packers, "packer", None)
    if packer is None:
        # One packer a thread, kept: a new one allocates its 256 KiB buffer every time, which costs more
        # than packing a camera frame.
        packer = _packers.packer = msgpack.Packer(use_bin_type=True, default=_wire_value)
    return packer.pack(message)


def _wire_value(value: Any) -> Any:
    if type(value) is np.ndarray:
        return array_to_msgpack(value)
    if isinstance(value, BaseModel):
        return value.__dict__
    raise TypeError(f"{type(value).__name__} cannot travel in a message")


def encoding_of(cls: type[Message]) -> str:
    """The Zenoh encoding string naming a message type, so a wildcard reader can decode any topic."""
    return f"{ENCODING_PREFIX}{cls.type_name()}.v{SCHEMA_VERSION}"


def readable_versions() -> str:
    return ", ".join(str(v) for v in sorted(READABLE_SCHEMA_VERSIONS))


def type_name_from_encoding(encoding: str) -> str | None:
    if not encoding.startswith(ENCODING_PREFIX):
        return None
    return encoding[len(ENCODING_PREFIX):].rsplit(".v", 1)[0]


def decode(payload: bytes, cls: type[M], spec: RobotSpec | None = None) -> M:
    data = unpack(payload, cls)
    convert_arrays(data, cls)
    message = validate_fields(data, cls)
    if spec is not None and cls.joint_vectors:
        check_against_spec(message, spec)
    return message


# The steps of decode, each refusing with a DecodeError; apart only so that their costs can be measured
# one by one (chorus bench bus).

def check_size(size: int, cls: type[Message]) -> None:
    """Refuse a payload of ``size`` bytes larger than ``cls`` ever is, before anything of it is read or
    copied."""
    if size > cls.max_payload_bytes:
        raise DecodeError("too_large", f"{size} bytes exceeds {cls.max_payload_bytes} for {cls.type_name()}")


def unpack(payload: bytes, cls: type[Message]) -> dict[str, Any]:
    """The payload's top-level map, refused unread when too large, and its schema version checked."""
    check_size(len(payload), cls)
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as error:  # msgpack raises several unrelated types for garbage input
        raise DecodeError("malformed", f"not msgpack: {type(error).__name__}: {error}"[:200]) from None
    if not isinstance(data, dict):
        raise DecodeError("malformed", f"expected a map at top level, got {type(data).__name__}")
    header = data.get("header")
    version = header.get("schema_version") if isinstance(header, dict) else None
    if type(version) is not int or version not in READABLE_SCHEMA_VERSIONS:
        raise DecodeError(
            "schema_version", f"{cls.type_name()} with schema_version {version!r}; this build speaks {SCHEMA_VERSION} "
                              f"(and reads {readable_versions()})"
        )
    return data


def convert_arrays(data: dict[str, Any], cls: type[Message]) -> None:
    """Every array map of an unpacked message replaced by its checked numpy array, in place."""
    try:
        wire_form(cls).arrays.convert(data)
    except WireArrayError as error:
        reason = _REASON_OF_ERROR_TYPE.get(error.error.type, "invalid")
        raise DecodeError(reason, f"{cls.type_name()}.{field_path(error.loc)}: {error.error.message()}"[:300]) from None


def validate_fields(data: dict[str, Any], cls: type[M]) -> M:
    """The message from an unpacked map whose arrays are converted: everything else validated at once."""
    try:
        return wire_form(cls).validator.validate_python(data)
    except ValidationError as error:
        first = error.errors(include_url=False)[0]
        reason = _REASON_OF_ERROR_TYPE.get(first["type"], "invalid")
        where = field_path(tuple(p for p in first["loc"] if not str(p).startswith("function-")))
        more = f" (+{error.error_count() - 1} more)" if error.error_count() > 1 else ""
        raise DecodeError(reason, f"{cls.type_name()}.{where}: {first['msg']}{more}"[:300]) from None


def check_against_spec(message: Message, spec: RobotSpec) -> None:
    """Refuse a joint stream built for another robot, or one whose vectors have the wrong length."""
    got_hash = getattr(message, "robot_spec_hash", None)
    if got_hash is not None and got_hash != spec.hash:
        raise DecodeError(
            "robot_spec", f"{message.type_name()} is for robot spec {got_hash}; this service runs {spec.name} {spec.hash}"
        )
    sizes = spec.joint_set_sizes
    for field, joint_set in message.joint_vectors.items():
        length = len(getattr(message, field))
        if length != sizes[joint_set]:
            raise DecodeError(
                "shape", f"{message.type_name()}.{field} has {length} values; spec {spec.name} has {sizes[joint_set]} ({joint_set})"
            )
