"""``chorus bench restart``: how soon a service killed with SIGKILL is live again, restarted cold (a new
process that imports everything) and by its warm standby, in the same run, with the ratio.

A stack of one host (deploy/restart_bench.yaml by default) runs under a Supervisor, once without
standbys and once with; its router listens on a free port. Each service in turn, after it has run long
enough to count as stable (so its restart is immediate, as after a crash in service), is killed, and the
time is taken from the kill to the first sample it publishes again, on the keys only it published before
(its first state, targets or commands), after its new liveliness token; a service that publishes
nothing (a recorder) is live with its token. The supervisor is polled every 50 ms, as ``chorus up``
polls it."""

from __future__ import annotations

import os
import signal
import statistics
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import psutil
import yaml
import zenoh

from schemas.service_info import ServiceStats
from schemas.topics import SERVICES, parse_service_token, service_query
from services.bench_stack import POLL_S, one_host_on_port
from services.bus import Bus, BusConfig, on_a_free_port, open_router
from services.manifest import Manifest, load_manifest
from services.supervisor import Child, Supervisor

MODES = ("cold", "warm")


@dataclass
class Restart:
    """One kill and what followed."""

    service: str
    kind: str
    mode: str  # cold or warm: how the supervisor restarted it
    live_s: float  # from the kill to the first sample of the new process (its token for a silent service)
    token_s: float  # from the kill to its new liveliness token
    live_on: str  # the keys watched, or "token"
    standby_rss_mib: float | None = None  # the standby waiting behind it at the kill: resident
    standby_uss_mib: float | None = None  # and its own (no page shared with another process)


# -- the manifest ----------------------------------------------------------------------------------------

def bench_manifest(data: dict[str, Any], port: int, standby: bool, source: Path) -> dict[str, Any]:
    """``data`` (a one-host manifest) listening on ``port``, every service restarted on failure, with
    warm standbys or without. ``source``: where ``data`` was read, for the error that names it."""
    return one_host_on_port(data, port, source, "restart", standby, {"restart": "on-failure", "standby": standby})


# -- the figures ---------------------------------------------------------------------------------------------

def restart_rows(restarts: list[Restart]) -> list[dict[str, Any]]:
    """Per service: median and worst time to live cold and warm, the ratio of the medians, the standby's
    memory."""
    rows = []
    for service in dict.fromkeys(r.service for r in restarts):
        mine = [r for r in restarts if r.service == service]
        row: dict[str, Any] = {"service": service, "kind": mine[0].kind, "live_on": mine[0].live_on}
        for mode in MODES:
            times = [r.live_s for r in mine if r.mode == mode]
            row[f"{mode}_n"] = len(times)
            row[f"{mode}_median_s"] = statistics.median(times) if times else None
            row[f"{mode}_max_s"] = max(times) if times else None
        cold, warm = row["cold_median_s"], row["warm_median_s"]
        row["ratio"] = cold / warm if cold is not None and warm else None
        for measure in ("standby_rss_mib", "standby_uss_mib"):
            memory = [getattr(r, measure) for r in mine if getattr(r, measure) is not None]
            row[measure] = max(memory) if memory else None
        rows.append(row)
    return rows


def key_summary(keys: list[str]) -> str:
    """Keys for a table cell: several under one first chunk as ``chunk/*``; no key: a silent service,
    live with its token."""
    if not keys:
        return "token"
    groups: dict[str, list[str]] = {}
    for key in keys:
        groups.setdefault(key.split("/")[0], []).append(key)
    return ", ".join(members[0] if len(members) == 1 else f"{first}/*" for first, members in groups.items())


# -- the measurement -----------------------------------------------------------------------------------------

