"""PPO: a Gaussian actor (locomotion_service.policy.build_mlp, on normalised observations), a separate
critic on the privileged critic input (training/privileged.py: asymmetric actor-critic), GAE, the clipped objective, a few epochs of minibatches, an adaptive learning rate from the KL.

Observation normalisation: running mean/variance (float64), updated once per iteration from that
iteration's batch (so a rollout always uses one fixed normaliser); the critic has its own. Normalised observations are NOT
clipped, which lets export fold the normaliser into the first Linear layer exactly:
W' = W / std (per input), b' = b - W' @ mean, and the exported policy runs on raw clipped observations.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn as nn

from locomotion_service.observation import NUM_LEG_JOINTS, OBS_SIZE
from locomotion_service.policy import build_mlp
from locomotion_service.training.config import PPOConfig


class RunningNorm:
    def __init__(self, size: int, eps: float) -> None:
        self.mean, self.var, self.count, self.eps = np.zeros(size), np.ones(size), 0.0, eps

    def update(self, batch: np.ndarray) -> None:
        batch = np.asarray(batch, dtype=np.float64)
        n = batch.shape[0]
        mean, var = batch.mean(axis=0), batch.var(axis=0)
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta ** 2 * self.count * n / total
        self.mean, self.var, self.count = self.mean + delta * n / total, m2 / total, total

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var + self.eps)


class ActorCritic(nn.Module):
    def __init__(self, cfg: PPOConfig, critic_size: int) -> None:
        super().__init__()
        self.actor = build_mlp(tuple(cfg.hidden), cfg.activation)
        self.critic = build_mlp(tuple(cfg.critic_hidden), cfg.activation, inputs=critic_size, outputs=1)
        self.log_std = nn.Parameter(torch.full((NUM_LEG_JOINTS,), float(cfg.init_log_std)))
        with torch.no_grad():  # small initial actions: the robot starts at its default pose
            self.actor[-1].weight.mul_(0.01)
            self.actor[-1].bias.zero_()
        self.register_buffer("obs_mean", torch.zeros(OBS_SIZE))
        self.register_buffer("obs_std", torch.ones(OBS_SIZE))
        self.register_buffer("critic_mean", torch.zeros(critic_size))
        self.register_buffer("critic_std", torch.ones(critic_size))

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.obs_mean) / self.obs_std

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The actor's mean action."""
        return self.actor(self.normalise(obs))

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic((critic_obs - self.critic_mean) / self.critic_std).squeeze(-1)

    def export_actor(self) -> nn.Sequential:
        """The actor with the normaliser folded into its first layer: raw observations in."""
        actor = copy.deepcopy(self.actor).double()
        first = actor[0]
        std, mean = self.obs_std.double(), self.obs_mean.double()
        with torch.no_grad():
            w = first.weight / std[None, :]
            first.bias.copy_(first.bias - w @ mean)
            first.weight.copy_(w)
        return actor.float()


