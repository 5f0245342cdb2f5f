"""The whole stack on this machine, as separate processes over Zenoh, for conducting episodes.

Simulator, whole-body controller, a driver (the scripted operator, or the policy service running a
trained policy), the locomotion policy on a free-standing task, and the episode recorder, written into
one manifest: in lockstep by default (the simulator is the clock, so an episode runs as fast as the
slowest service allows and a seed gives the same episode), or in real time as on a robot. The manifest
is written beside the logs, so a run can be repeated by hand with ``chorus up``.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar, Iterator, Protocol

import yaml

from robots import DEFAULT_SPEC_PATH
from schemas.robot_spec import RobotSpec
from schemas.topics import SERVICES, parse_service_token
from services.bus import Bus, BusConfig, EndpointInUse, free_tcp_port, open_router
from services.manifest import load_manifest
from services.supervisor import Supervisor
from sim_service.tasks import TASKS
from teleop_service.scripted.harness import OPERATORS, default_episode_s

HOST = "local"
ROBOT = "sim0"
RECORDER = "episodes"


class StackDriver(Protocol):
    """Who drives the robot: the manifest entry of its service and what an episode records of it."""

    service: ClassVar[str]  # the driving service's name in the manifest
    reports_plan: ClassVar[bool]  # its stats say ``plan_done`` once it has nothing more to do in an episode

    @property
    def source(self) -> str:
        """The controller's command source (``teleop`` or ``policy:NAME@VERSION``)."""

    def manifest_entry(self, config: StackConfig) -> dict:
        """The driving service, as the manifest names it (without host and restart)."""

    def strategy(self, config: StackConfig, seed: int, spec: RobotSpec) -> dict:
        """What the driver will do in the episode of ``seed``, stored with the episode."""


@dataclass
class OperatorDriver:
    """The scripted operator of the task, drawing its strategy from each episode's seed."""

    service: ClassVar[str] = "operator"
    reports_plan: ClassVar[bool] = True

    @property
    def source(self) -> str:
        return "teleop"

    def manifest_entry(self, config: StackConfig) -> dict:
        return {"name": self.service, "kind": "scripted_teleop", "rates": {"loop": 20},
                "params": {"task": config.task, "hand_eye": config.hand_eye}}

    def strategy(self, config: StackConfig, seed: int, spec: RobotSpec) -> dict:
        operator = OPERATORS[config.task](spec, seed, None, DEFAULT_SPEC_PATH)
        strategy = dict(operator.strategy)
        strategy["hand_eye"] = config.hand_eye
        return strategy


@dataclass
class PolicyServiceDriver:
    """A trained policy (a run or exported directory) in the policy service."""

    checkpoint: Path
    name: str = "policy"
    version: str = "v1"
    params: dict = field(default_factory=dict)  # more PolicyParams: an ablation's selection, say
    service: ClassVar[str] = "policy"
    reports_plan: ClassVar[bool] = False

    def __post_init__(self) -> None:
        if not Path(self.checkpoint).is_dir():
            raise ValueError(f"policy checkpoint {self.checkpoint}: no such run directory")

    @property
    def source(self) -> str:
        return f"policy:{self.name}@{self.version}"

    def manifest_entry(self, config: StackConfig) -> dict:
        return {"name": self.service, "kind": "policy", "version": self.version, "rates": {"loop": 20},
                "params": {"checkpoint": str(Path(self.checkpoint).resolve()), "name": self.name, **self.params}}

    def strategy(self, config: StackConfig, seed: int, spec: RobotSpec) -> dict:
        return {"driver": self.source, "hand_eye": config.hand_eye}


@dataclass
class StackConfig:
    task: str
    episodes: int
    out: Path
    seed: int = 0
    driver: StackDriver = field(default_factory=OperatorDriver)
    hand_eye: bool = True
    keep_failures: bool = False
    max_episode_s: float | None = None  # None: the task's usual length, default_episode_s
    cameras: list[str] | None = None  # default: every camera of the robot
    camera_resolution: tuple[int, int] = (128, 128)
    port: int = 0  # the router's local port; 0: a free one, drawn when the stack starts
    lockstep_timeout_s: float = 20.0
    timing: str = "lockstep"  # or "realtime": every service on its own wall clock, as on a robot
    # A free-standing task walks on the shipped locomotion policy; True: the base follows the walking
    # command instead (the legs then do nothing), for comparison.
    kinematic_base: bool = False
    views: list[str] = field(default_factory=list)  # scene cameras published for people to watch

    def __post_init__(self) -> None:
        if self.task not in OPERATORS:
            raise ValueError(f"no scripted operator for task {self.task!r}; there are: {', '.join(OPERATORS)}")
        if self.episodes < 1:
            raise ValueError(f"--episodes must be at least 1, got {self.episodes}")
        if self.max_episode_s is None:
            self.max_episode_s = default_episode_s(self.task, self.kinematic_base)
        if not 0 < self.max_episode_s <= 3600:
            raise ValueError(f"--max-episode-s must be in (0, 3600], got {self.max_episode_s}")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"--port must be in [0, 65535] (0: a free one), got {self.port}")
        if self.timing not in ("lockstep", "realtime"):
            raise ValueError(f"timing must be lockstep or realtime, not {self.timing!r}")


def stack_manifest(config: StackConfig) -> dict:
    """The manifest of the stack: simulator, controller, driver, legs where the task walks, recorder."""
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
             "params": {"source": config.driver.source, "variant": task.variant, "device_frame": "robot"}},
            {**config.driver.manifest_entry(config), "host": HOST, "restart": "never"},
            *legs,
            {"name": RECORDER, "kind": "episode_recorder", "host": HOST, "restart": "never", "rates": {"loop": 50},
             "params": recorder},
        ],
    }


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


def check_running(supervisor: Supervisor) -> None:
    """Raises when a service of the stack has stopped."""
    broken = [c.entry.name for c in supervisor.children if c.process and c.process.poll() is not None]
    if broken:
        raise RuntimeError(f"{', '.join(broken)} stopped during the collection; see the logs in {supervisor.log_dir}")


@contextmanager
def running_stack(config: StackConfig, log_dir: Path) -> Iterator[tuple[Bus, Supervisor]]:
    """Write the manifest into ``log_dir``, open the router, start every service and wait until all are
    alive; yields a client of the router and the supervisor, and brings everything down on leaving."""
    log_dir.mkdir(parents=True, exist_ok=True)
    manifest_path = log_dir / "collect.yaml"
    # Every verb that conducts episodes over a stack (collect, demo, policy eval) names its port --port.
    for attempt in range(3 if config.port == 0 else 1):
        chosen = replace(config, port=config.port or free_tcp_port())
        manifest_path.write_text(yaml.safe_dump(stack_manifest(chosen), sort_keys=False))
        manifest = load_manifest(manifest_path)
        try:
            router = open_router(manifest.router_config(HOST), "collect-router", "--port")
            break
        except EndpointInUse:
            if config.port or attempt == 2:  # a drawn port taken between the draw and the bind: draw again
                raise
    supervisor = Supervisor(manifest, HOST, log_dir=log_dir)
    try:
        supervisor.start()
        client = Bus(BusConfig(mode="client", connect=manifest.hosts[HOST].zenoh.listen, listen=[]), producer="collect")
        try:
            wait_alive(client, tuple(c.entry.name for c in supervisor.children), supervisor)
            yield client, supervisor
        finally:
            client.close()
    finally:
        supervisor.stop()
        router.close()
