"""The policy service: a trained policy on the bus. Cameras and RobotState in; PolicyCommand out on
``policy/<name>/<version>/command`` at 20 Hz (the loop rate). Several versions run side by side as separate
services; the whole-body controller's mux decides which one drives the robot (``chorus swap``).

With ``inference: async`` the next chunk is predicted while the current one executes (a worker thread in
real time; in lockstep a prediction released after ``lockstep_latency_steps`` ticks of sim time, so that
episodes stay deterministic) and spliced in on its observation's capture time (policy_service/splice.py).

In shadow mode the policy runs on the same live observations but publishes nothing: it compares its
actions with those of the policy that drives the robot and reports the distance in its stats.
"""

from __future__ import annotations

import logging
import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from policy_service.checkpoint import checkpoint_hash
from policy_service.choice import SELECTIONS
from policy_service.encoders import image_key
from policy_service.policy import Policy
from policy_service.config import SIMULATION_ONLY_PREFIX
from policy_service.executor import OverlappedExecutor, PolicyExecutor
from policy_service.inference import DeferredInference, InferenceWorker
from policy_service.rollout import spec_refusal
from schemas.messages import CameraFrame, PolicyCommand, RobotState, SceneState, TaskEvent, TraceHop
from schemas.tracing import POLICY_INPUT, derived_trace, service_hop
from services.bus import Received
from services.logs import log_event
from services.rate_loop import Tick
from services.recording.assembler import state_arrays
from services.service import Service
from wbc_service.mux import parse_source


class PolicyParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    checkpoint: str = Field(description="run directory holding policy.safetensors and policy.json")
    name: str | None = Field(default=None, pattern=r"^[A-Za-z0-9_.\-]{1,64}$",
                             description="policy name on the bus; default: the policy kind (choice, bc, diffusion)")
    selection: str = Field(default="score", description=f"Choice only: {', '.join(SELECTIONS)} (the others are ablations)")
    head: int = Field(default=0, ge=0, description="the proposal selection 'head' always executes")
    sampler: str | None = Field(default=None, pattern="^(ddpm|ddim)$", description="Diffusion only; default: the config's")
    sampler_steps: int | None = Field(default=None, ge=1)
    execute_steps: int | None = Field(default=None, ge=1, description="N; default: the config's")
    temporal_ensemble: float | None = Field(default=None, ge=0, description="m; default: the config's")
    stale_after_s: float = Field(default=0.25, gt=0, description="older inputs: publish nothing (the controller holds)")
    inference: Literal["sync", "async"] = Field(default="sync", description=(
        "sync: predict inside the tick; async: predict the next chunk while the current one executes"))
    lead_steps: int = Field(default=2, ge=1, description="async: ticks before a chunk's N-th step that its successor "
                                                         "is requested (the inference latency expected, in ticks)")
    blend_steps: int = Field(default=3, ge=0, description="async: ticks over which a new chunk is blended in")
    lockstep_latency_steps: int = Field(default=1, ge=1, description=(
        "async in lockstep: the ticks of sim time a prediction is taken to last (in real time: as long as it takes)"))
    shadow: bool = Field(default=False, description="run without publishing; compare with compare_with")
    compare_with: str | None = Field(default=None, description="NAME@VERSION of the policy that drives the robot")
    threads: int = Field(default=1, ge=1, description="torch threads: 1 where other services share the cores (two "
                                                     "threads on busy cores spin-wait for each other, many times slower)")
    seed: int = Field(default=0, ge=0, description="random selection and diffusion noise")
    device: str = Field(default="cpu", description="where the network runs: cpu, cuda, cuda:N or auto")

    @field_validator("compare_with")
    @classmethod
    def _compare_with(cls, value: str | None) -> str | None:
        if value is not None:
            parse_source(f"policy:{value}")
        return value


