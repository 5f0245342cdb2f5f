"""An evaluation grid: policies x conditions x seeds of closed-loop in-process episodes (``chorus eval``),
the paper's tables as one reproducible, resumable experiment.

A grid file names the task, the policies (run directories or exported policies, by a short name), the
conditions and the seeds. Every episode is an independent job; its outcome is appended to a JSON-lines
results file as soon as it ends, so a grid that is killed, or moved to another machine with its results
file, continues where it stopped: episodes already in the file are not played again. Episodes run in a local
process pool or as tasks on a Ray cluster (episodes/grid_ray.py); the first ``videos`` of each cell are
filmed (episodes/rollout_video.py) into a folder beside the results file.

Conditions: ``in_distribution``; ``ood_colour`` (the green plate) and ``ood_position`` (just outside the
training range); and, for a Choice Policy, the selection ablations ``select_random``, ``select_mean``,
``head_<k>``, and ``head_best`` / ``head_worst`` (the proposal with the lowest / highest validation MSE at
the run's last epoch).
"""

from __future__ import annotations

import json
import multiprocessing
import re
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterator

from pydantic import BaseModel, ConfigDict, Field, field_validator

from episodes.batch import EvalConfig, Outcome, evaluate_policy_episode
from policy_service.checkpoint import PolicyMeta
from sim_service.tasks import TASKS

FIXED_CONDITIONS = ("in_distribution", "ood_colour", "ood_position", "select_random", "select_mean",
                    "head_best", "head_worst")
HEAD = re.compile(r"head_(\d+)")
NAME = re.compile(r"[A-Za-z0-9_.-]+")
SELECTIONS = {"select_random": "random", "select_mean": "mean"}


class GridConfig(BaseModel):
    """A grid file (YAML or JSON)."""

    model_config = ConfigDict(extra="forbid")

    task: str = "dishwasher"
    episodes: int = Field(default=30, ge=1, le=10_000, description="episodes per cell")
    seed: int = Field(default=5000, ge=0, description="seed of each cell's first episode")
    max_episode_s: float = Field(default=80.0, gt=0, le=3600)
    execute_steps: int | None = Field(default=None, ge=1, description="executed steps of a chunk (None: each policy's)")
    policies: dict[str, Path] = Field(min_length=1, description="short name -> run directory or exported policy")
    conditions: list[str] = Field(default=["in_distribution"], min_length=1)
    videos: int = Field(default=0, ge=0, le=10_000, description="the first episodes of each cell recorded as MP4")

    @field_validator("task")
    @classmethod
    def _known_task(cls, task: str) -> str:
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; there are: {', '.join(TASKS)}")
        return task

    @field_validator("policies")
    @classmethod
    def _plain_names(cls, policies: dict[str, Path]) -> dict[str, Path]:
        odd = [name for name in policies if not NAME.fullmatch(name)]
        if odd:  # a name is part of a video's file name
            raise ValueError(f"policy names {odd}: use letters, digits, '_', '-' and '.' only")
        return policies

    @field_validator("conditions")
    @classmethod
    def _known_conditions(cls, conditions: list[str]) -> list[str]:
        unknown = [c for c in conditions if c not in FIXED_CONDITIONS and not HEAD.fullmatch(c)]
        if unknown:
            raise ValueError(f"unknown conditions {unknown}; choose from {', '.join(FIXED_CONDITIONS)} or head_<k>")
        return conditions


@dataclass(frozen=True)
class Cell:
    policy: str
    condition: str
    config: EvalConfig | None  # None: the condition does not apply to this policy
    why_not: str = ""


def _meta(path: Path) -> PolicyMeta:
    try:
        return PolicyMeta.model_validate_json((path / "policy.json").read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"policy {path}: not a run directory or exported policy (policy.json): {error}") from None


def _ranked_head(path: Path, best: bool) -> int:
    """The proposal with the lowest (``best``) or highest validation MSE at the run's last epoch."""
    metrics = path / "metrics.jsonl"
    if not metrics.is_file():
        raise ValueError(f"policy {path}: head_best / head_worst read the run's metrics.jsonl, which is not there "
                         "(an exported policy has none: name the run directory)")
    lines = [line for line in metrics.read_text().splitlines() if line.strip()]
    mse = json.loads(lines[-1]).get("val_per_proposal_mse") if lines else None
    if not mse:
        raise ValueError(f"{metrics}: no val_per_proposal_mse in the last epoch")
    ranked = sorted(range(len(mse)), key=mse.__getitem__)
    return ranked[0] if best else ranked[-1]


def cells(grid: GridConfig) -> list[Cell]:
    """Every policy x condition, with the evaluation each plays (or why it does not apply)."""
    out = []
    for name, path in grid.policies.items():
        kind = _meta(path).config.policy
        for condition in grid.conditions:
            base = dict(task=grid.task, policy=path, max_episode_s=grid.max_episode_s, execute_steps=grid.execute_steps)
            selection, head = "score", 0
            if condition in SELECTIONS:
                selection = SELECTIONS[condition]
            elif condition in ("head_best", "head_worst") or HEAD.fullmatch(condition):
                selection = "head"
            if selection != "score" and kind != "choice":
                out.append(Cell(name, condition, None, f"a selection ablation; {name} is {kind}"))
                continue
            if condition in ("head_best", "head_worst"):
                head = _ranked_head(path, condition == "head_best")
            elif HEAD.fullmatch(condition):
                head = int(HEAD.fullmatch(condition).group(1))
            ood = condition.removeprefix("ood_") if condition.startswith("ood_") else None
            out.append(Cell(name, condition, EvalConfig(**base, selection=selection, head=head,
                                                        out_of_distribution=ood is not None, ood_kind=ood)))
    return out