class Arrivals:
    """When samples arrive, per key, and when services' tokens appear, per (name, pid): filled in
    Zenoh's threads, read by the benchmark."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.tokens: dict[tuple[str, int], float] = {}
        self.samples: dict[str, list[float]] = {}

    def on_token(self, sample: zenoh.Sample) -> None:
        token = parse_service_token(str(sample.key_expr))
        if token is not None and sample.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self.tokens.setdefault((token.name, token.pid), time.monotonic())

    def on_sample_of(self, key: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(_: zenoh.Sample) -> None:
            now = time.monotonic()
            with self._lock:
                self.samples.setdefault(key, []).append(now)
        return on_sample

    def token_after(self, name: str, old_pid: int, since: float) -> float | None:
        with self._lock:
            times = [t for (n, pid), t in self.tokens.items() if n == name and pid != old_pid and t >= since]
        return min(times) if times else None

    def first_sample_after(self, keys: list[str], since: float) -> float | None:
        with self._lock:
            times = [t for key in keys for t in self.samples.get(key, ()) if t >= since]
        return min(times) if times else None


class RestartBench:
    """One stack under a supervisor, on its own router and port, killed service by service."""

    def __init__(self, manifest: Manifest, host: str, standby: bool, log_dir: Path, timeout_s: float,
                 stable_after_s: float) -> None:
        self.manifest, self.host, self.timeout_s = manifest, host, timeout_s
        self.mode = "warm" if standby else "cold"
        self.router = open_router(manifest.router_config(host), "bench-restart-router", "another run (the port is drawn)")
        self.bus = Bus(BusConfig(mode="client", connect=manifest.hosts[host].zenoh.listen, listen=[]),
                       producer="bench-restart")
        self.arrivals = Arrivals()
        self.bus.liveliness_subscriber(f"{SERVICES}/{host}/**", self.arrivals.on_token)
        self.supervisor = Supervisor(manifest, host, log_dir=log_dir, standby=standby, stable_after_s=stable_after_s)

    def close(self) -> None:
        self.supervisor.stop()
        self.bus.close()
        self.router.close()

    def _wait(self, condition: Callable[[], bool], what: str, timeout_s: float | None = None) -> None:
        deadline = time.monotonic() + (timeout_s or self.timeout_s)
        while not condition():
            for line in self.supervisor.poll():
                if "not restarting" in line or "no more standbys" in line:
                    raise RuntimeError(f"{line} (logs in {self.supervisor.log_dir})")
            if time.monotonic() > deadline:
                raise RuntimeError(f"{what}: not within {timeout_s or self.timeout_s:g}s "
                                   f"(logs in {self.supervisor.log_dir})")
            time.sleep(POLL_S)

    def _ready(self, child: Child | None = None) -> bool:
        """Every service live; ``child`` stable too (its restart is then immediate), with its standby
        ready in a warm run."""
        if not all(c.live for c in self.supervisor.children):
            return False
        if child is None:
            return True
        stable = child.uptime(time.monotonic()) >= self.supervisor.stable_after_s
        return stable and (self.mode == "cold" or child.standby_state == "ready")

    def _published(self) -> dict[str, set[str]]:
        """The keys each service has published on so far, from its stats."""
        published: dict[str, set[str]] = {}
        for key, stats in self.bus.query(service_query(self.host, "*", "stats"), timeout=2.0):
            if isinstance(stats, ServiceStats):
                published[key.split("/")[3]] = {k for k, n in stats.published.items() if n > 0}
        return published

    def start(self) -> None:
        self.supervisor.start()
        self._wait(self._ready, "the stack to start", timeout_s=max(self.timeout_s, 300.0))

    def kill(self, child: Child) -> Restart:
        self._wait(lambda: self._ready(child), f"{child.entry.name} to run stably")
        published = self._published()
        others = set().union(*(keys for name, keys in published.items() if name != child.entry.name))
        keys = sorted(published.get(child.entry.name, set()) - others)
        subscribers = [self.bus.raw_subscriber(key, self.arrivals.on_sample_of(key)) for key in keys]
        standby_rss = standby_uss = None
        if child.standby is not None:
            memory = psutil.Process(child.standby.process.pid).memory_full_info()
            standby_rss, standby_uss = memory.rss / 2**20, memory.uss / 2**20
        old_pid, warm_before = child.pid, child.warm_restarts
        killed = time.monotonic()
        os.kill(old_pid, signal.SIGKILL)
        try:
            self._wait(lambda: self.arrivals.token_after(child.entry.name, old_pid, killed) is not None
                       and (not keys or self.arrivals.first_sample_after(
                           keys, self.arrivals.token_after(child.entry.name, old_pid, killed)) is not None),
                       f"{child.entry.name} to be live again after its kill")
        finally:
            for subscriber in subscribers:
                subscriber.undeclare()
        token = self.arrivals.token_after(child.entry.name, old_pid, killed)
        live = self.arrivals.first_sample_after(keys, token) if keys else token
        return Restart(service=child.entry.name, kind=child.entry.kind,
                       mode="warm" if child.warm_restarts > warm_before else "cold",
                       live_s=live - killed, token_s=token - killed,
                       live_on=key_summary([k.removeprefix(f"chorus/{self.manifest.robot}/") for k in keys]),
                       standby_rss_mib=standby_rss, standby_uss_mib=standby_uss)


def run_restart_bench(manifest_path: Path, repeats: int, only: list[str] | None, timeout_s: float, work_dir: Path,
                      stable_after_s: float = 10.0, report: Callable[[str], None] = lambda line: None) -> list[Restart]:
    """Both runs, cold then warm, each service killed ``repeats`` times (services in turn), each once it
    has run ``stable_after_s`` (the supervisor's own measure of a stable service)."""
    load_manifest(manifest_path)  # every error of the manifest itself named against its own file
    data = yaml.safe_load(manifest_path.read_text())
    names = [s["name"] for s in data.get("services", []) if s.get("enabled", True)]
    unknown = sorted(set(only or ()) - set(names))
    if unknown:
        raise KeyError(f"--only names {unknown}, which {manifest_path} does not run; it runs {', '.join(names)}")
    restarts: list[Restart] = []
    for mode in MODES:
        def start(port: int, mode: str = mode) -> RestartBench:
            path = work_dir / f"{mode}.yaml"
            path.write_text(yaml.safe_dump(bench_manifest(data, port, mode == "warm", manifest_path), sort_keys=False))
            manifest = load_manifest(path)
            return RestartBench(manifest, next(iter(manifest.hosts)), mode == "warm", work_dir / "logs" / mode,
                                timeout_s, stable_after_s)

        bench = on_a_free_port(start)
        try:
            report(f"{mode}: starting {', '.join(c.entry.name for c in bench.supervisor.children)}")
            bench.start()
            for round_ in range(repeats):
                for child in bench.supervisor.children:
                    if only and child.entry.name not in only:
                        continue
                    restart = bench.kill(child)
                    restarts.append(restart)
                    report(f"{mode} #{round_ + 1}: {restart.service} live again after {restart.live_s:.2f}s "
                           f"(token {restart.token_s:.2f}s, restarted {restart.mode})")
        finally:
            bench.close()
    return restarts
