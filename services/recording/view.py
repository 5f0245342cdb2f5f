"""``chorus data view``: an MP4 of one episode, its cameras side by side with the step's actions, stage
and outcome written underneath, at the episode's own rate."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from services.recording.assembler import BASE_FIELDS
from services.recording.episodes import TIMESTAMP, DatasetReader, Episode
from services.recording.video import Mp4Writer

IMAGE_PREFIX = "observation.images."
MIN_TILE_HEIGHT = 192  # small camera images are scaled up (nearest) so the text stays readable
LINE_HEIGHT = 15


def _to_rgb(image: np.ndarray, depth_max: float) -> np.ndarray:
    if image.ndim == 3:
        return np.asarray(image, dtype=np.uint8)
    gray = np.clip(np.asarray(image, dtype=np.float32) / depth_max, 0.0, 1.0)
    return np.repeat((gray * 255).astype(np.uint8)[..., None], 3, axis=2)


def _scaled(image: np.ndarray, height: int) -> np.ndarray:
    factor = max(1, -(-height // image.shape[0]))
    return image.repeat(factor, axis=0).repeat(factor, axis=1)


def _text_lines(episode: Episode, step: int, groups: dict[str, int], cameras: list[str]) -> list[str]:
    meta = episode.meta
    t = (int(episode.arrays[TIMESTAMP][step]) - meta.start_ns) / 1e9
    strategy = meta.strategy if isinstance(meta.strategy, str) or meta.strategy is None else json.dumps(meta.strategy)
    outcome = {True: "success", False: "failure", None: "outcome unknown"}[meta.success]
    lines = [
        f"episode {meta.index}  task {meta.task}  strategy {strategy}  {outcome}",
        f"t {t:6.2f} s  step {step + 1}/{len(episode)}  stage {episode.stage_at(step) or '-'}  ({', '.join(cameras)})",
    ]
    action = np.asarray(episode.arrays["action"][step]) if "action" in episode.arrays else None
    if action is not None:
        start = 0
        for group, count in groups.items():
            values = " ".join(f"{v:+.2f}" for v in action[start:start + count])
            lines.append(f"{group:<11} {values}")
            start += count
    if "action.base" in episode.arrays:
        base = np.asarray(episode.arrays["action.base"][step])
        lines.append("base        " + "  ".join(f"{name} {value:+.2f}" for name, value in zip(BASE_FIELDS, base)))
    return lines


def render_episode(dataset: DatasetReader, index: int, out: str | Path) -> int:
    """Write the MP4; returns the number of frames."""
    episode = dataset.load(index)
    cameras = sorted(k[len(IMAGE_PREFIX):] for k in episode.arrays if k.startswith(IMAGE_PREFIX))
    depth_max = {c: max(float(np.max(episode.arrays[IMAGE_PREFIX + c])), 1e-6) for c in cameras
                 if episode.arrays[IMAGE_PREFIX + c].ndim == 3}  # [T, H, W]: a depth image
    groups = dataset.meta.robot.upper_body_groups
    font = ImageFont.load_default(12)
    tile_height = max([MIN_TILE_HEIGHT] + [episode.arrays[IMAGE_PREFIX + c].shape[1] for c in cameras])

    def frame(step: int) -> np.ndarray:
        tiles = [_scaled(_to_rgb(episode.arrays[IMAGE_PREFIX + c][step], depth_max.get(c, 1.0)), tile_height)
                 for c in cameras]
        tiles = [np.pad(t, ((0, tile_height - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
        top = np.concatenate(tiles, axis=1) if tiles else np.zeros((0, 640, 3), np.uint8)
        lines = _text_lines(episode, step, groups, cameras)
        width = max(top.shape[1], 640)
        panel = Image.new("RGB", (width, LINE_HEIGHT * len(lines) + 8))
        draw = ImageDraw.Draw(panel)
        for row, line in enumerate(lines):
            draw.text((6, 4 + row * LINE_HEIGHT), line, fill=(235, 235, 235), font=font)
        top = np.pad(top, ((0, 0), (0, width - top.shape[1]), (0, 0)))
        image = np.concatenate([top, np.asarray(panel)], axis=0)
        return np.pad(image, ((0, image.shape[0] % 2), (0, image.shape[1] % 2), (0, 0)))

    first = frame(0)
    with Mp4Writer(out, episode.meta.rate_hz, first.shape[1], first.shape[0]) as video:
        video.write(first)
        for step in range(1, len(episode)):
            video.write(frame(step))
    return len(episode)
