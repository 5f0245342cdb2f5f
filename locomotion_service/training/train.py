"""The training loop: rollouts of the batched environments, PPO updates, progress lines, checkpoints
(safetensors + JSON every checkpoint_every iterations and at the end) and resume.

A run directory holds config.json, progress.jsonl (one line an iteration), checkpoints/it_NNNNNN.* and
policy/ (the latest actor exported with locomotion_service.policy.export_policy, normaliser folded in,
loadable by the locomotion service). Resume restores everything the next iteration reads: networks,
Adam, normaliser, learning rate, torch and numpy generators, every environment's MuJoCo integration
state, randomised parameters, timers and observation history, so a resumed run continues bit for bit.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file as load_np, save_file as save_np
from safetensors.torch import load_file as load_torch, save_file as save_torch

from locomotion_service.policy import export_policy
from locomotion_service.training.config import TrainConfig
from locomotion_service.training.env import BatchedEnv
from locomotion_service.training.ppo import PPO


KEEP_CHECKPOINTS = 3  # about 10 MB each with the default networks and 128 environments


class Trainer:
    def __init__(self, cfg: TrainConfig) -> None:
        self.cfg = cfg
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        generator = torch.Generator().manual_seed(cfg.seed)
        self.env = BatchedEnv(cfg.env, cfg.reward, seed=cfg.seed)
        self.obs = self.env.reset()
        # its weights come from the global seed above
        self.ppo = PPO(cfg.ppo, generator, critic_size=self.env.critic_obs.shape[1])
        self.ppo.update_norms(self.obs, self.env.critic_obs)
        self.iteration = 0
        self.samples = 0
        self.train_time_s = 0.0  # wall time of all iterations, across resumes (the learning curve's x axis)
        self.episode_return = np.zeros(cfg.env.num_envs)
        self.episode_length = np.zeros(cfg.env.num_envs)
        self.finished_returns: list[float] = []
        self.finished_lengths: list[float] = []

    def run_iteration(self) -> dict:
        cfg, ppo, env = self.cfg.ppo, self.ppo, self.env
        T, N = cfg.horizon, env.num
        t0 = time.perf_counter()
        obs_buf = np.zeros((T, N, self.obs.shape[1]), dtype=np.float32)
        critic_buf = np.zeros((T, N, env.critic_obs.shape[1]), dtype=np.float32)
        act_buf = torch.zeros(T, N, 12)
        logp_buf, val_buf, mean_buf = torch.zeros(T, N), torch.zeros(T, N), torch.zeros(T, N, 12)
        log_std_old = ppo.model.log_std.detach().clone()
        rew_buf, done_buf, timeout_buf = torch.zeros(T, N), torch.zeros(T, N), torch.zeros(T, N)
        falls = 0
        term_sums: dict[str, float] = {}
        for t in range(T):
            action, logp, value = ppo.act(self.obs, env.critic_obs)
            obs_buf[t], critic_buf[t] = self.obs, env.critic_obs
            act_buf[t], logp_buf[t], val_buf[t], mean_buf[t] = action, logp, value, ppo.last_mean
            self.obs, reward, terminated, truncated, info = env.step(action.numpy().astype(np.float64))
            rew_buf[t] = torch.from_numpy(reward * cfg.reward_scale).float()
            done_buf[t] = torch.from_numpy((terminated | truncated).astype(np.float32))
            timeout_buf[t] = torch.from_numpy(truncated.astype(np.float32))
            falls += int(terminated.sum())
            for k, v in info["terms"].items():
                term_sums[k] = term_sums.get(k, 0.0) + float(v.mean())
            self.episode_return += reward
            self.episode_length += 1
            for i in np.flatnonzero(terminated | truncated):
                self.finished_returns.append(float(self.episode_return[i]))
                self.finished_lengths.append(float(self.episode_length[i]))
                self.episode_return[i] = self.episode_length[i] = 0.0
        t_rollout = time.perf_counter() - t0
        last_value = ppo.value(env.critic_obs)
        advantages, returns = ppo.gae(rew_buf, val_buf, done_buf, timeout_buf, last_value)
        t_update = time.perf_counter()
        stats = ppo.update(torch.from_numpy(obs_buf.reshape(T * N, -1)), torch.from_numpy(critic_buf.reshape(T * N, -1)),
                           act_buf.reshape(T * N, -1), logp_buf.reshape(-1), advantages.reshape(-1),
                           returns.reshape(-1), mean_buf.reshape(T * N, -1), log_std_old)
        t_update = time.perf_counter() - t_update
        ppo.update_norms(obs_buf.reshape(T * N, -1), critic_buf.reshape(T * N, -1))
        elapsed = time.perf_counter() - t0
        self.iteration += 1
        self.samples += T * N
        self.train_time_s += elapsed
        recent_r, recent_l = self.finished_returns[-100:], self.finished_lengths[-100:]
        row = {"iteration": self.iteration, "samples": self.samples, "time_s": self.train_time_s,
               "samples_per_s": T * N / elapsed,
               "rollout_samples_per_s": T * N / t_rollout, "update_samples_per_s": T * N / t_update,
               "mean_reward": float(rew_buf.mean()) / cfg.reward_scale,
               "falls": falls, "episode_return": float(np.mean(recent_r)) if recent_r else None,
               "episode_length_s": float(np.mean(recent_l)) * self.cfg.env.control_dt if recent_l else None,
               "action_std": float(ppo.model.log_std.detach().exp().mean()),
               **stats, **{f"r.{k}": v / T for k, v in term_sums.items()}}
        return row

    # -- checkpoints ---------------------------------------------------------------------------------

    def save(self, directory: Path) -> Path:
        directory.mkdir(parents=True, exist_ok=True)
        stem = directory / f"it_{self.iteration:06d}"
        tensors, ppo_meta = self.ppo.get_state()
        env_arrays, env_meta = self.env.get_state()
        trainer_arrays = {"episode_return": self.episode_return, "episode_length": self.episode_length,
                          "finished_returns": np.array(self.finished_returns[-100:]),
                          "finished_lengths": np.array(self.finished_lengths[-100:])}
        save_torch(tensors, str(stem) + ".ppo.safetensors")
        save_np({**{f"env.{k}": v for k, v in env_arrays.items()},
                 **{f"trainer.{k}": v for k, v in trainer_arrays.items()}}, str(stem) + ".env.safetensors")
        meta = {"iteration": self.iteration, "samples": self.samples, "train_time_s": self.train_time_s,
                "config": self.cfg.to_dict(),
                "ppo": ppo_meta, "env": env_meta}
        (Path(str(stem) + ".json")).write_text(json.dumps(meta, indent=1))
        (directory / "last.json").write_text(json.dumps({"checkpoint": stem.name}) + "\n")
        for old in sorted({p.name.split(".")[0] for p in directory.glob("it_*.json")})[:-KEEP_CHECKPOINTS]:
            for path in directory.glob(f"{old}.*"):
                path.unlink()
        return stem

    def load(self, directory: Path) -> None:
        name = json.loads((directory / "last.json").read_text())["checkpoint"]
        stem = directory / name
        meta = json.loads(Path(str(stem) + ".json").read_text())
        self.ppo.set_state(load_torch(str(stem) + ".ppo.safetensors"), meta["ppo"])
        arrays = load_np(str(stem) + ".env.safetensors")
        self.env.set_state({k[4:]: v for k, v in arrays.items() if k.startswith("env.")}, meta["env"])
        self.obs = self.env.obs
        self.episode_return = arrays["trainer.episode_return"].copy()
        self.episode_length = arrays["trainer.episode_length"].copy()
        self.finished_returns = list(arrays["trainer.finished_returns"])
        self.finished_lengths = list(arrays["trainer.finished_lengths"])
        self.iteration, self.samples, self.train_time_s = meta["iteration"], meta["samples"], meta["train_time_s"]

    def export(self, directory: Path, extra: dict | None = None) -> Path:
        metadata = {"iteration": self.iteration, "samples": self.samples, "seed": self.cfg.seed,
                    "gait_period_s": self.cfg.env.gait_period_s, **(extra or {})}
        return export_policy(self.ppo.model.export_actor(), directory, self.cfg.ppo.activation, metadata)


def _replaced(config: dict, overrides: dict) -> dict:
    """The values ``overrides`` replace in ``config`` (same nesting), so a stage can be undone on paper."""
    return {k: _replaced(config[k], v) if isinstance(v, dict) else config[k] for k, v in overrides.items()}


def _stop_on_sigterm() -> list:
    """SIGTERM (``kill PID``) ends the run after the current iteration, with its checkpoint saved. The
    returned list becomes non-empty then."""
    import signal
    import threading

    requested: list = []
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: requested.append(True))
    return requested


def train(out: str | Path, cfg: TrainConfig | None = None, minutes: float | None = None,
          iterations: int | None = None, resume: bool = False, overrides: dict | None = None, log=print) -> Trainer:
    """Train into the run directory ``out`` until ``minutes`` of wall time or ``iterations`` in total
    (the config's iterations when neither is given). With resume, the config is the run's own, with
    ``overrides`` applied from this iteration on (a new stage: say, a changed reward); each stage is
    recorded in stages.jsonl with the iteration it starts at, so the run can be repeated exactly."""
    out = Path(out)
    checkpoints = out / "checkpoints"
    if resume:
        if not (checkpoints / "last.json").is_file():
            raise FileNotFoundError(f"{out} has no checkpoint to resume from")
        cfg = TrainConfig.from_dict(json.loads((out / "config.json").read_text()))
        if overrides:
            replaced = _replaced(cfg.to_dict(), overrides)
            cfg = cfg.with_overrides(overrides)
            (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1) + "\n")
    else:
        if (checkpoints / "last.json").is_file():
            raise FileExistsError(f"{out} already holds a run; pass resume to continue it")
        cfg = cfg or TrainConfig()
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1) + "\n")
    trainer = Trainer(cfg)
    if resume:
        trainer.load(checkpoints)
        log(f"resumed {out} at iteration {trainer.iteration} ({trainer.samples} samples)")
        if overrides:
            with (out / "stages.jsonl").open("a") as stages:
                stages.write(json.dumps({"from_iteration": trainer.iteration, "overrides": overrides,
                                         "replaced": replaced}) + "\n")
            log(f"new stage from iteration {trainer.iteration}: {overrides}")
    stop = _stop_on_sigterm()
    target = iterations if iterations is not None else cfg.iterations
    deadline = time.monotonic() + minutes * 60 if minutes is not None else None
    progress = (out / "progress.jsonl").open("a")
    try:
        while trainer.iteration < target and (deadline is None or time.monotonic() < deadline) and not stop:
            row = trainer.run_iteration()
            progress.write(json.dumps(row) + "\n")
            progress.flush()
            ep = row["episode_length_s"]
            log(f"it {row['iteration']:5d}  {row['samples_per_s']:7.0f} samples/s  reward {row['mean_reward']:+.3f}  "
                f"episode {'-' if ep is None else f'{ep:5.1f}'} s  falls {row['falls']:3d}  "
                f"kl {row['kl']:.4f}  lr {row['learning_rate']:.1e}  std {row['action_std']:.3f}")
            if trainer.iteration % cfg.checkpoint_every == 0:
                trainer.save(checkpoints)
                trainer.export(out / "policy")
    finally:
        progress.close()
        trainer.save(checkpoints)
        trainer.export(out / "policy")
        trainer.env.close()
    return trainer