class PolicyService(Service):
    kind = "policy"
    Params = PolicyParams
    default_rates = {"loop": 20.0}
    lockstep_role = "follow"
    warm_imports = ("torch",)

    def setup(self) -> None:
        import torch

        params = self.params
        torch.set_num_threads(params.threads)
        self.policy = Policy.load(params.checkpoint, selection=params.selection, head=params.head,
                                  sampler=params.sampler, sampler_steps=params.sampler_steps, seed=params.seed,
                                  device=params.device)
        meta = self.policy.meta
        refusal = spec_refusal(meta, self.spec, params.checkpoint)
        if refusal is not None:
            raise ValueError(refusal)
        config = meta.config
        self.policy_name = params.name or config.policy
        self.version = self.context.version
        try:
            self.executor = PolicyExecutor(self.policy, self.spec, self.rates["loop"], params.execute_steps,
                                           params.temporal_ensemble)
        except ValueError as error:
            raise ValueError(f"{params.checkpoint}: {error}") from error
        self.overlapped: OverlappedExecutor | None = None
        if params.inference == "async":
            period_ns = int(round(1e9 / self.rates["loop"]))
            source = (DeferredInference(self._predict, params.lockstep_latency_steps * period_ns) if self.lockstep
                      else InferenceWorker(self._predict, name=f"{self.name}-inference"))
            try:
                self.overlapped = OverlappedExecutor(self.executor, source, self._predict, self.rates["loop"],
                                                     params.lead_steps, params.blend_steps)
            except ValueError as error:
                source.close()
                raise ValueError(f"{params.checkpoint}: {error}") from error
        self.state = self.bus.subscriber(self.topics.state, RobotState, spec=self.spec)
        self.cameras = {name: self.bus.subscriber(self.topics.camera(name), CameraFrame) for name in self.policy.cameras}
        # An oracle (privileged) policy reads the simulator's object poses: only a simulator publishes them.
        self.scene_keys = [k for k in meta.state_dims if k.startswith(SIMULATION_ONLY_PREFIX)]
        self.scene = self.bus.subscriber(self.topics.sim_scene, SceneState) if self.scene_keys else None
        self.events = self.bus.subscriber(self.topics.task_events, TaskEvent, depth=64)
        self.publisher = None if params.shadow else self.bus.publisher(
            self.topics.policy_command(self.policy_name, self.version), PolicyCommand)
        self.active = None
        if params.compare_with:
            name, version = parse_source(f"policy:{params.compare_with}")
            self.active = self.bus.subscriber(self.topics.policy_command(name, version), PolicyCommand, spec=self.spec)
        self.counts = {"published": 0, "skipped_stale": 0, "skipped_late": 0, "episodes": 0}
        self.heads = np.zeros(config.choice.num_proposals if config.policy == "choice" else 0, np.int64)
        self.inference_ms: list[float] = []
        self.shadow_errors: list[float] = []
        self.shadow_max = 0.0
        self.compared = 0
        self.inputs_fresh = False  # whether the last step had fresh inputs: with a first prediction, warmed up
        self.checkpoint_hash = checkpoint_hash(params.checkpoint)
        log_event(self.log, logging.INFO, "policy.loaded", policy=self.policy_name, version=self.version,
                  kind=config.policy, checkpoint=params.checkpoint, shadow=params.shadow, epoch=meta.epoch)

    def _capture_ns(self, received: Received) -> int:
        """When an input was captured, on the clock of ``now_ns``: its stamp in lockstep (sim time), its
        wall-clock capture time in real time (its arrival for producers that predate wall times)."""
        header = received.message.header
        if self.lockstep:
            return header.stamp_ns
        return header.wall_ns if header.wall_ns is not None else received.received_ns

    def _observation(self) -> tuple[dict[str, np.ndarray], tuple[TraceHop, ...], int] | None:
        """This tick's inputs, their trace (each input's capture, then this policy taking them) and when
        the oldest of them was captured; None when one is missing or stale."""
        state = self.state.latest()
        frames = {name: sub.latest() for name, sub in self.cameras.items()}
        scene = self.scene.latest() if self.scene is not None else None
        inputs = [state, *frames.values(), *([scene] if self.scene is not None else [])]
        if any(self.age_s(received) > self.params.stale_after_s for received in inputs):
            return None
        observation = state_arrays(state.message, self.spec)
        observation.update({image_key(name): received.message.image for name, received in frames.items()})
        for key in self.scene_keys:
            pose = scene.message.objects.get(key[len(SIMULATION_ONLY_PREFIX):])
            if pose is None:
                return None
            observation[key] = np.concatenate([pose.position, pose.orientation]).astype(np.float32)
        observed = derived_trace(*((received.key, received.message) for received in inputs),
                                 then=(service_hop(POLICY_INPUT, self.name, self.now_ns()),))
        return observation, observed, min(self._capture_ns(received) for received in inputs)

    def _predict(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        started = time.perf_counter()
        prediction = self.policy.predict(observation)
        self.inference_ms.append((time.perf_counter() - started) * 1e3)
        del self.inference_ms[:-200]
        if prediction.index is not None and prediction.index >= 0:
            self.heads[prediction.index] += 1
        return prediction.chunk

    def step(self, tick: Tick) -> None:
        while (event := self.events.get(timeout=0)) is not None:
            if event.message.kind == "episode_start":  # a new episode: no step of the old plan survives
                self._reset()
                self.counts["episodes"] += 1
        observed = self._observation()
        self.inputs_fresh = observed is not None
        if observed is None:
            self.counts["skipped_stale"] += 1
            self._reset()  # act on fresh inputs only once they return
            return
        observation, trace, capture_ns = observed
        if self.overlapped is None:
            upper_body, base = self.executor.step(observation, self._predict, trace)
            planned_from = self.executor.planned_from
        else:
            command = self.overlapped.step(observation, capture_ns, self.now_ns(), trace)
            if command is None:
                self.counts["skipped_late"] += 1
                return
            upper_body, base = command
            planned_from = self.overlapped.planned_from
        if self.active is not None:
            self._compare(upper_body)
        if self.publisher is not None:
            self.publisher.publish(robot_spec_hash=self.spec.hash, policy=self.policy_name, version=self.version,
                                   upper_body=upper_body.astype(np.float64), base=base,
                                   trace=planned_from)
            self.counts["published"] += 1

    def _reset(self) -> None:
        if self.overlapped is not None:
            self.overlapped.reset()
        else:
            self.executor.reset()

    def teardown(self) -> None:
        if getattr(self, "overlapped", None) is not None:
            self.overlapped.close()

    def _compare(self, upper_body: np.ndarray) -> None:
        active = self.active.latest()
        if active is None or self.age_s(active) > self.params.stale_after_s:
            return
        difference = upper_body - active.message.upper_body
        self.compared += 1
        self.shadow_errors.append(float(np.sqrt(np.mean(difference ** 2))))
        del self.shadow_errors[:-1000]  # the mean is over the last 1000 comparisons (50 s at 20 Hz)
        self.shadow_max = max(self.shadow_max, float(np.abs(difference).max()))

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        stats: dict[str, float | int | str | bool] = {
            "policy": self.policy_name, "version": self.version, "kind": self.policy.config.policy,
            "shadow": self.params.shadow, "inference": self.params.inference,
            "predictions": (self.executor.chunker.predictions if self.overlapped is None
                            else self.overlapped.predictions),
            "inputs_fresh": self.inputs_fresh, "checkpoint_hash": self.checkpoint_hash, **self.counts}
        if self.overlapped is not None:
            stats.update({f"splice_{name}": count for name, count in self.overlapped.splicer.counts.items()})
        if self.inference_ms:
            stats.update({"inference_ms_mean": float(np.mean(self.inference_ms)),
                          "inference_ms_max": float(np.max(self.inference_ms))})
        stats.update({f"head_{i}_selected": int(n) for i, n in enumerate(self.heads)})
        if self.active is not None:
            stats.update({"compare_with": self.params.compare_with, "compared": self.compared,
                          "action_rmse_rad": float(np.mean(self.shadow_errors)) if self.shadow_errors else -1.0,
                          "action_max_abs_rad": self.shadow_max})
        return stats
