"""The episode conductor: episodes played on the whole stack over Zenoh (``episodes.stack``), for
``chorus collect``, ``chorus policy eval`` and ``chorus demo`` alike; only their driver differs.

For each episode it asks the simulator for a reset with the episode's seed and the strategy the driver
will play (so the strategy is stored with the episode), then watches the task's events until success,
failure, the end of the scripted operator's plan or the time limit, and ends the episode; the recorder
commits it (or, unless asked to keep failures, drops it).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from episodes.stack import HOST, RECORDER, ROBOT, StackConfig, check_running, running_stack
from robots import default_spec
from schemas.messages import SCHEMA_VERSION, Header, ResetRequest, RobotState, TaskEvent
from schemas.service_info import ServiceStats
from schemas.topics import Topics, service_query
from services.bus import Bus
from services.supervisor import Supervisor

# Once the operator's plan is over, how long the task may still take to report (a plate settling).
PLAN_DONE_GRACE_S = 2.0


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
class StackReport:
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
            "outcomes": [{"episode": o.episode, "seed": o.seed, "success": o.success, "end": o.end,
                          "stages": o.stages, "sim_s": round(o.sim_s, 2)} for o in self.outcomes],
        }


class Conductor:
    """Runs episodes on a stack that is up, as a client of its router."""

    def __init__(self, bus: Bus, config: StackConfig, check_stack: Callable[[], None] = lambda: None,
                 on_wait: Callable[[], None] = lambda: None) -> None:
        """``check_stack`` raises when a service died; ``on_wait`` runs a few times a second while an
        episode plays (a live display)."""
        self.bus, self.config, self.check_stack, self.on_wait = bus, config, check_stack, on_wait
        self.driver = config.driver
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
        strategy = self.driver.strategy(self.config, seed, self.spec)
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
                if (plan_done_at is None and self.driver.reports_plan
                        and self.service_stats(self.driver.service).get("plan_done")):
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

    def wait_for_recorder(self, finished: int, timeout_s: float = 30.0) -> int:
        """Until the recorder has committed or dropped every finished episode; returns the committed count."""
        deadline = time.monotonic() + timeout_s
        custom: dict = {}
        while time.monotonic() < deadline:
            custom = self.service_stats(RECORDER)
            if custom and custom.get("episodes_committed", 0) + custom.get("episodes_dropped", 0) >= finished:
                break
            time.sleep(0.2)
        return int(custom.get("episodes_committed", 0))


def conduct(config: StackConfig, log_dir: Path,
            on_episode: Callable[[EpisodeOutcome, StackReport], None] = lambda outcome, report: None,
            on_start: Callable[[Bus, Supervisor], Callable[[], None]] | None = None) -> StackReport:
    """Bring the stack up, play ``config.episodes`` episodes with seeds seed, seed+1, ..., bring it down.
    ``on_start(client, supervisor)``, once the stack is up, may subscribe what it wants to watch and
    return what to run while episodes play."""
    report = StackReport()
    started = time.monotonic()
    with running_stack(config, log_dir) as (client, supervisor):
        on_wait = on_start(client, supervisor) if on_start else (lambda: None)
        conductor = Conductor(client, config, lambda: check_running(supervisor), on_wait)
        for index in range(config.episodes):
            outcome = conductor.run_episode(config.seed + index)
            report.outcomes.append(outcome)
            report.wall_s = time.monotonic() - started
            on_episode(outcome, report)
        report.committed = conductor.wait_for_recorder(len(report.outcomes))
    report.wall_s = time.monotonic() - started
    return report
