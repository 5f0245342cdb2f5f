"""Many in-process episodes (inprocess.play) in a pool of processes: scripted demonstrations recorded
into an episode dataset (``chorus collect --in-process``), and closed-loop policy evaluations
(``chorus policy eval --in-process``). Episodes are seeded and independent, so how they are split
between workers changes no result; each worker builds its own simulator once."""

from __future__ import annotations

import functools
import multiprocessing
import subprocess
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import torch

from episodes.inprocess import Driver, EpisodeResult, Recording, ScriptedDriver, play
from episodes.noise import NoiseConfig
from episodes.policy_driver import PolicyDriver
from episodes.rollout_video import RolloutVideo
from episodes.takeover import TakeoverDriver, draw_takeover_s
from policy_service.policy import Policy
from robots import DEFAULT_SPEC_PATH, default_spec
from schemas.robot_spec import RobotSpec
from services.recording.episodes import DatasetWriter
from teleop_service.scripted.harness import OPERATORS, default_episode_s

SIMULATION_ONLY = "observation.scene.*"


@functools.cache
def code_commit() -> str:
    """The commit of the code this process loaded (``+dirty`` with uncommitted changes), recorded with the
    data; read once, when the process first asks."""
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


@dataclass
class DemoConfig:
    task: str
    out: Path
    cameras: list[str]
    resolution: int = 96
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    hand_eye: bool = True
    keep_failures: bool = False
    max_episode_s: float | None = None  # None: the task's usual length
    strategy: dict = field(default_factory=dict)  # pinned strategy values (the rest are drawn per episode)
    # A policy (run directory or export) that drives each episode until the operator takes over at a time
    # drawn from takeover_window_s (episodes/takeover.py); None: the operator drives from the start.
    takeover_from: Path | None = None
    takeover_window_s: tuple[float, float] = (2.0, 18.0)

    def __post_init__(self) -> None:
        if self.task not in OPERATORS:
            raise ValueError(f"no scripted operator for task {self.task!r}; there are: {', '.join(OPERATORS)}")
        low, high = self.takeover_window_s
        if not 0.0 <= low <= high:
            raise ValueError(f"takeover window must be 0 <= start <= end seconds, got {low:g}:{high:g}")
        if self.max_episode_s is None:
            self.max_episode_s = default_episode_s(self.task)
        if not 0 < self.max_episode_s <= 3600:
            raise ValueError(f"max episode length must be in (0, 3600] s, got {self.max_episode_s}")
        if not 16 <= self.resolution <= 512:
            raise ValueError(f"resolution must be in [16, 512] pixels, got {self.resolution}")
        drawn = OPERATORS[self.task](default_spec(), 0, None, DEFAULT_SPEC_PATH).strategy
        unknown = sorted(set(self.strategy) - set(drawn))
        if unknown:
            raise ValueError(f"the {self.task} operator draws no strategy {', '.join(unknown)}; it draws: "
                             f"{', '.join(drawn)}")
        self.strategy = {key: _as_type_of(drawn[key], key, value) for key, value in self.strategy.items()}


def _as_type_of(drawn: object, key: str, value: object) -> object:
    """``value`` (from the command line: often a string) as the type the operator draws for ``key``."""
    try:
        if isinstance(drawn, bool):
            if str(value).lower() not in ("true", "false"):
                raise ValueError
            return str(value).lower() == "true"
        return type(drawn)(value)
    except (TypeError, ValueError):
        raise ValueError(f"strategy {key}={value!r}: must be of type {type(drawn).__name__} (drawn e.g. {drawn!r})") from None


@dataclass
class Outcome:
    seed: int
    success: bool
    stages: dict[str, float]
    sim_s: float
    wall_s: float
    strategy: dict
    last_phase: str
    failure: str
    committed: bool = False
    scene: dict = field(default_factory=dict)  # what the reset drew (the plate's place and colour, ...)
    measures: dict[str, float] = field(default_factory=dict)  # the task's continuous measure (Task.outcome)
    chosen: list[int] = field(default_factory=list)  # Choice: the executed proposal at each prediction

    @classmethod
    def of(cls, seed: int, result: EpisodeResult, **extra) -> Outcome:
        return cls(seed=seed, success=result.success, stages=result.stages, sim_s=result.sim_s,
                   wall_s=result.wall_s, strategy=result.strategy, last_phase=result.last_phase,
                   failure=result.failure, measures=result.outcome, scene=result.episode, **extra)

    def line(self) -> str:
        stages = ", ".join(f"{k} {v:.1f} s" for k, v in self.stages.items()) or "no stage"
        return f"seed {self.seed}: {'success' if self.success else 'no success'}; {stages}; " \
               f"{self.sim_s:.1f} s simulated in {self.wall_s:.1f} s"


_WRITERS: dict[str, DatasetWriter] = {}


