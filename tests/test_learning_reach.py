"""The learning pipeline, end to end, on the reach task (sim_service/tasks/reach.py): scripted
demonstrations recorded in process, a small camera Choice Policy trained for a few CPU minutes, and a
closed-loop evaluation on held-out seeds in which the policy's chunks go through the same chunking and
controller path as on the robot.

The target's place changes every episode and only the head camera shows it, so a policy that ignores
its images touches it in about a sixth of the episodes (the task's docstring); the threshold below is
far above that. The camera features also regress the target's position in training (an auxiliary
target, never an input): without it, 80 demonstrations and 30 epochs touched 0 of 12. What this catches and validation loss does not: misaligned recordings, normalisation,
chunk timing, the serving and controller path, and a policy that has stopped looking.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

from episodes.batch import DemoConfig, EvalConfig, evaluate_policy_episode, record_demonstration
from episodes.noise import NoiseConfig
from policy_service.looks import input_sensitivity
from policy_service.policy import Policy
from policy_service.train import train
from services.recording.episodes import DatasetReader
from tests.policy_helpers import tiny_config

DEMO_SEEDS = range(0, 80)
EVAL_SEEDS = range(1000, 1012)
RESOLUTION = 48
MIN_SUCCESSES = 8  # of 12; blind: about 2


def reach_config():
    return tiny_config(
        "choice", cameras={"head_rgb": "rgb"}, horizon=8, execute_steps=4,
        encoder={"trunk": "conv", "image_size": RESOLUTION, "conv_channels": [16, 32, 32], "conv_strides": [2, 2, 1],
                 "keypoints": 16, "camera_features": 32, "shift_px": 2, "state_noise": 0.02,
                 "auxiliary_keys": ["observation.scene.target"]},
        choice={"num_proposals": 2, "hidden": 128},
        train={"epochs": 30, "batch_size": 32, "lr": 1e-3, "warmup_steps": 20, "ema_decay": 0.95,
               "val_fraction": 0.1, "seed": 0})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("reach")
    config = DemoConfig(task="reach", out=root / "data", cameras=["head_rgb"], resolution=RESOLUTION,
                        noise=NoiseConfig(sigma_rad=0.01))
    demos = [record_demonstration(config, seed) for seed in DEMO_SEEDS]
    assert sum(d.committed for d in demos) >= 75, [d.line() for d in demos if not d.committed]
    train(root / "data", root / "run", reach_config(), log=lambda _: None, progress=False)
    return root


def test_a_camera_policy_trained_on_reach_demonstrations_touches_held_out_targets(trained):
    play = partial(evaluate_policy_episode, EvalConfig(task="reach", policy=trained / "run", max_episode_s=8.0))
    outcomes = [play(seed) for seed in EVAL_SEEDS]
    successes = sum(o.success for o in outcomes)
    assert successes >= MIN_SUCCESSES, [o.line() for o in outcomes]


def test_the_trained_policy_looks_swapping_the_image_changes_the_chunk(trained):
    reader = DatasetReader(trained / "data")
    first, second = (reader.load(i) for i in reader.episode_indices()[:2])
    targets = [np.asarray(e.arrays["observation.scene.target"][0, :2]) for e in (first, second)]
    assert np.linalg.norm(targets[0] - targets[1]) > 0.03  # the two episodes' targets differ
    policy = Policy.load(trained / "run")
    step = 10  # half a second in: the hand is on its way
    observation = {"observation.state": np.asarray(first.arrays["observation.state"][step]),
                   "observation.images.head_rgb": np.asarray(first.arrays["observation.images.head_rgb"][step])}
    swapped = {**observation, "observation.images.head_rgb": np.asarray(second.arrays["observation.images.head_rgb"][step])}
    assert np.abs(policy.predict(observation).chunk - policy.predict(swapped).chunk).max() > 0.05  # rad
    # The same over many frames, as `chorus policy looks` measures it.
    assert input_sensitivity(trained / "run", trained / "data", pairs=4, steps=4)["images_mean_rad"] > 0.01
