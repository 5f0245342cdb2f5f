"""``chorus export foxglove``: a recording re-encoded as JSON messages that Foxglove shows as they are.

Camera frames become ``foxglove.RawImage`` (rgb8; depth as 32FC1 metres or 16UC1 millimetres) on the
original key, plus ``foxglove.CameraCalibration`` on ``<key>/calibration`` from the intrinsics; every
other message keeps its own type, with arrays written as (nested) lists of numbers so that the plot
panel can read e.g. ``/chorus/sim0/state.position[3]``. Log and publish times are kept.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel

from schemas.arrays import ARRAY_MARKER
from schemas.codec import DecodeError, decode
from schemas.messages import MESSAGE_TYPES, CameraFrame, Message
from services.recording.mcap_log import RecordingError, RecordingReader

RAW_IMAGE_ENCODINGS = {"rgb8": ("rgb8", 3), "depth32f": ("32FC1", 4), "depth16mm": ("16UC1", 2)}

_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
RAW_IMAGE_SCHEMA = {
    "title": "foxglove.RawImage", "description": "A raw image", "type": "object",
    "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "width": {"type": "integer", "minimum": 0},
        "height": {"type": "integer", "minimum": 0}, "encoding": {"type": "string"},
        "step": {"type": "integer", "minimum": 0}, "data": {"type": "string", "contentEncoding": "base64"},
    },
}
_NUMBERS = {"type": "array", "items": {"type": "number"}}
CALIBRATION_SCHEMA = {
    "title": "foxglove.CameraCalibration", "description": "Camera calibration parameters", "type": "object",
    "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "width": {"type": "integer", "minimum": 0},
        "height": {"type": "integer", "minimum": 0}, "distortion_model": {"type": "string"},
        "D": _NUMBERS, "K": _NUMBERS, "R": _NUMBERS, "P": _NUMBERS,
    },
}


def foxglove_time(stamp_ns: int) -> dict[str, int]:
    return {"sec": stamp_ns // 1_000_000_000, "nsec": stamp_ns % 1_000_000_000}


def raw_image(frame: CameraFrame) -> dict[str, Any]:
    encoding, bytes_per_pixel = RAW_IMAGE_ENCODINGS[frame.encoding]
    width, height = frame.intrinsics.width, frame.intrinsics.height
    return {
        "timestamp": foxglove_time(frame.header.stamp_ns), "frame_id": frame.camera, "width": width,
        "height": height, "encoding": encoding, "step": width * bytes_per_pixel,
        "data": base64.b64encode(np.ascontiguousarray(frame.image).tobytes()).decode("ascii"),
    }


def calibration(frame: CameraFrame) -> dict[str, Any]:
    k = frame.intrinsics
    return {
        "timestamp": foxglove_time(frame.header.stamp_ns), "frame_id": frame.camera, "width": k.width,
        "height": k.height, "distortion_model": "", "D": [],
        "K": [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }


def jsonable(value: Any) -> Any:
    """A message as plain JSON values, arrays as nested lists."""
    if isinstance(value, BaseModel):
        return {name: jsonable(getattr(value, name)) for name in type(value).model_fields}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return value


@lru_cache(maxsize=None)
def message_schema(cls: type[Message]) -> dict[str, Any]:
    return lists_schema(cls.model_json_schema())


def lists_schema(schema: Any) -> Any:
    """A message's JSON schema with its array fields as (nested) lists of numbers, as ``jsonable`` writes them."""
    if isinstance(schema, dict):
        if ARRAY_MARKER in schema:
            return {"type": "array", "description": "n-d array as nested lists"}
        return {k: lists_schema(v) for k, v in schema.items()}
    if isinstance(schema, list):
        return [lists_schema(v) for v in schema]
    return schema


@dataclass
class ExportReport:
    written: dict[str, int] = field(default_factory=dict)
    undecodable: int = 0


def export_foxglove(source: str | Path, out: str | Path) -> ExportReport:
    reader = RecordingReader(source)
    reader.check_usable()
    out = Path(out)
    if out.resolve() == Path(source).resolve():
        raise RecordingError(out, "is the input; choose another output file")
    report = ExportReport()
    with open(out, "wb") as file:
        writer = Writer(file, compression=CompressionType.ZSTD)
        writer.start(profile="", library="chorus export foxglove")
        for name, values in reader.metadata.items():
            writer.add_metadata(name, values)
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}

        def channel(topic: str, schema_name: str, schema: dict[str, Any]) -> int:
            if schema_name not in schemas:
                schemas[schema_name] = writer.register_schema(schema_name, "jsonschema", json.dumps(schema).encode())
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, "json", schemas[schema_name])
            return channels[topic]

        def write(topic: str, schema_name: str, schema: dict[str, Any], body: dict[str, Any], log_ns: int,
                  publish_ns: int) -> None:
            writer.add_message(channel(topic, schema_name, schema), log_ns, json.dumps(body).encode(), publish_ns)
            report.written[topic] = report.written.get(topic, 0) + 1

        for recorded in reader.messages():
            cls: type[Message] = MESSAGE_TYPES[recorded.type_name]
            try:
                message = decode(recorded.payload, cls)
            except DecodeError:
                report.undecodable += 1
                continue
            times = (recorded.log_time_ns, recorded.publish_time_ns)
            if isinstance(message, CameraFrame):
                write(recorded.key, "foxglove.RawImage", RAW_IMAGE_SCHEMA, raw_image(message), *times)
                write(f"{recorded.key}/calibration", "foxglove.CameraCalibration", CALIBRATION_SCHEMA,
                      calibration(message), *times)
            else:
                write(recorded.key, f"chorus.{cls.type_name()}", message_schema(cls),
                      jsonable(message), *times)
        writer.finish()
    return report