def record_demonstration(config: DemoConfig, seed: int) -> Outcome:
    """One scripted episode, committed to the dataset if it succeeded (or failures are kept). With
    ``config.takeover_from``, a policy drives first and only the operator's part is recorded; an episode
    in which the policy reached a stage before the takeover is not kept (the plan starts from the table)."""
    spec = default_spec()
    key = str(config.out.resolve())
    if key not in _WRITERS:
        _WRITERS[key] = DatasetWriter(config.out, spec)
    make_operator = OPERATORS[config.task]
    pinned = config.strategy or None
    operator = make_operator(spec, seed, pinned, DEFAULT_SPEC_PATH)
    strategy = {**operator.strategy, "hand_eye": config.hand_eye}
    source = {"engine": "in-process", "seed": seed, "commit": code_commit(), "noise_sigma_rad": config.noise.sigma_rad,
              "noise_tau_s": config.noise.tau_s, "noise_groups": ",".join(config.noise.groups),
              "simulation_only": SIMULATION_ONLY, "resolution": config.resolution}
    takeover_s = None
    if config.takeover_from is not None:
        takeover_s = draw_takeover_s(seed, config.takeover_window_s)
        source.update(takeover_s=takeover_s, takeover_from=str(config.takeover_from))
        strategy["takeover_s"] = takeover_s

    def make_driver(spec_: RobotSpec, info: dict) -> Driver:
        scripted = ScriptedDriver(operator, config.hand_eye)
        if takeover_s is None:
            return scripted
        torch.set_num_threads(1)  # one worker, one core
        policy = _policy(config.takeover_from)
        policy.generator.manual_seed(seed)
        return TakeoverDriver(PolicyDriver(policy, spec_), scripted, takeover_s)

    writer = _WRITERS[key].begin_episode(config.task, 20.0, strategy, source)
    try:
        result = play(config.task, seed, make_driver, config.max_episode_s,
                      Recording(writer, config.cameras, config.resolution), config.noise)
        before = takeover_s is not None and any(t < takeover_s for t in result.stages.values())
        keep = (result.success or config.keep_failures) and not before
        if keep and writer.num_steps:
            writer.commit(result.success)
        else:
            writer.abort()
    except BaseException:
        writer.abort()
        raise
    return Outcome.of(seed, result, committed=keep)


@dataclass
class EvalConfig:
    task: str
    policy: Path
    selection: str = "score"
    head: int = 0
    max_episode_s: float = 60.0
    out_of_distribution: bool = False
    ood_kind: str | None = None
    threads: int = 1
    execute_steps: int | None = None  # None: the policy's own
    temporal_ensemble: float | None = None


_POLICIES: dict[tuple, Policy] = {}


def _policy(run: Path, selection: str = "score", head: int = 0) -> Policy:
    """The policy at ``run``, loaded once per process."""
    key = (str(run), selection, head)
    if key not in _POLICIES:
        _POLICIES[key] = Policy.load(run, selection=selection, head=head, seed=0)
    return _POLICIES[key]


def evaluate_policy_episode(config: EvalConfig, seed: int, video: Path | None = None, video_title: str = "") -> Outcome:
    """One closed-loop episode of a trained policy (its cameras at its own image size); with ``video``, its
    rollout as an MP4 there (episodes/rollout_video.py)."""
    torch.set_num_threads(config.threads)
    policy = _policy(config.policy, config.selection, config.head)
    policy.generator.manual_seed(seed)
    encoder = policy.config.encoder
    drivers: list[PolicyDriver] = []

    def make_driver(spec, info) -> PolicyDriver:
        drivers.append(PolicyDriver(policy, spec, config.execute_steps, config.temporal_ensemble))
        return drivers[-1]

    recording = Recording(None, list(encoder.cameras), encoder.image_size, scene=True)
    rollout = RolloutVideo(video, default_spec(), video_title or f"seed {seed}") if video is not None else None
    result = play(config.task, seed, make_driver, config.max_episode_s, recording,
                  out_of_distribution=config.out_of_distribution, ood_kind=config.ood_kind, watch=rollout)
    if rollout is not None:
        rollout.finish(result)
    return Outcome.of(seed, result, chosen=[index for _, index in drivers[0].chosen])


def run_pool(job: Callable[[int], Outcome], seeds: Iterable[int], workers: int,
             on_outcome: Callable[[Outcome], None] = lambda outcome: None) -> list[Outcome]:
    """``job`` on every seed, in ``workers`` spawned processes (zenoh and MuJoCo's GL do not survive a
    fork), outcomes in seed order."""
    seeds = list(seeds)
    outcomes: dict[int, Outcome] = {}
    if workers <= 1:
        for seed in seeds:
            outcomes[seed] = job(seed)
            on_outcome(outcomes[seed])
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(job, seed): seed for seed in seeds}
            try:
                for future in as_completed(futures):
                    outcome = future.result()
                    outcomes[outcome.seed] = outcome
                    on_outcome(outcome)
            except KeyboardInterrupt:
                # The episodes under way finish (each commits or aborts whole); the queued ones never start.
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    return [outcomes[s] for s in seeds]


def summarize(outcomes: list[Outcome], stages: tuple[str, ...], wall_s: float) -> dict:
    n = len(outcomes)
    measures = sorted({k for o in outcomes for k in o.measures})
    return {"episodes": n, "successes": sum(o.success for o in outcomes),
            "measures_median": {k: float(np.median([o.measures[k] for o in outcomes if k in o.measures]))
                                for k in measures},
            "stages": {s: sum(s in o.stages for o in outcomes) for s in (*stages, "success")},
            "wall_s": round(wall_s, 1), "sim_s": round(sum(o.sim_s for o in outcomes), 1),
            "episodes_per_hour": round(3600 * n / wall_s, 1) if wall_s else 0.0,
            "outcomes": [asdict(o) for o in outcomes]}


def timed(function: Callable[[], list[Outcome]]) -> tuple[list[Outcome], float]:
    started = time.perf_counter()
    result = function()
    return result, time.perf_counter() - started

