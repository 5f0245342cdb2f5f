"""The robot's camera for the headset: frames made small enough for the link, and the binary message
that carries one to the page.

A frame goes to the page as one binary websocket message::

    4 bytes   big-endian length N of the JSON header
    N bytes   JSON header: {"camera", "seq", "stamp_ns", "width", "height", "age_ms"}
    the rest  the image, JPEG

``age_ms`` is how old the frame was when the server sent it (wall clock of the capture, from the
frame's header, to the send), so the page measures the latency it shows without needing its clock to
agree with the robot's: age at send + half the acknowledgement's round trip + its own decode and draw.
"""

from __future__ import annotations

import io
import json
import struct
from dataclasses import dataclass

import numpy as np
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field

HEADER_LENGTH = struct.Struct(">I")


class CameraLimits(BaseModel):
    """What the page gets at most: a frame rate, a width (taller images keep their aspect), a JPEG quality."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    max_fps: float = Field(default=30.0, gt=0, le=120, description="frames a second sent to the page at most")
    max_width: int = Field(default=640, ge=16, le=4096, description="wider frames are scaled down to this width")
    jpeg_quality: int = Field(default=80, ge=10, le=95)


@dataclass(frozen=True)
class CameraImage:
    """One RGB frame as the server holds it until it is sent (the newest replaces any unsent one)."""

    camera: str
    seq: int
    stamp_ns: int
    capture_wall_ns: int  # wall clock (time.time_ns) of the capture
    image: np.ndarray  # uint8 (height, width, 3)


def encode_jpeg(image: np.ndarray, limits: CameraLimits) -> tuple[bytes, int, int]:
    """The image as JPEG, scaled down to ``limits.max_width`` if wider; returns (bytes, width, height)."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an rgb8 image, uint8 of shape (height, width, 3); got {image.dtype} {image.shape}")
    picture = Image.fromarray(np.ascontiguousarray(image), mode="RGB")
    if picture.width > limits.max_width:
        height = max(1, round(picture.height * limits.max_width / picture.width))
        picture = picture.resize((limits.max_width, height), Image.Resampling.BILINEAR)
    out = io.BytesIO()
    picture.save(out, format="JPEG", quality=limits.jpeg_quality)
    return out.getvalue(), picture.width, picture.height


def frame_packet(frame: CameraImage, jpeg: bytes, width: int, height: int, age_ms: float) -> bytes:
    header = json.dumps({"camera": frame.camera, "seq": frame.seq, "stamp_ns": frame.stamp_ns, "width": width,
                         "height": height, "age_ms": round(age_ms, 3)}).encode()
    return HEADER_LENGTH.pack(len(header)) + header + jpeg


def parse_frame_packet(packet: bytes) -> tuple[dict, bytes]:
    """The header and the JPEG of a packet (what the page does, for tests and tools)."""
    if len(packet) < HEADER_LENGTH.size:
        raise ValueError(f"frame packet of {len(packet)} bytes is shorter than its length prefix")
    (length,) = HEADER_LENGTH.unpack_from(packet)
    end = HEADER_LENGTH.size + length
    if end > len(packet):
        raise ValueError(f"frame packet header claims {length} bytes; only {len(packet) - HEADER_LENGTH.size} follow")
    return json.loads(packet[HEADER_LENGTH.size:end]), packet[end:]