class PPO:
    def __init__(self, cfg: PPOConfig, generator: torch.Generator, critic_size: int) -> None:
        self.cfg = cfg
        self.model = ActorCritic(cfg, critic_size)
        self.norm = RunningNorm(OBS_SIZE, cfg.obs_norm_eps)
        self.critic_norm = RunningNorm(critic_size, cfg.obs_norm_eps)
        self.learning_rate = cfg.learning_rate
        # fused: one kernel for all parameters (the per-tensor loop cost ~20 ms a step here)
        # The KL rule adapts the actor's learning rate only: with 1470 inputs it settles near 1e-5..1e-4,
        # far too slow for the critic, which keeps its own fixed rate (group 1).
        actor = [p for name, p in self.model.named_parameters() if not name.startswith("critic.")]
        self.optimizer = torch.optim.Adam([{"params": actor, "lr": self.learning_rate},
                                           {"params": list(self.model.critic.parameters()),
                                            "lr": cfg.critic_learning_rate}], fused=True)
        self.generator = generator

    def update_norms(self, obs: np.ndarray, critic_obs: np.ndarray) -> None:
        self.norm.update(obs)
        self.critic_norm.update(critic_obs)
        self.model.obs_mean.copy_(torch.from_numpy(self.norm.mean).float())
        self.model.obs_std.copy_(torch.from_numpy(self.norm.std).float())
        self.model.critic_mean.copy_(torch.from_numpy(self.critic_norm.mean).float())
        self.model.critic_std.copy_(torch.from_numpy(self.critic_norm.std).float())

    @torch.no_grad()
    def act(self, obs: np.ndarray, critic_obs: np.ndarray):
        """Sampled actions, their log-probabilities and the values of (N, 1470) observations."""
        mean, value = self.model(torch.from_numpy(obs)), self.model.value(torch.from_numpy(critic_obs))
        std = self.model.log_std.exp()
        noise = torch.randn(mean.shape, generator=self.generator)
        action = mean + std * noise
        logp = self._logp(action, mean, self.model.log_std)
        self.last_mean = mean
        return action, logp, value

    @torch.no_grad()
    def value(self, critic_obs: np.ndarray) -> torch.Tensor:
        return self.model.value(torch.from_numpy(critic_obs))

    @staticmethod
    def _logp(action, mean, log_std):
        return (-0.5 * ((action - mean) / log_std.exp()) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)

    def gae(self, rewards, values, dones, timeouts, last_value):
        """(T, N) tensors; time-outs are bootstrapped with the value of their last observation."""
        cfg = self.cfg
        rewards = rewards + cfg.gamma * values * timeouts
        T = rewards.shape[0]
        advantages = torch.zeros_like(rewards)
        gae = torch.zeros_like(last_value)
        for t in reversed(range(T)):
            next_value = last_value if t == T - 1 else values[t + 1]
            not_done = 1.0 - dones[t]
            delta = rewards[t] + cfg.gamma * next_value * not_done - values[t]
            gae = delta + cfg.gamma * cfg.lam * not_done * gae
            advantages[t] = gae
        return advantages, advantages + values

    def update(self, obs, critic_obs, actions, logp_old, advantages, returns, mean_old,
               log_std_old) -> dict[str, float]:
        """mean_old (n, 12) and log_std_old (12,): the rollout policy, for the analytic Gaussian KL that
        drives the adaptive learning rate (the sample estimate is too noisy for it)."""
        cfg = self.cfg
        n = obs.shape[0]
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        normalised = self.model.normalise(obs)  # once, not every epoch: the normaliser is fixed here
        size = n // cfg.minibatches
        stats = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "kl": 0.0}
        count = 0
        for _ in range(cfg.epochs):
            order = torch.randperm(n, generator=self.generator)
            for b in range(cfg.minibatches):
                idx = order[b * size:(b + 1) * size]
                mean, value = self.model.actor(normalised[idx]), self.model.value(critic_obs[idx])
                log_std = self.model.log_std
                logp = self._logp(actions[idx], mean, log_std)
                ratio = torch.exp(logp - logp_old[idx])
                adv = advantages[idx]
                policy_loss = -torch.min(ratio * adv, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv).mean()
                value_loss = ((value - returns[idx]) ** 2).mean()
                entropy = (log_std + 0.5 * np.log(2 * np.pi * np.e)).sum()
                loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.model.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                with torch.no_grad():
                    std_old, std_new = log_std_old.exp(), log_std.exp()
                    kl = (log_std - log_std_old + (std_old ** 2 + (mean_old[idx] - mean) ** 2) / (2 * std_new ** 2)
                          - 0.5).sum(-1).mean().item()
                if cfg.desired_kl > 0:
                    if kl > 2.0 * cfg.desired_kl:
                        self.learning_rate = max(1e-5, self.learning_rate / 1.5)
                    elif 0.0 <= kl < 0.5 * cfg.desired_kl:
                        self.learning_rate = min(1e-2, self.learning_rate * 1.5)
                    self.optimizer.param_groups[0]["lr"] = self.learning_rate
                stats["policy_loss"] += policy_loss.item()
                stats["value_loss"] += value_loss.item()
                stats["entropy"] += entropy.item()
                stats["kl"] += kl
                count += 1
        return {k: v / count for k, v in stats.items()} | {"learning_rate": self.learning_rate,
                                                          "loss": stats["policy_loss"] / count
                                                          + cfg.value_coef * stats["value_loss"] / count}

    # -- checkpoints ---------------------------------------------------------------------------------

    def get_state(self) -> tuple[dict[str, torch.Tensor], dict]:
        tensors = {f"model.{k}": v.detach().clone().contiguous() for k, v in self.model.state_dict().items()}
        opt = self.optimizer.state_dict()
        for i, state in opt["state"].items():
            for k, v in state.items():
                tensors[f"optim.{i}.{k}"] = v.detach().clone().contiguous().reshape(v.shape)
        for name, norm in (("norm", self.norm), ("critic_norm", self.critic_norm)):
            tensors[f"{name}.mean"] = torch.from_numpy(norm.mean.copy())
            tensors[f"{name}.var"] = torch.from_numpy(norm.var.copy())
        tensors["torch_generator"] = self.generator.get_state()
        meta = {"learning_rate": self.learning_rate, "norm_count": self.norm.count,
                "critic_norm_count": self.critic_norm.count,
                "optim_param_groups": opt["param_groups"], "optim_keys": {str(i): list(s) for i, s in opt["state"].items()}}
        return tensors, meta

    def set_state(self, tensors: dict[str, torch.Tensor], meta: dict) -> None:
        self.model.load_state_dict({k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")})
        state = {int(i): {k: tensors[f"optim.{i}.{k}"].clone() for k in keys} for i, keys in meta["optim_keys"].items()}
        self.optimizer.load_state_dict({"state": state, "param_groups": meta["optim_param_groups"]})
        for name, norm in (("norm", self.norm), ("critic_norm", self.critic_norm)):
            norm.mean, norm.var = tensors[f"{name}.mean"].numpy().copy(), tensors[f"{name}.var"].numpy().copy()
            norm.count = meta[f"{name}_count"]
        self.generator.set_state(tensors["torch_generator"])
        self.learning_rate = meta["learning_rate"]
