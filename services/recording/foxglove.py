"""``chorus export foxglove``: a recording re-encoded as JSON messages that Foxglove shows as they are.

Camera frames become ``foxglove.RawImage`` (rgb8; depth as 32FC1 metres or 16UC1 millimetres) on the
original key, plus ``foxglove.CameraCalibration`` on ``<key>/calibration`` from the intrinsics; every
other message keeps its own type, with arrays written as (nested) lists of numbers so that the plot
panel can read e.g. ``/chorus/sim0/state.position[3]``. Log and publish times are kept.

Each robot state also gives ``foxglove.FrameTransforms`` on ``chorus/<robot>/transforms``: world ->
``base``, and ``base`` -> each camera (named as its stream, the ``frame_id`` of its images) and each
end-effector, from the recorded joint positions through the robot's MJCF (``robots/kinematics.py``) and,
in simulation, the base's ground-truth pose. So Foxglove's 3D panel shows the robot's frames, and the
cameras' images in place, with no setup. A recording of another robot than the spec at hand gets no
transforms (the report says why).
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

from robots import DEFAULT_SPEC_PATH, load_spec
from robots.kinematics import RobotModel, rotation_quaternion, variant_for_base
from schemas.arrays import ARRAY_MARKER
from schemas.codec import DecodeError, decode
from schemas.messages import MESSAGE_TYPES, CameraFrame, Message, RobotState
from schemas.topics import Topics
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


_VECTOR3 = {"title": "foxglove.Vector3", "type": "object",
            "properties": {axis: {"type": "number"} for axis in "xyz"}}
_QUATERNION = {"title": "foxglove.Quaternion", "type": "object",
               "properties": {axis: {"type": "number"} for axis in "xyzw"}}
FRAME_TRANSFORMS_SCHEMA = {
    "title": "foxglove.FrameTransforms", "description": "An array of FrameTransform messages", "type": "object",
    "properties": {"transforms": {"type": "array", "items": {
        "title": "foxglove.FrameTransform", "description": "A transform between two reference frames in 3D space",
        "type": "object", "properties": {
            "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
            "translation": _VECTOR3, "rotation": _QUATERNION}}}},
}
WORLD_FRAME, BASE_FRAME = "world", "base"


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


def frame_transform(stamp_ns: int, parent: str, child: str, position: np.ndarray,
                    rotation: np.ndarray) -> dict[str, Any]:
    (x, y, z), (qw, qx, qy, qz) = position.tolist(), rotation_quaternion(rotation).tolist()
    return {"timestamp": foxglove_time(stamp_ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": x, "y": y, "z": z}, "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def frame_transforms(state: RobotState, robot: RobotModel) -> dict[str, Any]:
    """World -> base, then base -> every camera and end-effector, at the state's joint positions (and, in
    simulation, the base's ground-truth pose; a robot without one stays where its MJCF places it)."""
    truth = state.ground_truth
    robot.forward(state.position, None if truth is None else (truth.world_T_base.position,
                                                              truth.world_T_base.orientation))
    base_p, base_r = robot.base_pose()
    stamp = state.header.stamp_ns
    transforms = [frame_transform(stamp, WORLD_FRAME, BASE_FRAME, base_p, base_r)]
    for poses in (robot.camera_poses(), robot.end_effector_poses()):
        for name, position, rotation in zip(poses.names, poses.positions, poses.rotations):
            # base_T_frame = inverse(world_T_base) @ world_T_frame
            transforms.append(frame_transform(stamp, BASE_FRAME, name, base_r.T @ (position - base_p),
                                              base_r.T @ rotation))
    return {"transforms": transforms}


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


@dataclass(frozen=True)
class FoxgloveMessage:
    topic: str
    schema_name: str
    schema: dict[str, Any]
    body: dict[str, Any]


class FoxgloveConverter:
    """Chorus messages as the Foxglove messages they become (module docstring), for a file or a live
    server alike. ``spec_path`` names the robot spec, and so the MJCF, the robot states were made with:
    states of another spec get no transforms, and ``no_transforms`` says why."""

    def __init__(self, spec_path: str | Path = DEFAULT_SPEC_PATH) -> None:
        self.spec_path = spec_path
        self.spec = load_spec(spec_path)
        self.no_transforms: str | None = None
        self._robots: dict[bool, RobotModel] = {}  # by floating base: a bolted and a free robot differ

    def convert(self, key: str, message: Message) -> list[FoxgloveMessage]:
        if isinstance(message, CameraFrame):
            return [FoxgloveMessage(key, "foxglove.RawImage", RAW_IMAGE_SCHEMA, raw_image(message)),
                    FoxgloveMessage(f"{key}/calibration", "foxglove.CameraCalibration", CALIBRATION_SCHEMA,
                                    calibration(message))]
        cls = type(message)
        converted = [FoxgloveMessage(key, f"chorus.{cls.type_name()}", message_schema(cls), jsonable(message))]
        if isinstance(message, RobotState):
            transforms = self._transforms(message)
            if transforms is not None:
                converted.append(FoxgloveMessage(Topics(key.split("/")[1]).frame_transforms,
                                                 "foxglove.FrameTransforms", FRAME_TRANSFORMS_SCHEMA, transforms))
        return converted

    def _transforms(self, state: RobotState) -> dict[str, Any] | None:
        if state.robot_spec_hash != self.spec.hash:
            self.no_transforms = (f"robot states carry robot spec hash {state.robot_spec_hash}, not {self.spec.name}'s "
                                  f"{self.spec.hash} ({self.spec_path}); pass the spec they were made with")
            return None
        floating = state.base_mode != "fixed"
        if floating not in self._robots:
            self._robots[floating] = RobotModel(self.spec, variant_for_base(self.spec, self.spec_path, floating))
        return frame_transforms(state, self._robots[floating])


@dataclass
class ExportReport:
    written: dict[str, int] = field(default_factory=dict)
    undecodable: int = 0
    no_transforms: str | None = None  # why some robot states gave no FrameTransforms


def export_foxglove(source: str | Path, out: str | Path, spec_path: str | Path = DEFAULT_SPEC_PATH) -> ExportReport:
    """``spec_path``: the robot spec (and so the MJCF) the recording was made with, for its frames."""
    reader = RecordingReader(source)
    reader.check_usable()
    out = Path(out)
    if out.resolve() == Path(source).resolve():
        raise RecordingError(out, "is the input; choose another output file")
    report = ExportReport()
    converter = FoxgloveConverter(spec_path)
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

        for recorded in reader.messages():
            cls: type[Message] = MESSAGE_TYPES[recorded.type_name]
            try:
                message = decode(recorded.payload, cls)
            except DecodeError:
                report.undecodable += 1
                continue
            for out_message in converter.convert(recorded.key, message):
                writer.add_message(channel(out_message.topic, out_message.schema_name, out_message.schema),
                                   recorded.log_time_ns, json.dumps(out_message.body).encode(), recorded.publish_time_ns)
                report.written[out_message.topic] = report.written.get(out_message.topic, 0) + 1
        writer.finish()
    report.no_transforms = converter.no_transforms
    return report
