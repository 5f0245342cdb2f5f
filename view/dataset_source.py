"""An episode of a dataset replayed into the view, step by step on the ``step`` timeline and at its
steps' capture times."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from services.recording.episodes import TIMESTAMP, Episode
from view.logger import EVENT_LEVELS, ViewLogger, event_text
from view.timing import When

if TYPE_CHECKING:  # torch is imported only when a policy is given
    from view.policy_proposals import ProposalLogger

IMAGE_PREFIX = "observation.images."
SCENE_PREFIX = "observation.scene."
IMAGE_ENCODINGS = {"uint8": "rgb8", "float32": "depth32f", "uint16": "depth16mm"}


def replay_episode(logger: ViewLogger, episode: Episode, upper_body_joints: list[str],
                   policy: ProposalLogger | None = None) -> int:
    """Log every step of ``episode`` (whose state and action follow ``upper_body_joints``), and what
    ``policy`` proposes at its decision steps; the number of steps. Joints a dataset does not record
    (legs, waist) are drawn at the spec's default."""
    spec = logger.spec
    arrays = episode.arrays
    stamps = np.asarray(arrays[TIMESTAMP])
    state = arrays.get("observation.state")
    action = arrays.get("action")
    base_command = arrays.get("action.base")
    base_pose = arrays.get("observation.ground_truth.base_pose")  # position, quaternion w x y z
    images = {name[len(IMAGE_PREFIX):]: array for name, array in arrays.items() if name.startswith(IMAGE_PREFIX)}
    scene = {name[len(SCENE_PREFIX):]: array for name, array in arrays.items() if name.startswith(SCENE_PREFIX)}
    upper = np.array([spec.joint_names.index(name) for name in upper_body_joints], dtype=np.int64)
    positions = spec.default_positions()
    for step in range(len(episode)):
        when = When(int(stamps[step]), step=step)
        if state is not None:
            logger.joint_positions(upper_body_joints, state[step], when)
            positions[upper] = state[step]
            base = (base_pose[step][:3], base_pose[step][3:]) if base_pose is not None else None
            logger.robot_pose(positions, when, base)
            logger.camera_poses_from_model(list(images), when)
            if policy is not None:
                policy.step(step, positions, when, base)
        if action is not None:
            logger.joint_targets(upper_body_joints, action[step], when)
        if base_command is not None:
            logger.base_command(base_command[step], when)
        for name, array in images.items():
            logger.camera(name, np.asarray(array[step]), IMAGE_ENCODINGS[str(array.dtype)], when)
        for name, array in scene.items():
            logger.scene_object(name, array[step][:3], array[step][3:], when)
    meta = episode.meta
    for event in meta.events:
        # An event belongs to the first step at or after it (the end comes after the last step).
        step = min(int(np.searchsorted(stamps, event.stamp_ns)), len(episode) - 1)
        logger.event(event_text(meta.index, meta.task, event.kind, event.stage, event.success),
                     EVENT_LEVELS.get(event.kind, "INFO"), When(event.stamp_ns, step=step))
    logger.flush()
    return len(episode)
