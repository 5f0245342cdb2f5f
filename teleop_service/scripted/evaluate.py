"""Measure a scripted operator: N seeded episodes in process (see harness.py), how far each got, and
which strategies were drawn."""

from __future__ import annotations

import multiprocessing
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import partial

import numpy as np

from sim_service.tasks import TASKS
from teleop_service.scripted.harness import KINEMATIC, EpisodeResult, run_episode


@dataclass
class Evaluation:
    task: str
    results: list[EpisodeResult]
    wall_s: float

    @property
    def stages(self) -> tuple[str, ...]:
        return (*TASKS[self.task].stages, "success")

    def reached(self, stage: str) -> int:
        return sum(stage in r.stages for r in self.results)

    def table(self) -> str:
        n = len(self.results)
        lines = [f"task {self.task}: {n} episodes, {n / max(self.wall_s, 1e-9) * 60:.1f} episodes/min "
                 f"({self.wall_s:.0f} s wall)", "", f"{'stage':<12} {'reached':>8} {'rate':>6}"]
        for stage in self.stages:
            lines.append(f"{stage:<12} {self.reached(stage):>8} {self.reached(stage) / max(n, 1):>6.0%}")
        reasons = Counter(r.failure for r in self.results if r.failure)
        lines.append(f"{'failure':<12} {self.reached('failure'):>8} {self.reached('failure') / max(n, 1):>6.0%}"
                     + ("   (" + ", ".join(f"{reason} {count}" for reason, count in reasons.most_common()) + ")"
                        if reasons else ""))
        measures = sorted({k for r in self.results for k in r.outcome})
        if measures:
            lines += ["", "at the end of the episode (min / median / mean / max):"]
        for key in measures:
            values = np.array([r.outcome[key] for r in self.results if key in r.outcome])
            lines.append(f"  {key:<18} {values.min():.3f} / {np.median(values):.3f} / {values.mean():.3f} / {values.max():.3f}")
        unfinished = Counter(r.last_phase for r in self.results if not r.success)
        if unfinished:
            lines += ["", "unfinished episodes by the operator's last phase: "
                      + ", ".join(f"{phase} {count}" for phase, count in unfinished.most_common())]
        lines += ["", "strategies drawn:"]
        keys = sorted({k for r in self.results for k in r.strategy})
        for key in keys:
            values = [r.strategy[key] for r in self.results if key in r.strategy]
            if all(isinstance(v, float) for v in values):
                lines.append(f"  {key:<18} min {min(values):.3f}  mean {sum(values) / len(values):.3f}  max {max(values):.3f}")
            else:
                counts = Counter(values)
                lines.append(f"  {key:<18} " + "  ".join(f"{v}: {c}" for v, c in sorted(counts.items(), key=str)))
        return "\n".join(lines)


def evaluate(task: str, episodes: int, seed: int = 0, max_seconds: float = 90.0, workers: int = 1,
             base: str = KINEMATIC) -> Evaluation:
    """Episodes with seeds ``seed`` .. ``seed + episodes - 1``, in ``workers`` processes (each builds
    its own simulator; episodes are independent and seeded, so the split changes no result). ``base``:
    how a free-standing robot moves (harness.KINEMATIC or a locomotion policy)."""
    started = time.perf_counter()
    seeds = range(seed, seed + episodes)
    play = partial(run_episode, task, max_seconds=max_seconds, base=base)
    if workers <= 1:
        results = [play(s) for s in seeds]
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(play, seeds))
    return Evaluation(task=task, results=results, wall_s=time.perf_counter() - started)
