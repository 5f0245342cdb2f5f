"""``chorus bench locomotion``: the service's per-tick cost (observation + policy, batch 1, numpy) and the
training loop's throughput with the default configuration (samples/s for the whole PPO loop, for its
rollout and update phases alone, and policy steps/s of the batched physics call alone)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from locomotion_service.observation import ObservationBuilder
from locomotion_service.policy import Policy, build_mlp, export_policy, load_policy
from robots import default_spec


def inference(policy: Policy, ticks: int = 2000) -> dict[str, float]:
    """Milliseconds per 100 Hz tick: one ObservationBuilder.step and one policy call on realistic inputs."""
    spec = default_spec()
    default = spec.default_positions()[spec.leg_indices]
    builder = ObservationBuilder(default)
    rng = np.random.default_rng(0)
    action = np.zeros(12)
    times = []
    for t in range(ticks + 100):
        q, v = default + rng.normal(0, 0.05, 12), rng.normal(0, 1.0, 12)
        quat, gyro = np.array([1.0, 0.0, 0.0, 0.0]), rng.normal(0, 0.1, 3)
        start = time.perf_counter()
        obs = builder.step(q, v, quat, gyro, (0.5, 0.0, 0.0, True), action)
        action = policy(obs)
        elapsed = time.perf_counter() - start
        if t >= 100:  # warm caches first
            times.append(elapsed * 1e3)
    times = np.array(times)
    return {"p50_ms": float(np.percentile(times, 50)), "p99_ms": float(np.percentile(times, 99)),
            "mean_ms": float(times.mean()), "ticks": ticks}


def default_size_policy(directory: Path) -> Policy:
    """An untrained policy of the training configuration's size (the cost does not depend on the weights)."""
    from locomotion_service.training.config import PPOConfig

    cfg = PPOConfig()
    return load_policy(export_policy(build_mlp(tuple(cfg.hidden), cfg.activation), directory, cfg.activation))


def training_throughput(iterations: int = 5) -> dict[str, float]:
    """The default TrainConfig's loop, after one warm-up iteration: samples per second of wall time."""
    from locomotion_service.training.config import TrainConfig
    from locomotion_service.training.train import Trainer

    cfg = TrainConfig()
    trainer = Trainer(cfg)
    trainer.run_iteration()
    rows = [trainer.run_iteration() for _ in range(iterations)]
    env = trainer.env
    steps = cfg.ppo.horizon * iterations
    targets = np.tile(env.default, (env.num, 1))
    start = time.perf_counter()
    for _ in range(steps):  # the batched physics call alone, holding the default pose
        env._physics(targets)
    physics = env.num * steps / (time.perf_counter() - start)
    env.close()
    samples = sum(cfg.env.num_envs * cfg.ppo.horizon for _ in rows)
    seconds = sum(cfg.env.num_envs * cfg.ppo.horizon / r["samples_per_s"] for r in rows)
    rollout = sum(cfg.env.num_envs * cfg.ppo.horizon / r["rollout_samples_per_s"] for r in rows)
    update = sum(cfg.env.num_envs * cfg.ppo.horizon / r["update_samples_per_s"] for r in rows)
    return {"samples_per_s": samples / seconds, "rollout_samples_per_s": samples / rollout,
            "physics_steps_per_s": physics,
            "update_samples_per_s": samples / update, "iterations": iterations, "envs": cfg.env.num_envs,
            "horizon": cfg.ppo.horizon, "epochs": cfg.ppo.epochs, "minibatches": cfg.ppo.minibatches}
