"""How closely a policy reproduces its demonstrations where contact needs it, open loop: the hands'
positions (forward kinematics of the predicted joint targets) against the demonstrated ones at each step
of a chunk, which arm the first chunk of each episode moves, and (for a camera policy with an auxiliary
head) how far its camera features place the object they were taught to locate.

Validation MSE averages every joint and step in normalised units; a slide that presses 4-8 mm below the
touch fails on errors that average away there. Both figures here are in metres and per decision, on any
episode dataset with the inputs the policy reads (its own training episodes show whether it fits them at
all; held-out ones, whether it generalises)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from policy_service.dataset import observation_keys, split_episodes, to_tensors
from policy_service.derived import DERIVED_KEYS, STATE_KEY, episode_inputs
from policy_service.policy import Policy
from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from schemas.robot_spec import RobotSpec
from services.recording.episodes import DatasetReader
from sim_service.tasks import TASKS
from wbc_service.ik import ArmIK

HANDS = ("left_hand", "right_hand")
MOVED_M = 0.01  # a first chunk "moves an arm" when that hand travels at least this far


class HandKinematics:
    """base_T_hand positions of upper-body joint vectors (the recorded action's layout)."""

    def __init__(self, spec: RobotSpec, task: str) -> None:
        self.spec = spec
        self.ik = ArmIK(spec, variant_path(DEFAULT_SPEC_PATH, spec, TASKS[task].variant))

    def positions(self, upper_body: np.ndarray) -> np.ndarray:
        """[T, 2, 3]: the left and right hands' positions for each row of ``upper_body`` [T, 29]."""
        out = np.empty((len(upper_body), len(HANDS), 3))
        q = np.zeros(len(self.spec.joints))
        for row, targets in enumerate(upper_body):
            q[self.spec.upper_body_indices] = targets
            frames = self.ik.forward(q)
            out[row] = [frames[hand][:3, 3] for hand in HANDS]
        return out


def hand_fit(run: str | Path, data: str | Path, episodes: int = 20, stride: int = 10, held_out: bool = False) -> dict:
    """Hand position errors (m) by chunk step, pooled over both hands, every ``stride``-th window of the
    first ``episodes`` episodes (with ``held_out``, of those the run held out from its training on this
    dataset); and in how many of them the first chunk that moves an arm moves the same hand furthest as
    the demonstration does over those steps."""
    policy = Policy.load(run)
    keys = observation_keys(policy.config)
    reader = DatasetReader(data)
    indices = reader.episode_indices()
    indices = (split_episodes(indices, policy.config)[0] if held_out else indices)[:episodes]
    if not indices:
        raise ValueError(f"{data}: no episodes")
    missing = sorted({k if k not in DERIVED_KEYS else STATE_KEY for k in keys} - set(reader.episode_meta(indices[0]).arrays))
    if missing:
        raise ValueError(f"{data}: episodes have no {missing}, which the policy reads")
    action_key = policy.config.action_keys[0]
    horizon, executed = policy.config.horizon, policy.config.execute_steps
    hands = HandKinematics(default_spec(), reader.episode_meta(indices[0]).task)
    estimated = policy.config.encoder.auxiliary_keys[0] if policy.network.auxiliary is not None else None
    errors: list[np.ndarray] = []  # [2 hands, horizon] per window
    misplaced: list[np.ndarray] = []  # the camera features' estimate of the auxiliary target's xyz, minus the truth
    agree = 0
    for index in indices:
        episode = reader.load(index)
        inputs = episode_inputs(episode, keys)
        demonstrated = hands.positions(np.asarray(episode.arrays[action_key], np.float64))
        steps = len(demonstrated)
        for t in range(0, steps, stride):
            observation = {k: np.asarray(inputs[k][t]) for k in keys}
            predicted = hands.positions(policy.predict(observation).chunk)
            rows = np.minimum(np.arange(t, t + horizon), steps - 1)
            errors.append(np.linalg.norm(predicted - demonstrated[rows], axis=-1).T)
            if estimated is not None and estimated in episode.arrays:
                misplaced.append(_auxiliary_estimate(policy, observation)[:3] - np.asarray(episode.arrays[estimated][t][:3]))
        agree += _first_moves_agree(policy, inputs, keys, demonstrated, hands, executed)
    by_step = np.concatenate(errors, axis=0)  # [windows * 2, horizon]
    result = {"episodes": len(indices), "windows": len(errors), "horizon": horizon, "execute_steps": executed,
              "median_m": np.median(by_step, axis=0).tolist(), "p90_m": np.percentile(by_step, 90, axis=0).tolist(),
              "first_move_agrees": agree}
    if misplaced:
        offsets = np.array(misplaced)
        distance = np.linalg.norm(offsets, axis=-1)
        result["auxiliary"] = {"key": estimated, "median_m": float(np.median(distance)),
                               "p90_m": float(np.percentile(distance, 90)),
                               "axis_median_m": np.median(np.abs(offsets), axis=0).tolist()}
    return result


@torch.no_grad()
def _auxiliary_estimate(policy: Policy, observation: dict[str, np.ndarray]) -> np.ndarray:
    """What the camera features say the auxiliary target is (training-only head), in its own units."""
    network = policy.network
    batch = to_tensors({k: v[None] for k, v in observation.items()}, policy.config, network.device)
    feature = network.encode(batch["observation"])
    standardized = network.auxiliary(feature[:, :network.encoder.camera_features])[0]
    normalizer = network.auxiliary_normalizer
    return (standardized * normalizer.std + normalizer.mean).cpu().numpy()


def _first_moves_agree(policy: Policy, inputs: dict, keys: list[str], demonstrated: np.ndarray,
                       hands: HandKinematics, executed: int) -> bool:
    """At the demonstration's first move (a hand leaving its start by MOVED_M within ``executed``
    steps), does the policy's chunk from that step move the same hand furthest? (Which hand starts
    decides where the plate goes.)"""
    travel = np.linalg.norm(demonstrated - demonstrated[0], axis=-1).max(axis=-1)  # [T]
    if not (travel >= MOVED_M).any():
        return True
    t = max(0, int(np.argmax(travel >= MOVED_M)) - executed + 1)
    window = demonstrated[t:t + executed]
    chunk = hands.positions(policy.predict({k: np.asarray(inputs[k][t]) for k in keys}).chunk[:executed])
    demo_travel = np.linalg.norm(window - window[0], axis=-1).max(axis=0)
    policy_travel = np.linalg.norm(chunk - demonstrated[t], axis=-1).max(axis=0)
    return int(np.argmax(demo_travel)) == int(np.argmax(policy_travel))
