"""``chorus bench policy``: inference latency at batch 1 of Choice, BC and Diffusion Policy (DDPM-100 and
DDIM-10) on one encoder, through the same inference path the service uses; and training time per epoch
on a synthetic dataset shaped like the robot's (its cameras at full size). ``chorus bench policy-async``:
inference in the tick against inference that overlaps execution, at chunk boundaries."""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policy_service.checkpoint import PolicyMeta, build_network
from policy_service.config import SIMULATION_ONLY_PREFIX, PolicyConfig
from policy_service.encoders import image_key
from policy_service.executor import OverlappedExecutor, PolicyExecutor
from policy_service.inference import InferenceWorker
from policy_service.policy import Policy
from policy_service.synthetic import expected_action, write_two_mode_dataset
from policy_service.train import train
from schemas.robot_spec import RobotSpec
from services.rate_loop import RateLoop, Tick
from services.recording.episodes import DatasetReader

CASES = (("Choice", "choice", {}), ("BC", "bc", {}), ("DP-DDPM100", "diffusion", {"sampler": "ddpm"}),
         ("DP-DDIM10", "diffusion", {"sampler": "ddim", "sampler_steps": 10}))


def _state_widths(config: PolicyConfig, spec: RobotSpec) -> dict[str, int]:
    """Each proprioception key's width: joint vectors (positions, velocity) have the upper body's, a
    simulator's object pose 7 (position and quaternion)."""
    return {key: 7 if key.startswith(SIMULATION_ONLY_PREFIX) else spec.num_upper_body for key in config.encoder.state_keys}


def _meta(config: PolicyConfig, spec: RobotSpec) -> PolicyMeta:
    width = spec.num_upper_body
    widths = _state_widths(config, spec)
    return PolicyMeta(config=config, state_dim=sum(widths.values()), state_dims=widths,
                      action_dims={"action": width}, robot_spec_hash=spec.hash, robot_name=spec.name,
                      dataset="(benchmark: untrained weights)", epoch=0, step=0)


