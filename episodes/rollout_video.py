"""An MP4 of one in-process rollout: the head camera beside a third-person view (as ``chorus demo``'s
video), at the driver's 20 Hz, captioned with the stages reached so far, ending on a second that holds
the episode's outcome."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from episodes.demo import HEAD_CAMERA, THIRD_PERSON
from episodes.inprocess import EpisodeResult, camera_specs
from schemas.robot_spec import RobotSpec
from services.recording.video import Mp4Writer
from sim_service.simulation import Simulation

FPS = 20.0  # one frame per driver tick
CAPTION_PX = 28
OUTCOME_HOLD_S = 1.0


def outcome_text(result: EpisodeResult) -> str:
    if result.success:
        return "SUCCESS"
    reached = [s for s in result.stages if s != "failure"]
    why = f"failure: {result.failure}" if result.failure else "no success"
    return f"{why}; reached {', '.join(reached) if reached else 'no stage'}"


class RolloutVideo:
    """``watch`` for inprocess.play: each call renders one frame; ``finish`` writes the outcome and closes
    the file. ``height`` is the height of both pictures (even, for yuv420p)."""

    def __init__(self, path: Path, spec: RobotSpec, title: str, height: int = 240) -> None:
        if height % 2 or not 32 <= height <= 1080:
            raise ValueError(f"video height must be even and in [32, 1080] pixels, got {height}")
        self.path, self.title, self.height = path, title, height
        self.head = camera_specs(spec, [HEAD_CAMERA], height)[0]
        self.view_width = 2 * round(height * 2 / 3)  # 4:3
        self._font = ImageFont.load_default(size=12)
        self._writer: Mp4Writer | None = None
        self._last: np.ndarray | None = None

    def __call__(self, sim: Simulation, stages: dict[str, float]) -> None:
        view = THIRD_PERSON if THIRD_PERSON in sim.camera_names else "overview"
        pictures = np.concatenate([sim.render_spec_camera(self.head).image,
                                   sim.render_view(view, self.view_width, self.height)], axis=1)
        reached = ", ".join(f"{stage} {at:.1f} s" for stage, at in stages.items())
        self._last = pictures
        self._write(pictures, f"t {sim.data.time:5.1f} s   {reached}")

    def finish(self, result: EpisodeResult) -> int:
        """The outcome held for a second over the last picture; the frames written."""
        if self._last is not None:
            for _ in range(int(OUTCOME_HOLD_S * FPS)):
                self._write(self._last, outcome_text(result))
        if self._writer is None:
            return 0
        self._writer.close()
        return self._writer.frames

    def _write(self, pictures: np.ndarray, caption: str) -> None:
        frame = np.zeros((pictures.shape[0] + CAPTION_PX, pictures.shape[1], 3), np.uint8)
        frame[CAPTION_PX:] = pictures
        image = Image.fromarray(frame)
        draw = ImageDraw.Draw(image)
        draw.text((6, 1), self.title, fill=(255, 255, 255), font=self._font)
        draw.text((6, 14), caption, fill=(255, 220, 120), font=self._font)
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = Mp4Writer(self.path, FPS, frame.shape[1], frame.shape[0])
        self._writer.write(np.asarray(image))
