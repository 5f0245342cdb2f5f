"""MP4 files from RGB frames (PyAV, which ships FFmpeg with x264 and SVT-AV1)."""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np

# SVT-AV1 prints its configuration banner to stderr unless told to log errors only.
os.environ.setdefault("SVT_LOG", "1")

CODEC_NAMES = {"libx264": "h264", "libsvtav1": "av1"}  # encoder -> codec name as decoders report it


class Mp4Writer:
    """Frames at a constant rate: frame i is shown at i / fps. yuv420p needs even width and height."""

    def __init__(self, path: str | Path, fps: float, width: int, height: int, codec: str = "libx264",
                 gop: int | None = None) -> None:
        if codec not in CODEC_NAMES:
            raise ValueError(f"unknown video codec {codec!r}; allowed: {', '.join(CODEC_NAMES)}")
        if width % 2 or height % 2:
            raise ValueError(f"{width}x{height} video: width and height must be even for yuv420p")
        self.path = Path(path)
        self.width, self.height = width, height
        self.frames = 0
        self._container = av.open(str(self.path), "w")
        self._stream = self._container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
        self._stream.width, self._stream.height, self._stream.pix_fmt = width, height, "yuv420p"
        options: dict[str, Any] = {"crf": "30"} if codec == "libsvtav1" else {"crf": "20", "preset": "veryfast"}
        if gop is not None:
            options["g"] = str(gop)
        self._stream.options = options

    def write(self, rgb: np.ndarray) -> None:
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise ValueError(f"frame must be uint8 {(self.height, self.width, 3)}, got {rgb.dtype} {rgb.shape}")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