def observation(config: PolicyConfig, spec: RobotSpec, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One observation as the bus delivers it: every configured camera at the spec's resolution."""
    sizes = {camera.name: (camera.height, camera.width) for camera in spec.cameras}
    out: dict[str, np.ndarray] = {key: rng.uniform(-0.5, 0.5, width).astype(np.float32)
                                  for key, width in _state_widths(config, spec).items()}
    for name, kind in config.encoder.cameras.items():
        height, width = sizes.get(name, (128, 128))
        out[image_key(name)] = (rng.integers(0, 256, (height, width, 3), dtype=np.uint8) if kind == "rgb"
                                else rng.uniform(0.3, 2.0, (height, width)).astype(np.float32))
    return out


def latency(spec: RobotSpec, config: PolicyConfig | None = None, iterations: int = 50,
            ddpm_every: int = 10) -> list[dict[str, Any]]:
    """p50/p90 ms per prediction, batch 1, untrained weights (latency does not depend on them). The
    cases take turns, one prediction each a round (DDPM-100 every ``ddpm_every`` rounds), so a change
    of load on the machine hits them all alike and their ratios hold."""
    base = config or PolicyConfig()
    rng = np.random.default_rng(0)
    calls: dict[str, Any] = {}
    for label, kind, options in CASES:
        torch.manual_seed(0)
        config = base.model_copy(update={"policy": kind})
        policy = Policy(build_network(_meta(config, spec)), _meta(config, spec), **options)
        inputs = observation(config, spec, rng)
        calls[label] = (lambda p, x: lambda: p.predict(x))(policy, inputs)
    encoder = Policy(build_network(_meta(base, spec)), _meta(base, spec)).network
    batch = {k: torch.from_numpy(np.asarray(v)[None]) for k, v in observation(base, spec, rng).items()}
    batch["state"] = torch.cat([batch.pop(key) for key in base.encoder.state_keys], dim=-1)

    def encode() -> None:
        with torch.no_grad():
            encoder.encode(batch)

    calls["encoder alone"] = encode
    samples: dict[str, list[float]] = {label: [] for label in calls}
    for round_index in range(-2, iterations):  # two rounds of warm-up
        for label, call in calls.items():
            if label == "DP-DDPM100" and round_index % ddpm_every:
                continue
            started = time.perf_counter()
            call()
            if round_index >= 0:
                samples[label].append((time.perf_counter() - started) * 1e3)
    rows = [{"case": label, "iterations": len(values), "p50_ms": float(np.median(values)),
             "p90_ms": float(np.percentile(values, 90))} for label, values in samples.items()]
    by_case = {r["case"]: r["p50_ms"] for r in rows}
    for row in rows:
        row["vs_bc"] = row["p50_ms"] / by_case["BC"]
        row["vs_ddpm100"] = row["p50_ms"] / by_case["DP-DDPM100"]
    return rows


def training_time(spec: RobotSpec, config: PolicyConfig | None = None, episodes: int = 8, steps: int = 40,
                  rounds: int = 3) -> list[dict[str, Any]]:
    """Seconds per training epoch of each policy on the same synthetic dataset (``episodes`` x ``steps``
    windows, the config's cameras at the robot's resolution). The policies take turns, one epoch each a
    round (a run resumed from its checkpoint); the median over every round but the first, which pays
    one-time costs."""
    base = config or PolicyConfig()
    sizes = {camera.name: camera.height for camera in spec.cameras}
    size = max((sizes.get(name, 128) for name in base.encoder.cameras), default=128)
    policies = (("Choice", "choice"), ("BC", "bc"), ("DP", "diffusion"))
    seconds: dict[str, list[float]] = {label: [] for label, _ in policies}
    windows = 0
    with tempfile.TemporaryDirectory() as directory:
        data = write_two_mode_dataset(Path(directory) / "data", spec, episodes=episodes, steps=steps,
                                      cameras=base.encoder.cameras, image_size=size)
        for round_index in range(1, rounds + 1):
            for label, kind in policies:
                config = base.model_copy(update={"policy": kind})
                result = train(data, Path(directory) / kind, None if round_index > 1 else config,
                               resume=round_index > 1, epochs=round_index, log=lambda _: None, progress=False)
                seconds[label].append(result.metrics[-1]["train_seconds"])
                windows = result.metrics[-1]["train_windows"]
    rows = [{"policy": label, "windows": windows, "batch_size": base.train.batch_size,
             "seconds_per_epoch": float(np.median(values[1:] or values))} for label, values in seconds.items()]
    by_policy = {r["policy"]: r["seconds_per_epoch"] for r in rows}
    for row in rows:
        row["vs_bc"] = row["seconds_per_epoch"] / by_policy["BC"]
    return rows


def head_usage(spec: RobotSpec, proposals: int = 5, epsilons: tuple[float, ...] = (0.0, 0.05, 0.2),
               epochs: int = 120, min_win_share: float = 0.05, separation: float = 0.3) -> list[dict[str, Any]]:
    """What hard and relaxed winner-takes-all do with K proposals on two equally likely modes (the
    synthetic data: proprioception only, a small network). Per ε: the heads that won less than
    ``min_win_share`` of the last epoch, how close the best proposal comes to each mode, and where the
    executed chunk lands, with every head selectable and with those dead heads masked. Distances are
    RMS in units of the mode offset d, averaged over the demonstrated states."""
    rows = []
    with tempfile.TemporaryDirectory() as directory:
        data = write_two_mode_dataset(Path(directory) / "data", spec, episodes=40, steps=4, separation=separation)
        reader = DatasetReader(data)
        states = [reader.load(i).arrays["observation.state"][0] for i in reader.episode_indices()[::2]]
        for epsilon in epsilons:
            config = PolicyConfig.model_validate({
                "policy": "choice", "horizon": 4, "execute_steps": 2,
                "encoder": {"cameras": {}, "state_hidden": 32, "state_features": 16},
                "choice": {"num_proposals": proposals, "hidden": 128, "wta_epsilon": epsilon},
                "train": {"epochs": epochs, "lr": 3e-3, "batch_size": 32, "warmup_steps": 10, "ema_decay": 0.95,
                          "val_fraction": 0.0, "seed": 0}})
            result = train(data, Path(directory) / f"eps{epsilon}", config, log=lambda _: None, progress=False)
            policy = Policy.load(Path(directory) / f"eps{epsilon}")
            share = torch.tensor(result.metrics[-1]["train_win_share"])
            alive = share >= min_win_share
            coverage, executed, masked = [], [], []
            for state in states:
                modes = [np.tile(expected_action(state, m, separation), (config.horizon, 1)) for m in (1, -1)]
                distance = lambda chunk: min(float(np.sqrt(np.mean((chunk - m) ** 2))) for m in modes) / separation  # noqa: E731
                batch = {"state": torch.from_numpy(np.array(state[None]))}
                with torch.no_grad():
                    feature = policy.network.encode(batch)
                    chunks, scores = policy.network.head(feature)
                    chunks = policy.network.action_normalizer.unnormalize(chunks)[0].numpy()
                scores = scores[0]
                coverage.append(max(min(float(np.sqrt(np.mean((c - m) ** 2))) for c in chunks) for m in modes) / separation)
                executed.append(distance(chunks[int(scores.argmin())]))
                masked.append(distance(chunks[int(scores.masked_fill(~alive, float("inf")).argmin())]))
            rows.append({"wta_epsilon": epsilon, "proposals": proposals, "win_share": share.tolist(),
                         "dead_heads": int((~alive).sum()), "worst_mode_coverage_d": float(np.mean(coverage)),
                         "executed_to_mode_d": float(np.mean(executed)),
                         "executed_on_a_mode": float(np.mean(np.array(executed) < 0.25)),
                         "masked_executed_to_mode_d": float(np.mean(masked)),
                         "masked_executed_on_a_mode": float(np.mean(np.array(masked) < 0.25))})
    return rows


def _steps_rad(targets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per tick, the largest joint-target change from the previous tick (the step), and the largest
    change of that change vector (the kink: a jump between plans, without the motion both agree on);
    0 where there is no earlier tick to compare with."""
    change = np.diff(np.stack(targets), axis=0)
    step = np.concatenate([[0.0], np.abs(change).max(axis=1)])
    kink = np.concatenate([[0.0, 0.0], np.abs(np.diff(change, axis=0)).max(axis=1)])
    return step, kink


class _ReplayPass:
    """One real-time pass over ``observations`` (tick k reads observation k, captured when tick k is
    due) with inference in the tick (sync) or on a worker (async): each published target, whether it
    belongs to a chunk boundary, and how late it went out after the time its step was planned for."""

    def __init__(self, policy: Policy, spec: RobotSpec, observations: list[dict[str, np.ndarray]], rate_hz: float,
                 mode: str, lead_steps: int, blend_steps: int) -> None:
        self.policy, self.observations, self.blend_steps = policy, observations, blend_steps
        self.inference_ms: list[float] = []
        self.shaping = PolicyExecutor(policy, spec, rate_hz)
        self.overlapped = (OverlappedExecutor(self.shaping, InferenceWorker(self.predict), self.predict, rate_hz,
                                              lead_steps, blend_steps) if mode == "async" else None)
        self.loop, self.stop = RateLoop(rate_hz), threading.Event()
        self.targets: list[np.ndarray] = []
        # A boundary tick: a new chunk's first step, or (async) one of the blend_steps after it, the last
        # of which ends the blend: the ticks over which the jump between two plans is spread.
        self.boundary: list[bool] = []
        self.lag_ms: list[float] = []
        self.since_splice = blend_steps + 1
        self.sync_capture_ns, self.sync_index, self.sync_predictions = 0, -1, 0

    def predict(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        started = time.perf_counter()
        chunk = self.policy.predict(inputs).chunk
        self.inference_ms.append((time.perf_counter() - started) * 1e3)
        return chunk

    def step(self, tick: Tick) -> None:
        if tick.index >= len(self.observations):
            self.stop.set()
            return
        capture_ns, observation = tick.due_ns, self.observations[tick.index]
        if self.overlapped is None:
            upper_body, _ = self.shaping.step(observation, self.predict)
            fresh = self.shaping.chunker.predictions != self.sync_predictions
            if fresh:
                self.sync_capture_ns, self.sync_index = capture_ns, -1
                self.sync_predictions = self.shaping.chunker.predictions
            self.sync_index += 1
            due_ns = self.sync_capture_ns + self.sync_index * self.loop.period_ns
        else:
            command = self.overlapped.step(observation, capture_ns, time.monotonic_ns())
            if command is None:
                return
            upper_body, last = command[0], self.overlapped.last
            self.since_splice = 0 if last.boundary else self.since_splice + 1
            fresh, due_ns = self.since_splice <= self.blend_steps, last.due_ns
        self.lag_ms.append((time.monotonic_ns() - due_ns) / 1e6)
        self.targets.append(upper_body)
        self.boundary.append(fresh and len(self.targets) > 1)

    def run(self) -> dict[str, Any]:
        try:
            self.loop.run(self.step, self.stop)
        finally:
            if self.overlapped is not None:
                self.overlapped.close()
        steps, kinks = _steps_rad(self.targets)
        boundary = np.array(self.boundary)
        stats = self.loop.stats()
        counts = self.overlapped.splicer.counts if self.overlapped is not None else {}
        chunks = (self.overlapped.splicer.counts["chunks"] if self.overlapped is not None
                  else self.shaping.chunker.predictions)
        return {"ticks": len(self.targets), "chunks": chunks, "boundary_steps_rad": steps[boundary].tolist(),
                "boundary_kinks_rad": kinks[boundary].tolist(), "inside_steps_rad": steps[~boundary][1:].tolist(),
                "lag_ms": self.lag_ms, "inference_ms": self.inference_ms, "overruns": stats.overruns,
                "missed_ticks": stats.missed_ticks, "dropped_late": counts.get("dropped_late", 0),
                "held_ticks": counts.get("held_ticks", 0)}


def overlap(policy: Policy, spec: RobotSpec, observations: list[dict[str, np.ndarray]], rate_hz: float = 20.0,
            lead_steps: int = 2, blend_steps: int = 3, rounds: int = 2) -> list[dict[str, Any]]:
    """Synchronous against overlapped inference on the same observations replayed at ``rate_hz`` with
    real inference: the largest joint-target step at chunk boundaries (async: the splice and the
    ``blend_steps`` ticks after it)
    and inside chunks, and how late each executed step went out after the time it was planned for. The
    modes take turns, ``rounds`` passes each, so a change of load hits both alike."""
    passes: dict[str, list[dict[str, Any]]] = {"sync": [], "async": []}
    for _ in range(rounds):
        for mode in passes:
            passes[mode].append(_ReplayPass(policy, spec, observations, rate_hz, mode, lead_steps, blend_steps).run())
    rows = []
    for mode, runs in passes.items():
        joined = lambda key: np.array([v for run in runs for v in run[key]])  # noqa: E731
        boundary, kinks, inside, lag, inference = (joined(k) for k in (
            "boundary_steps_rad", "boundary_kinks_rad", "inside_steps_rad", "lag_ms", "inference_ms"))
        rows.append({"mode": mode, "ticks": sum(r["ticks"] for r in runs), "chunks": sum(r["chunks"] for r in runs),
                     "boundary_ticks": int(len(boundary)),
                     "boundary_step_max_rad": float(boundary.max()) if len(boundary) else 0.0,
                     "boundary_step_p50_rad": float(np.median(boundary)) if len(boundary) else 0.0,
                     "boundary_kink_max_rad": float(kinks.max()) if len(kinks) else 0.0,
                     "inside_step_max_rad": float(inside.max()) if len(inside) else 0.0,
                     "lag_p50_ms": float(np.median(lag)), "lag_p90_ms": float(np.percentile(lag, 90)),
                     "inference_p50_ms": float(np.median(inference)),
                     "overruns": sum(r["overruns"] for r in runs), "missed_ticks": sum(r["missed_ticks"] for r in runs),
                     "dropped_late": sum(r["dropped_late"] for r in runs), "held_ticks": sum(r["held_ticks"] for r in runs)})
    sync_max, sync_kink = rows[0]["boundary_step_max_rad"], rows[0]["boundary_kink_max_rad"]
    for row in rows:
        row["boundary_max_vs_sync"] = row["boundary_step_max_rad"] / sync_max if sync_max else float("nan")
        row["boundary_kink_vs_sync"] = row["boundary_kink_max_rad"] / sync_kink if sync_kink else float("nan")
    return rows
