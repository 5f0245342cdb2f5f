"""Training a policy from an episode dataset: AdamW with warm-up and cosine decay, an EMA of the weights,
validation on held-out episodes after every epoch, and a checkpoint after every epoch to resume from.

Each epoch's shuffle and noise come from (seed, epoch) alone, so a run is reproducible from its seed,
and a resumed run continues exactly as an uninterrupted one would.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from policy_service.checkpoint import (PolicyMeta, build_network, load_training, restore_training, save_policy,
                                       save_training)
from policy_service.choice import masked_mse
from policy_service.config import PolicyConfig
from policy_service.dataset import PolicyData
from policy_service.device import device_record, resolve_device
from policy_service.ema import EMA
from policy_service.network import PolicyNetwork

METRICS_FILE = "metrics.jsonl"


@dataclass
class TrainResult:
    run: Path
    epochs: int
    metrics: list[dict[str, Any]] = field(default_factory=list)  # one row per epoch trained in this call


def learning_rate(step: int, total: int, config: PolicyConfig) -> float:
    """Linear warm-up, then cosine decay to zero at the last step, ``total``."""
    train = config.train
    if step < train.warmup_steps:
        return train.lr * (step + 1) / train.warmup_steps
    progress = (step - train.warmup_steps) / max(1, total - train.warmup_steps)
    return train.lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def epoch_seed(seed: int, epoch: int) -> int:
    return seed * 1_000_003 + epoch


@torch.no_grad()
def validate(network: PolicyNetwork, data: PolicyData, batch_size: int = 64) -> dict[str, Any]:
    """Held-out metrics, in normalised action units: the loss, the MSE of the executed chunk and, for
    Choice, each proposal's MSE, how often each wins, and how well the scores predict the true MSE."""
    sampler = data.val
    if sampler is None:
        return {}
    count = min(len(sampler), data.config.train.max_val_samples)
    indices = np.unique(np.linspace(0, len(sampler) - 1, count).astype(np.int64))
    device = network.device
    generator = torch.Generator(device=device).manual_seed(0)  # a generator draws only on its own device
    sums: dict[str, float] = {"loss": 0.0, "mse": 0.0}
    errors, scores, means = [], [], []
    for start in range(0, len(indices), batch_size):
        batch = data.batch(sampler, indices[start:start + batch_size], device)
        observation, action, valid = batch["observation"], batch["action"], batch["valid"]
        rows = len(action)
        sums["loss"] += float(network.loss(observation, action, valid, generator).total) * rows
        chosen = network.act(observation, generator=generator)
        sums["mse"] += float(network.normalized_mse(chosen.chunk, action, valid).sum())
        if chosen.proposals is not None:
            normalize = network.action_normalizer
            errors.append(masked_mse(normalize(chosen.proposals), normalize(action).unsqueeze(1), valid))
            scores.append(chosen.scores)
            means.append(network.normalized_mse(chosen.proposals.mean(dim=1), action, valid))
    total = len(indices)
    metrics: dict[str, Any] = {"val_samples": total, "val_loss": sums["loss"] / total, "val_mse": sums["mse"] / total}
    if errors:
        error, score = torch.cat(errors), torch.cat(scores)
        heads = error.shape[1]
        wins = torch.bincount(error.argmin(dim=1), minlength=heads).float() / total
        metrics.update({
            "val_per_proposal_mse": error.mean(dim=0).tolist(),
            "val_win_rate": wins.tolist(),
            "val_best_of_k_mse": float(error.min(dim=1).values.mean()),
            "val_mean_choice_mse": float(torch.cat(means).mean()),
            "val_random_choice_mse": float(error.mean()),  # the expectation over a uniform pick
            "val_score_mae": float((score - error).abs().mean()),
            "val_score_corr": float(torch.corrcoef(torch.stack([score.flatten(), error.flatten()]))[0, 1]),
            "val_score_picks_best": float((score.argmin(dim=1) == error.argmin(dim=1)).float().mean()),
        })
    return metrics


