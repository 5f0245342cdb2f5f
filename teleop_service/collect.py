"""``chorus collect``: scripted demonstrations, recorded.

The whole stack runs as separate processes over Zenoh, in lockstep (the simulator is the clock, so an
episode runs as fast as the slowest service allows and a seed gives the same episode): the simulator,
the whole-body controller, the scripted operator and the episode recorder. This module is their
conductor. For each episode it asks the simulator for a reset with the episode's seed and the
strategy the operator will play (so the strategy is stored with the episode), then watches the task's
events until success, failure or the time limit, and ends the episode; the recorder commits it (or,
unless asked to keep failures, drops it).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import yaml

from robots import DEFAULT_SPEC_PATH, default_spec
from schemas.messages import SCHEMA_VERSION, Header, ResetRequest, RobotState, TaskEvent
from schemas.robot_spec import RobotSpec
from schemas.service_info import ServiceStats
from schemas.topics import SERVICES, Topics, parse_service_token, service_query
from services.bus import Bus, BusConfig, open_router
from services.manifest import load_manifest
from services.supervisor import Supervisor
from sim_service.tasks import TASKS
from teleop_service.scripted.harness import OPERATORS, default_episode_s

HOST = "local"
ROBOT = "sim0"
RECORDER, OPERATOR, POLICY = "episodes", "operator", "policy"
# Once the operator's plan is over, how long the task may still take to report (a plate settling).
PLAN_DONE_GRACE_S = 2.0


@dataclass
class CollectConfig:
    task: str
    episodes: int
    out: Path
    seed: int = 0
    hand_eye: bool = True
    keep_failures: bool = False
    max_episode_s: float | None = None  # None: the task's usual length, default_episode_s
    cameras: list[str] | None = None  # default: every camera of the robot
    camera_resolution: tuple[int, int] = (128, 128)
    port: int = 7460
    lockstep_timeout_s: float = 20.0
    timing: str = "lockstep"  # or "realtime": every service on its own wall clock, as on a robot
    # A free-standing task walks on the shipped locomotion policy; True: the base follows the walking
    # command instead (the legs then do nothing), for comparison.
    kinematic_base: bool = False
    views: list[str] = field(default_factory=list)  # scene cameras published for people to watch
    # None: the scripted operator drives; else a policy run directory (the policy service drives).
    policy_checkpoint: Path | None = None
    policy_name: str = "policy"
    policy_version: str = "v1"
    policy_params: dict = field(default_factory=dict)  # more PolicyParams: an ablation's selection, say

    def __post_init__(self) -> None:
        if self.task not in OPERATORS:
            raise ValueError(f"no scripted operator for task {self.task!r}; there are: {', '.join(OPERATORS)}")
        if self.episodes < 1:
            raise ValueError(f"--episodes must be at least 1, got {self.episodes}")
        if self.max_episode_s is None:
            self.max_episode_s = default_episode_s(self.task, self.kinematic_base)
        if not 0 < self.max_episode_s <= 3600:
            raise ValueError(f"--max-episode-s must be in (0, 3600], got {self.max_episode_s}")
        if self.timing not in ("lockstep", "realtime"):
            raise ValueError(f"timing must be lockstep or realtime, not {self.timing!r}")
        if self.policy_checkpoint is not None and not Path(self.policy_checkpoint).is_dir():
            raise ValueError(f"policy checkpoint {self.policy_checkpoint}: no such run directory")

    @property
    def driver(self) -> str:
        """The service whose commands drive the robot."""
        return OPERATOR if self.policy_checkpoint is None else POLICY


@dataclass
class EpisodeOutcome:
    episode: int
    seed: int
    success: bool
    stages: list[str]
    sim_s: float
    wall_s: float
    strategy: dict
    end: str  # "success", "failure", "plan finished" or "time limit"

    def line(self) -> str:
        return (f"episode {self.episode} (seed {self.seed}): {self.end}; stages {', '.join(self.stages) or 'none'}; "
                f"{self.sim_s:.1f} s simulated in {self.wall_s:.1f} s")


@dataclass
class CollectReport:
    outcomes: list[EpisodeOutcome] = field(default_factory=list)
    committed: int = 0
    wall_s: float = 0.0

    @property
    def successes(self) -> int:
        return sum(o.success for o in self.outcomes)

    def stage_counts(self, stages: tuple[str, ...]) -> dict[str, int]:
        return {stage: sum(stage in o.stages for o in self.outcomes) for stage in stages}

    def strategy_histogram(self) -> dict[str, dict[str, int]]:
        """Per strategy field with discrete values (str, bool, int): how often each value was played."""
        histogram: dict[str, Counter] = {}
        for outcome in self.outcomes:
            for key, value in outcome.strategy.items():
                if isinstance(value, (str, bool, int)):
                    histogram.setdefault(key, Counter())[str(value)] += 1
        return {key: dict(sorted(counter.items())) for key, counter in sorted(histogram.items())}

    def summary(self, stages: tuple[str, ...]) -> dict:
        sim_s = sum(o.sim_s for o in self.outcomes)
        return {
            "episodes": len(self.outcomes), "successes": self.successes,
            "success_rate": self.successes / max(1, len(self.outcomes)), "committed": self.committed,
            "stages": self.stage_counts(stages), "wall_s": round(self.wall_s, 1), "sim_s": round(sim_s, 1),
            "episodes_per_minute": round(60 * len(self.outcomes) / self.wall_s, 2) if self.wall_s else 0.0,
            "real_time_factor": round(sim_s / self.wall_s, 3) if self.wall_s else 0.0,
            "strategies": self.strategy_histogram(),
        }


def stack_manifest(config: CollectConfig) -> dict:
    """The lockstep manifest of the collection stack (written beside the logs, so a run can be repeated
    by hand with ``chorus up``)."""
    task = TASKS[config.task]
    sim_params: dict = {"task": config.task, "seed": config.seed, "autostart": False,
                        "camera_resolution": list(config.camera_resolution)}
    if config.cameras is not None:
        sim_params["cameras"] = config.cameras
    if config.views:
        sim_params["views"] = config.views
    legs = []
    if task.variant == "free" and config.kinematic_base:
        sim_params["kinematic_base"] = True
    elif task.variant == "free":
        legs = [{"name": "locomotion", "kind": "locomotion", "host": HOST, "restart": "never",
                 "rates": {"loop": 100}, "params": {"policy": "walk"}}]
    recorder = {"output": str(config.out.resolve()), "keep": "all" if config.keep_failures else "successful",
                "reorder_s": 0.5}
    if config.cameras is not None:
        recorder["cameras"] = config.cameras
    source = "teleop"
    if config.policy_checkpoint is None:
        driver = {"name": OPERATOR, "kind": "scripted_teleop", "rates": {"loop": 20},
                  "params": {"task": config.task, "hand_eye": config.hand_eye}}
    else:
        source = f"policy:{config.policy_name}@{config.policy_version}"
        driver = {"name": POLICY, "kind": "policy", "version": config.policy_version, "rates": {"loop": 20},
                  "params": {"checkpoint": str(Path(config.policy_checkpoint).resolve()), "name": config.policy_name,
                             **config.policy_params}}
    return {
        "robot": ROBOT,
        "timing": {"mode": config.timing, "control_hz": 100, "lockstep_timeout_s": config.lockstep_timeout_s},
        # Services are clients of the router: every sample takes the one path through it. As peers they
        # open direct links a moment after they start, and a sample in flight while the route changes
        # can be lost, which stalls a lockstep loop that waits for it.
        "hosts": {HOST: {"description": "this machine",
                         "zenoh": {"listen": [f"tcp/127.0.0.1:{config.port}"], "service_mode": "client"}}},
        "services": [
            {"name": "sim", "kind": "sim", "host": HOST, "restart": "never",
             "rates": {"loop": 100, "physics": 500, "state": 100, "camera": 20}, "params": sim_params},
            {"name": "wbc", "kind": "wbc", "host": HOST, "restart": "never", "rates": {"loop": 100},
             "params": {"source": source, "variant": task.variant, "device_frame": "robot"}},
            {**driver, "host": HOST, "restart": "never"},
            *legs,
            {"name": RECORDER, "kind": "episode_recorder", "host": HOST, "restart": "never", "rates": {"loop": 50},
             "params": recorder},
        ],
    }


def episode_strategy(config: CollectConfig, seed: int, spec: RobotSpec) -> dict:
    """What the scripted operator will do for ``seed`` (it draws its strategy from the seed); for a
    policy, which one drives."""
    if config.policy_checkpoint is not None:
        return {"driver": f"policy:{config.policy_name}@{config.policy_version}", "hand_eye": config.hand_eye}
    operator = OPERATORS[config.task](spec, seed, None, DEFAULT_SPEC_PATH)
    strategy = dict(operator.strategy)
    strategy["hand_eye"] = config.hand_eye
    return strategy


class Conductor:
    """Runs episodes on a stack that is up, as a client of its router."""

    def __init__(self, bus: Bus, config: CollectConfig, check_stack: Callable[[], None] = lambda: None,
                 on_wait: Callable[[], None] = lambda: None) -> None:
        """``check_stack`` raises when a service died; ``on_wait`` runs a few times a second while an
        episode plays (a live display)."""
        self.bus, self.config, self.check_stack, self.on_wait = bus, config, check_stack, on_wait
        self.topics = Topics(ROBOT)
        self.events = bus.subscriber(self.topics.task_events, TaskEvent, depth=10_000)
        self.state = bus.subscriber(self.topics.state, RobotState)
        self.spec = default_spec()

    def _request(self, request: ResetRequest) -> TaskEvent:
        replies = self.bus.request(self.topics.sim_reset, request, timeout=self.config.lockstep_timeout_s + 10)
        if not replies:
            raise RuntimeError("the simulator did not answer the reset request")
        return replies[0][1]

    def _header(self) -> Header:
        return Header(seq=0, stamp_ns=time.time_ns(), producer="chorus-collect", schema_version=SCHEMA_VERSION)

    def run_episode(self, seed: int) -> EpisodeOutcome:
        strategy = episode_strategy(self.config, seed, self.spec)
        started_wall = time.monotonic()
        self.events.drain()
        start = self._request(ResetRequest(header=self._header(), seed=seed, strategy=strategy))
        episode, start_ns = start.episode, start.header.stamp_ns
        stages: list[str] = []
        end = "time limit"
        sim_s, plan_done_at, next_check = 0.0, None, time.monotonic() + 1.0
        while sim_s < self.config.max_episode_s:
            received = self.events.get(timeout=0.2)
            if received is not None and received.message.episode == episode:
                event = received.message
                if event.kind == "stage" and event.stage:
                    stages.append(event.stage)
                elif event.kind in ("success", "failure"):
                    end = event.kind
                    sim_s = (event.header.stamp_ns - start_ns) / 1e9
                    break
            latest = self.state.latest()
            if latest is not None:
                sim_s = max(sim_s, (latest.message.header.stamp_ns - start_ns) / 1e9)
            self.on_wait()
            if time.monotonic() > next_check:  # about once a second: is the stack alive, is the plan over?
                self.check_stack()
                next_check = time.monotonic() + 1.0
                if plan_done_at is None and self.config.driver == OPERATOR and self.operator_stats().get("plan_done"):
                    plan_done_at = sim_s
            if plan_done_at is not None and sim_s > plan_done_at + PLAN_DONE_GRACE_S:
                end = "plan finished"
                break
        self._request(ResetRequest(header=self._header(), seed=seed, end_only=True))
        return EpisodeOutcome(episode=episode, seed=seed, success=end == "success", stages=stages, sim_s=sim_s,
                              wall_s=time.monotonic() - started_wall, strategy=strategy, end=end)

    def service_stats(self, name: str) -> dict:
        replies = self.bus.query(service_query(HOST, name, "stats"), timeout=2.0)
        stats = [m for _, m in replies if isinstance(m, ServiceStats)]
        return stats[0].custom if stats else {}

    def operator_stats(self) -> dict:
        return self.service_stats(OPERATOR)

    def recorder_stats(self) -> dict:
        return self.service_stats(RECORDER)

    def wait_for_recorder(self, finished: int, timeout_s: float = 30.0) -> int:
        """Until the recorder has committed or dropped every finished episode; returns the committed count."""
        deadline = time.monotonic() + timeout_s
        custom: dict = {}
        while time.monotonic() < deadline:
            custom = self.recorder_stats()
            if custom and custom.get("episodes_committed", 0) + custom.get("episodes_dropped", 0) >= finished:
                break
            time.sleep(0.2)
        return int(custom.get("episodes_committed", 0))


def wait_alive(bus: Bus, names: tuple[str, ...], supervisor: Supervisor, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        alive = {t.name for t in map(parse_service_token, bus.alive(f"{SERVICES}/**", 0.5)) if t}
        if set(names) <= alive:
            return
        supervisor.poll()
        failed = [c.entry.name for c in supervisor.children if c.state in ("failed", "exited")]
        if failed:
            raise RuntimeError(f"{', '.join(failed)} stopped while starting; see the logs in {supervisor.log_dir}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"{', '.join(sorted(set(names) - alive))} did not start within {timeout_s:g}s; "
                               f"see the logs in {supervisor.log_dir}")


def collect(config: CollectConfig, log_dir: Path,
            on_episode: Callable[[EpisodeOutcome, CollectReport], None] = lambda outcome, report: None,
            on_start: Callable[[Bus, Supervisor], Callable[[], None]] | None = None) -> CollectReport:
    """Bring the stack up, play ``config.episodes`` episodes with seeds seed, seed+1, ..., bring it down.
    ``on_start(client, supervisor)``, once the stack is up, may subscribe what it wants to watch and
    return what to run while episodes play."""
    log_dir.mkdir(parents=True, exist_ok=True)
    manifest_path = log_dir / "collect.yaml"
    manifest_path.write_text(yaml.safe_dump(stack_manifest(config), sort_keys=False))
    manifest = load_manifest(manifest_path)
    # Every verb that conducts episodes over a stack (collect, demo, policy eval) names its port --port.
    router = open_router(manifest.router_config(HOST), "collect-router", "--port")
    report = CollectReport()
    started = time.monotonic()
    supervisor = Supervisor(manifest, HOST, log_dir=log_dir)
    try:
        supervisor.start()
        client = Bus(BusConfig(mode="client", connect=manifest.hosts[HOST].zenoh.listen, listen=[]), producer="collect")
        try:
            wait_alive(client, tuple(c.entry.name for c in supervisor.children), supervisor)
            on_wait = on_start(client, supervisor) if on_start else (lambda: None)

            def check_stack() -> None:
                broken = [c.entry.name for c in supervisor.children if c.process and c.process.poll() is not None]
                if broken:
                    raise RuntimeError(f"{', '.join(broken)} stopped during the collection; see the logs in "
                                       f"{supervisor.log_dir}")

            conductor = Conductor(client, config, check_stack, on_wait)
            for index in range(config.episodes):
                outcome = conductor.run_episode(config.seed + index)
                report.outcomes.append(outcome)
                report.wall_s = time.monotonic() - started
                on_episode(outcome, report)
            report.committed = conductor.wait_for_recorder(len(report.outcomes))
        finally:
            client.close()
    finally:
        supervisor.stop()
        router.close()
    report.wall_s = time.monotonic() - started
    return report
