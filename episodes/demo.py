"""``chorus demo`` (and ``make demo``): the whole stack on this machine doing a task, watched live.

Simulator, whole-body controller, the driver (the scripted operator, or a trained policy) and the
episode recorder run as supervised processes over Zenoh; by default in lockstep (the simulator is the
clock, so the episode plays out the same on a loaded laptop as on a fast workstation), or in real time
as on a robot. A live table shows every service; at the end ``OUT/demo.mp4`` has the head camera beside
a third-person view, and ``OUT/dataset`` the recorded episodes.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import numpy as np
from PIL import Image

from schemas.messages import CameraFrame
from schemas.topics import Topics
from services.bus import Bus, Received
from services.recording.video import Mp4Writer

HEAD_CAMERA = "head_rgb"
THIRD_PERSON = "third_person"


class SideBySideVideo:
    """Every head-camera frame beside the newest third-person frame at or before it, scaled to the
    same height. Frames arrive on Zenoh's thread and are only queued there; a thread of its own
    encodes them."""

    def __init__(self, bus: Bus, topics: Topics, path: Path, fps: float, height: int) -> None:
        self.path, self.fps, self.height = path, fps, height
        self.frames = 0
        self._queue: queue.Queue[CameraFrame | None] = queue.Queue()
        self._writer: Mp4Writer | None = None
        self._view: np.ndarray | None = None
        self._thread = threading.Thread(target=self._encode, name="demo-video", daemon=True)
        self._thread.start()
        for camera in (HEAD_CAMERA, THIRD_PERSON):
            bus.subscriber(topics.camera(camera), CameraFrame, callback=self._on_frame)

    def _on_frame(self, received: Received) -> None:
        self._queue.put(received.message)

    def _scaled(self, image: np.ndarray) -> np.ndarray:
        width = int(round(image.shape[1] * self.height / image.shape[0]))
        width += width % 2
        return np.asarray(Image.fromarray(image).resize((width, self.height), Image.BILINEAR))

    def _encode(self) -> None:
        while (frame := self._queue.get()) is not None:
            image = self._scaled(frame.image)
            if frame.camera == THIRD_PERSON:
                self._view = image
                continue
            if self._view is None:
                continue  # the first head frames, before the view has been drawn
            both = np.concatenate([image, self._view], axis=1)
            if self._writer is None:
                self._writer = Mp4Writer(self.path, self.fps, both.shape[1], both.shape[0])
            self._writer.write(both)
            self.frames += 1

    def close(self) -> int:
        """Encode what is queued and finish the file; the number of frames written."""
        self._queue.put(None)
        self._thread.join(timeout=60)
        if self._writer is not None:
            self._writer.close()
        return self.frames