def train(data_dir: str | Path, out: str | Path, config: PolicyConfig | None = None, resume: bool = False,
          epochs: int | None = None, log: Callable[[str], None] = print, progress: bool = True,
          device: str | torch.device = "cpu", threads: int | None = None) -> TrainResult:
    """Train a new run in ``out`` (with ``config``) or, with ``resume``, continue the run there from its
    last checkpoint (with its own config; ``epochs`` may extend it). ``device`` (cpu, cuda, cuda:N, auto)
    is where the network and every batch live, and ``threads`` (default: the config's) how many CPU threads
    torch uses; both are the machine's, not the run's, so a run may resume on another."""
    device = resolve_device(device)  # before anything is read: a missing GPU fails at once
    out = Path(out)
    has_run = (out / "checkpoint.json").exists()
    if resume and not has_run:
        raise FileNotFoundError(f"{out}: no checkpoint.json to resume from")
    if not resume and has_run:
        raise FileExistsError(f"{out} already holds a run; resume it (--resume) or choose another --out")
    saved: tuple[dict[str, torch.Tensor], dict[str, Any]] | None = load_training(out) if resume else None
    if saved is not None:
        config = PolicyMeta.model_validate(saved[1]["policy"]).config
    config = config or PolicyConfig()
    if epochs is not None:
        config = config.model_copy(update={"train": config.train.model_copy(update={"epochs": epochs})})
    if threads or config.train.threads:
        torch.set_num_threads(threads or config.train.threads)
    torch.manual_seed(config.train.seed)
    data = PolicyData(data_dir, config)
    dataset = data.reader.meta
    meta = PolicyMeta(config=config, state_dim=data.state_dim, state_dims=data.state_dims, action_dims=data.action_dims,
                      auxiliary_dims=data.auxiliary_dims,
                      robot_spec_hash=dataset.robot.spec_hash, robot_name=dataset.robot.name,
                      dataset=str(Path(data_dir).resolve()), epoch=0, step=0)
    network = build_network(meta)
    states, actions, auxiliary = data.fit_arrays()
    if config.encoder.state_keys:
        network.state_normalizer.fit(states)
    network.action_normalizer.fit(actions)
    if network.auxiliary_normalizer is not None:
        network.auxiliary_normalizer.fit(auxiliary)
    network.to(device)  # built and initialised on the CPU: the same initial weights on every device
    ema = EMA(network, config.train.ema_decay)
    optimizer = torch.optim.AdamW([p for p in network.parameters() if p.requires_grad], lr=config.train.lr,
                                  weight_decay=config.train.weight_decay)
    first_epoch, step = 0, 0
    if saved is not None:
        tensors, state = saved
        restore_training(tensors, state, network, ema.model, optimizer, out / "checkpoint.safetensors")
        ema.updates, first_epoch, step = state["ema_updates"], state["epoch"], state["step"]
        log(f"resuming {out} after epoch {first_epoch} (step {step})")
    stride = config.train.window_stride
    windows = data.train_windows
    if len(windows) < stride:
        raise ValueError(f"train.window_stride {stride} exceeds the {len(windows)} training windows of {data_dir}")
    # Every offset's share of the windows is cut to the shortest, so that no epoch runs out of batches.
    per_epoch = len(windows) // stride
    batches = math.ceil(per_epoch / config.train.batch_size)
    # The steps already taken plus this call's: a run resumed on a grown dataset took fewer batches an
    # epoch before, and a total of batches x epochs would leave its rate where it never decays to zero.
    total_steps = step + batches * (config.train.epochs - first_epoch)
    if first_epoch:
        log(f"the learning rate goes on from {learning_rate(step, total_steps, config):.2e} to zero at step {total_steps}")
    out.mkdir(parents=True, exist_ok=True)
    repeats = f", {len(windows)} visits an epoch with the starts repeated" if config.train.start_repeat > 1 else ""
    log(f"{config.policy}: {len(data.train_episodes)} training episodes ({len(np.unique(windows))} of {len(data.train)} "
        f"windows move{repeats}), "
        f"{len(data.val_episodes)} held out; {sum(p.numel() for p in network.parameters()):,} parameters; "
        f"{batches} batches an epoch on {device}")
    result = TrainResult(out, first_epoch)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, disable=not progress, transient=True) as bar:
        for epoch in range(first_epoch, config.train.epochs):
            rng = np.random.default_rng(epoch_seed(config.train.seed, epoch))
            generator = torch.Generator(device=device).manual_seed(epoch_seed(config.train.seed, epoch))
            order = rng.permutation(windows[epoch % stride::stride])[:per_epoch]
            network.train()
            task = bar.add_task(f"epoch {epoch + 1}/{config.train.epochs}", total=batches)
            started, loss_sum, auxiliary_sum = time.perf_counter(), 0.0, 0.0
            wins = torch.zeros(config.choice.num_proposals, device=device)
            for index in range(batches):
                indices = order[index * config.train.batch_size:(index + 1) * config.train.batch_size]
                batch = data.batch(data.train, indices, device)
                for group in optimizer.param_groups:
                    group["lr"] = learning_rate(step, total_steps, config)
                terms = network.loss(batch["observation"], batch["action"], batch["valid"], generator,
                                     batch.get("auxiliary"))
                loss = terms.total
                if terms.winner is not None:
                    wins += torch.bincount(terms.winner, minlength=len(wins))
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(network.parameters(), config.train.grad_clip)
                optimizer.step()
                ema.update(network)
                step += 1
                loss_sum += float(loss.detach())
                if "auxiliary" in terms.parts:
                    auxiliary_sum += float(terms.parts["auxiliary"].detach())
                bar.update(task, advance=1, description=f"epoch {epoch + 1}/{config.train.epochs} loss {loss_sum / (index + 1):.4f}")
            seconds = time.perf_counter() - started
            bar.remove_task(task)
            if config.policy == "choice":
                for model in (network, ema.model):
                    model.head.win_share.copy_(wins / wins.sum())
            row = {"epoch": epoch + 1, "step": step, "train_loss": loss_sum / batches, "train_seconds": seconds,
                   "train_windows": len(order), **device_record(device),
                   **({"train_auxiliary_loss": auxiliary_sum / batches} if config.encoder.auxiliary_keys else {}),
                   **({"train_win_share": (wins / wins.sum()).tolist()} if config.policy == "choice" else {}),
                   **validate(ema.model, data)}
            meta = meta.model_copy(update={"epoch": epoch + 1, "step": step})
            save_training(out, network, ema.model, ema.updates, optimizer, meta, {"epoch": epoch + 1, "step": step})
            save_policy(out, ema.model, meta)
            with open(out / METRICS_FILE, "a") as file:
                file.write(json.dumps(row) + "\n")
            result.metrics.append(row)
            result.epochs = epoch + 1
            log(format_row(row))
    return result


def format_row(row: dict[str, Any]) -> str:
    text = f"epoch {row['epoch']}: train loss {row['train_loss']:.4f} ({row['train_seconds']:.1f} s)"
    if "val_mse" in row:
        text += f", val loss {row['val_loss']:.4f}, val MSE {row['val_mse']:.4f}"
    if "val_win_rate" in row:
        wins = " ".join(f"{w:.2f}" for w in row["val_win_rate"])
        text += f", wins [{wins}], score MAE {row['val_score_mae']:.4f}, picks best {row['val_score_picks_best']:.2f}"
    return text
