"""A policy run open loop over a dataset episode, shown beside it: at its decision steps the chunk it
would execute and, for a Choice Policy, its K proposals (as end-effector paths in 3D, as the joint
targets each proposes next, and as a K×T×A tensor), their predicted MSE scores and the selected head."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from policy_service.dataset import observation_keys
from policy_service.derived import DERIVED_KEYS, STATE_KEY, episode_inputs
from policy_service.policy import Policy, Prediction
from services.recording.episodes import Episode
from view import entities
from view.logger import ViewLogger
from view.timing import When

# Proposal k is drawn in PALETTE[k % len]; the executed one thicker.
PALETTE = np.array([[230, 159, 0], [86, 180, 233], [0, 158, 115], [240, 228, 66], [0, 114, 178], [213, 94, 0],
                    [204, 121, 167], [120, 120, 120]], dtype=np.uint8)
PATH_RADIUS_M = 0.002
SELECTED_RADIUS_M = 0.006


class PolicyError(ValueError):
    """A policy that cannot be loaded, or an episode it cannot read."""


def load_policy(path: Path) -> Policy:
    from policy_service.checkpoint import CheckpointError

    try:
        return Policy.load(path)
    except (CheckpointError, OSError, ValueError) as error:
        raise PolicyError(f"--policy {path}: not a policy this build loads ({error})") from None


def policy_inputs(policy: Policy, episode: Episode) -> dict[str, np.ndarray]:
    """The episode's arrays the policy observes, per step (derived ones computed)."""
    keys = observation_keys(policy.config)
    missing = sorted({key if key not in DERIVED_KEYS else STATE_KEY for key in keys} - set(episode.arrays))
    if missing:
        raise PolicyError(f"episode {episode.meta.index} has no {', '.join(missing)}, which the policy reads "
                          f"(collect with its cameras: {', '.join(policy.cameras)})")
    return episode_inputs(episode, keys)


class ProposalLogger:
    """Predicts at every ``every``-th step of an episode whose ``inputs`` it is given."""

    def __init__(self, logger: ViewLogger, policy: Policy, upper_body_joints: list[str],
                 inputs: dict[str, np.ndarray], every: int) -> None:
        self.logger = logger
        self.policy = policy
        self.inputs = inputs
        self.every = every
        self.action = policy.action_slices()["action"]
        self.upper = np.array([logger.spec.joint_names.index(name) for name in upper_body_joints], dtype=np.int64)
        self.upper_names = upper_body_joints
        self.proposals = policy.config.choice.num_proposals if policy.config.policy == "choice" else 0
        self.logged = 0

    def log_static(self) -> None:
        rec = self.logger.rec
        for k in range(self.proposals):
            rec.log(entities.policy_score(k), rr.SeriesLines(names=f"proposal {k}", colors=PALETTE[k % len(PALETTE)]),
                    static=True)
            for name in self.upper_names:
                rec.log(entities.joint_proposal(name, k), rr.SeriesLines(
                    names=f"proposal {k}", colors=PALETTE[k % len(PALETTE)], widths=0.5), static=True)
        rec.log(entities.POLICY_SELECTED, rr.SeriesPoints(names="selected proposal", marker_sizes=3.0), static=True)

    def step(self, step: int, positions: np.ndarray, when: When,
             world_T_base: tuple[np.ndarray, np.ndarray] | None) -> Prediction | None:
        """At a decision step, predict from the step's observation and log it; ``positions``: the full joint
        vector at this step."""
        if step % self.every:
            return None
        prediction = self.policy.predict({key: np.asarray(values[step]) for key, values in self.inputs.items()})
        logger = self.logger
        chunks = (prediction.proposals[:, :, self.action] if prediction.proposals is not None
                  else prediction.chunk[None, :, self.action])
        paths = self._hand_paths(chunks, positions, world_T_base)  # [K, E, T, 3]
        selected = prediction.index if prediction.index is not None else 0
        strips, colors, radii, labels = [], [], [], []
        for k, proposal_paths in enumerate(paths):
            for path in proposal_paths:
                strips.append(path)
                colors.append(PALETTE[k % len(PALETTE)])
                radii.append(SELECTED_RADIUS_M if k == selected else PATH_RADIUS_M)
                labels.append(f"proposal {k}" if prediction.scores is not None else "chunk")
        when.set_on(logger.rec)
        logger.rec.log(entities.POLICY_PATHS, rr.LineStrips3D(strips, colors=colors, radii=radii, labels=labels))
        if prediction.proposals is not None:
            logger.rec.log(entities.POLICY_PROPOSALS, rr.Tensor(prediction.proposals,
                                                                dim_names=["proposal", "step", "action"]))
            for k, (score, chunk) in enumerate(zip(prediction.scores, chunks)):
                logger.columns.scalar(entities.policy_score(k), when, score)
                for name, value in zip(self.upper_names, chunk[0]):
                    logger.columns.scalar(entities.joint_proposal(name, k), when, value)
            logger.columns.scalar(entities.POLICY_SELECTED, when, selected)
        self.logged += 1
        return prediction

    def _hand_paths(self, chunks: np.ndarray, positions: np.ndarray,
                    world_T_base: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        """[K, E, T, 3] world positions of the end effectors along each chunk (joints it does not command
        stay where they are)."""
        robot = self.logger.robot
        count, steps = chunks.shape[:2]
        out = np.empty((count, len(robot.end_effector_sites), steps, 3))
        joints = positions.copy()
        for k in range(count):
            for t in range(steps):
                joints[self.upper] = chunks[k, t]
                out[k, :, t] = robot.end_effector_positions(joints, world_T_base)
        return out