def read_results(path: Path) -> tuple[list[dict], int]:
    """The results file's episodes, and how many lines could not be read (a line cut by a kill)."""
    if not path.exists():
        return [], 0
    rows, unreadable = [], 0
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            if not {"policy", "condition", "seed", "outcome"} <= set(row):
                raise ValueError
            rows.append(row)
        except ValueError:
            unreadable += 1
    return rows, unreadable


@dataclass(frozen=True)
class Job:
    cell: Cell
    seed: int
    video_title: str | None  # None: no video of this episode


@dataclass
class Played:
    outcome: Outcome
    video: bytes | None  # the MP4, carried back as bytes from whichever process or machine played it


def pending(grid: GridConfig, grid_cells: list[Cell], done: list[dict], videos: int = 0) -> Iterator[Job]:
    """The episodes not yet in ``done``; the first ``videos`` seeds of each cell are filmed."""
    played = {(r["policy"], r["condition"], r["seed"]) for r in done}
    for cell in grid_cells:
        if cell.config is None:
            continue
        for seed in range(grid.seed, grid.seed + grid.episodes):
            if (cell.policy, cell.condition, seed) not in played:
                filmed = seed < grid.seed + videos
                yield Job(cell, seed, f"{cell.policy} / {cell.condition}, seed {seed}" if filmed else None)


def play_job(config: EvalConfig, seed: int, video_title: str | None) -> Played:
    """One grid episode in this process. A video is written to a scratch file and read back, so that it
    travels with the outcome (from a pool worker or a Ray node) to the machine writing the results."""
    if video_title is None:
        return Played(evaluate_policy_episode(config, seed), None)
    with tempfile.TemporaryDirectory(prefix="chorus-rollout-") as scratch:
        path = Path(scratch) / "rollout.mp4"
        outcome = evaluate_policy_episode(config, seed, path, video_title)
        return Played(outcome, path.read_bytes())


def videos_dir(results: Path) -> Path:
    return results.with_name(f"{results.stem}_videos")


Writer = Callable[[Job, Played], None]


def run(grid: GridConfig, grid_cells: list[Cell], done: list[dict], results: Path, workers: int,
        on_episode: Callable[[Cell, Outcome], None], videos: int | None = None,
        ray_address: str | None = None) -> float:
    """Play every episode of ``grid_cells`` not in ``done`` (what ``results`` holds), appending each to
    ``results`` as it ends; wall seconds spent. ``videos`` (default the grid's): the first seeds of each
    cell recorded as MP4s beside the results (``<results>_videos/``; each row names its file relative to
    the results' folder). Episodes run in ``workers`` local processes, or as tasks on the Ray cluster at
    ``ray_address`` (episodes/grid_ray.py). Ctrl-C lets the episodes under way finish (and be written)
    and starts no more."""
    jobs = list(pending(grid, grid_cells, done, grid.videos if videos is None else videos))
    started = time.perf_counter()
    results.parent.mkdir(parents=True, exist_ok=True)
    with results.open("a") as sink:
        def write(job: Job, played: Played) -> None:
            row = {"policy": job.cell.policy, "condition": job.cell.condition, "seed": played.outcome.seed,
                   "path": str(job.cell.config.policy), "outcome": asdict(played.outcome)}
            if played.video is not None:  # the file first: a row never names a video that is not there
                video = videos_dir(results) / f"{job.cell.policy}_{job.cell.condition}_{job.seed}.mp4"
                video.parent.mkdir(exist_ok=True)
                video.write_bytes(played.video)
                row["video"] = str(video.relative_to(results.parent))
            sink.write(json.dumps(row) + "\n")
            sink.flush()
            on_episode(job.cell, played.outcome)

        if ray_address is not None and jobs:  # no pending episode: no cluster to connect to
            from episodes.grid_ray import run_on_ray

            run_on_ray(ray_address, jobs, write, local_cpus=workers)
        elif workers <= 1:
            for job in jobs:
                write(job, play_job(job.cell.config, job.seed, job.video_title))
        else:
            _run_pool(jobs, workers, write)
    return time.perf_counter() - started


def _run_pool(jobs: list[Job], workers: int, write: Writer) -> None:
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(play_job, job.cell.config, job.seed, job.video_title): job for job in jobs}
        written = set()
        try:
            for future in as_completed(futures):
                write(futures[future], future.result())
                written.add(future)
        except KeyboardInterrupt:
            pool.shutdown(wait=True, cancel_futures=True)
            for future, job in futures.items():
                if future not in written and future.done() and not future.cancelled() and future.exception() is None:
                    write(job, future.result())
            raise


def summarize(grid: GridConfig, grid_cells: list[Cell], done: list[dict]) -> list[dict]:
    """Per cell in grid order: episodes played of those the grid asks for, and the count reaching each
    stage (and success), from the results of this grid's seeds."""
    seeds = range(grid.seed, grid.seed + grid.episodes)
    stages = (*TASKS[grid.task].stages, "success")
    rows = []
    for cell in grid_cells:
        outcomes = {r["seed"]: r["outcome"] for r in done
                    if r["policy"] == cell.policy and r["condition"] == cell.condition and r["seed"] in seeds}
        head = cell.config.head if cell.config is not None and cell.config.selection == "head" else None
        rows.append({"policy": cell.policy, "condition": cell.condition, "head": head, "skipped": cell.why_not,
                     "episodes": len(outcomes), "of": grid.episodes,
                     "stages": {s: sum(s in o["stages"] or (s == "success" and o["success"]) for o in outcomes.values())
                                for s in stages}})
    return rows
