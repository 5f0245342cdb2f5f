"""An evaluation grid: policies x conditions x seeds of closed-loop in-process episodes (``chorus eval``),
the paper's tables as one reproducible, resumable experiment.

A grid file names the task, the policies (run directories or exported policies, by a short name), the
conditions and the seeds. Every episode is an independent job; its outcome is appended to a JSON-lines
results file as soon as it ends, so a grid that is killed, or moved to another machine with its results
file, continues where it stopped: episodes already in the file are not played again.

Conditions: ``in_distribution``; ``ood_colour`` (the green plate) and ``ood_position`` (just outside the
training range); and, for a Choice Policy, the selection ablations ``select_random``, ``select_mean``,
``head_<k>``, and ``head_best`` / ``head_worst`` (the proposal with the lowest / highest validation MSE at
the run's last epoch).
"""

from __future__ import annotations

import json
import multiprocessing
import re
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

    @field_validator("task")
    @classmethod
    def _known_task(cls, task: str) -> str:
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; there are: {', '.join(TASKS)}")
        return task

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


def pending(grid: GridConfig, grid_cells: list[Cell], done: list[dict]) -> Iterator[tuple[Cell, int]]:
    played = {(r["policy"], r["condition"], r["seed"]) for r in done}
    for cell in grid_cells:
        if cell.config is None:
            continue
        for seed in range(grid.seed, grid.seed + grid.episodes):
            if (cell.policy, cell.condition, seed) not in played:
                yield cell, seed


def run(grid: GridConfig, grid_cells: list[Cell], done: list[dict], results: Path, workers: int,
        on_episode: Callable[[Cell, Outcome], None]) -> float:
    """Play every episode of ``grid_cells`` not in ``done`` (what ``results`` holds), appending each to
    ``results`` as it ends; wall seconds spent. Ctrl-C lets the episodes under way finish (and be
    written) and starts no more."""
    jobs = list(pending(grid, grid_cells, done))
    started = time.perf_counter()
    results.parent.mkdir(parents=True, exist_ok=True)
    with results.open("a") as sink:
        def write(cell: Cell, outcome: Outcome) -> None:
            sink.write(json.dumps({"policy": cell.policy, "condition": cell.condition, "seed": outcome.seed,
                                   "path": str(cell.config.policy), "outcome": asdict(outcome)}) + "\n")
            sink.flush()
            on_episode(cell, outcome)

        if workers <= 1:
            for cell, seed in jobs:
                write(cell, evaluate_policy_episode(cell.config, seed))
        else:
            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(evaluate_policy_episode, cell.config, seed): cell for cell, seed in jobs}
                written = set()
                try:
                    for future in as_completed(futures):
                        write(futures[future], future.result())
                        written.add(future)
                except KeyboardInterrupt:
                    pool.shutdown(wait=True, cancel_futures=True)
                    for future, cell in futures.items():
                        if future not in written and future.done() and not future.cancelled() \
                                and future.exception() is None:
                            write(cell, future.result())
                    raise
    return time.perf_counter() - started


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
