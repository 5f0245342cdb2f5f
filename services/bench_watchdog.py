"""``chorus bench watchdog``: how often the controller's 200 ms command watchdog trips on a loaded machine
while its teleop source is sending at 20 Hz, with every service at normal priority and with the
priorities of their kinds (services.priority), in the same run.

A stack of one host (deploy/watchdog_bench.yaml by default: the default simulated stack with the
scripted operator driving) runs under a Supervisor on a router of its own, on a free port. Once the
controller follows the operator, ``load`` busy processes start beside it, at the benchmark's own
niceness, and the controller's stats are read before and after ``duration_s``: every trip counted in
between is a false one, since the operator never stops sending."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import yaml

from schemas.config_files import ConfigError
from schemas.service_info import ServiceStats
from schemas.topics import Topics, service_query
from services.bench_stack import POLL_S, one_host_on_port
from services.bus import Bus, BusConfig, on_a_free_port, open_router
from services.manifest import Manifest, load_manifest
from services.supervisor import Supervisor

MODES = ("normal", "by kind")  # every service at normal priority; each at its manifest's or kind's
BUSY_LOOP = "while True: pass"
TELEOP_KINDS = ("teleop", "scripted_teleop")


@dataclass
class WatchdogRun:
    """One mode's measurement, between the controller's stats before and after the loaded period."""

    mode: str
    niceness: dict[str, int]  # per service, read back from its process
    seconds: float
    watchdog_trips: int  # the command watchdog of the active source
    state_watchdog_trips: int  # the robot state's
    teleop_hz: float  # teleop commands the controller received, a second
    missed_ticks: int  # of the controller's 100 Hz loop
    period_error_p99_us: float  # the controller's wake-up lateness at the end (its last window)
    load_average: float  # 1-minute, at the end

    @property
    def trips_per_10_min(self) -> float:
        return self.watchdog_trips * 600.0 / self.seconds


def bench_manifest(data: dict[str, Any], port: int, prioritized: bool, source: Path) -> dict[str, Any]:
    """``data`` (a one-host manifest) listening on ``port``, without standbys (their imports would load
    the machine at the start of a run), with every service at normal priority unless ``prioritized``.
    ``source``: where ``data`` was read, for the error that names it."""
    return one_host_on_port(data, port, source, "watchdog", False,
                            {"standby": False, **({} if prioritized else {"priority": "normal"})})


def _only_of_kind(manifest: Manifest, kinds: tuple[str, ...], path: Path) -> str:
    names = [s.name for s in manifest.services if s.enabled and s.kind in kinds]
    if len(names) != 1:
        raise ConfigError(path, [("services", f"the watchdog benchmark needs exactly one service of kind "
                                              f"{' or '.join(kinds)}; found {len(names)}")])
    return names[0]


class BusyLoad:
    """``count`` processes that each keep a core busy, until stopped."""

    def __init__(self, count: int) -> None:
        self.processes = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], stdin=subprocess.DEVNULL)
                          for _ in range(count)]

    def stop(self) -> None:
        for process in self.processes:
            process.kill()
            process.wait(timeout=5.0)


class WatchdogBench:
    """One stack under a supervisor, on its own router and port."""

    def __init__(self, manifest: Manifest, mode: str, log_dir: Path, timeout_s: float) -> None:
        self.manifest, self.mode, self.timeout_s = manifest, mode, timeout_s
        self.host = next(iter(manifest.hosts))
        self.wbc = next(s.name for s in manifest.services if s.enabled and s.kind == "wbc")
        self.teleop_topic = Topics(manifest.robot).teleop_command
        self.router = open_router(manifest.router_config(self.host), "bench-watchdog-router",
                                  "another run (the port is drawn)")
        self.bus = Bus(BusConfig(mode="client", connect=manifest.hosts[self.host].zenoh.listen, listen=[]),
                       producer="bench-watchdog")
        self.supervisor = Supervisor(manifest, self.host, log_dir=log_dir, standby=False)

    def close(self) -> None:
        self.supervisor.stop()
        self.bus.close()
        self.router.close()

    def _tend(self) -> None:
        for line in self.supervisor.poll():
            # A restart mid-run would count its outage as trips: the run is void.
            raise RuntimeError(f"{line} (logs in {self.supervisor.log_dir})")

    def wbc_stats(self) -> ServiceStats | None:
        for _, stats in self.bus.query(service_query(self.host, self.wbc, "stats"), timeout=5.0):
            if isinstance(stats, ServiceStats):
                return stats
        return None

    def _following(self) -> ServiceStats | None:
        """The controller's stats once it follows a fresh teleop command, else None."""
        if not all(c.live for c in self.supervisor.children):
            return None
        stats = self.wbc_stats()
        following = stats is not None and stats.custom.get("started") and stats.custom.get("stale") is False
        return stats if following else None

    def start(self) -> ServiceStats:
        """Start the stack; the controller's stats once it follows the operator."""
        self.supervisor.start()
        deadline = time.monotonic() + self.timeout_s
        while (stats := self._following()) is None:
            self._tend()
            if time.monotonic() > deadline:
                raise RuntimeError(f"the controller did not follow a teleop command within {self.timeout_s:g}s "
                                   f"(logs in {self.supervisor.log_dir})")
            time.sleep(POLL_S)
        return stats

    def niceness(self) -> dict[str, int]:
        return {c.entry.name: os.getpriority(os.PRIO_PROCESS, c.pid) for c in self.supervisor.children}

    def measure(self, before: ServiceStats, duration_s: float, load: int) -> WatchdogRun:
        busy = BusyLoad(load)
        started = time.monotonic()
        try:
            while time.monotonic() - started < duration_s:
                self._tend()
                time.sleep(POLL_S)
            after = self.wbc_stats()
        finally:
            busy.stop()
        seconds = time.monotonic() - started
        if after is None:
            raise RuntimeError(f"{self.wbc} did not answer for its stats at the end of the run")

        def grown(name: str) -> int:
            return int(after.custom.get(name, 0)) - int(before.custom.get(name, 0))

        teleop = after.received.get(self.teleop_topic, 0) - before.received.get(self.teleop_topic, 0)
        return WatchdogRun(
            mode=self.mode, niceness=self.niceness(), seconds=seconds, watchdog_trips=grown("watchdog_trips"),
            state_watchdog_trips=grown("state_watchdog_trips"), teleop_hz=teleop / seconds,
            missed_ticks=after.loop.missed_ticks - before.loop.missed_ticks,
            period_error_p99_us=after.loop.period_error_p99_us, load_average=os.getloadavg()[0])


def run_watchdog_bench(manifest_path: Path, duration_s: float, load: int, timeout_s: float, work_dir: Path,
                       report: Callable[[str], None] = lambda line: None) -> list[WatchdogRun]:
    """Both modes in turn, each a fresh stack loaded for ``duration_s`` once its controller follows."""
    given = load_manifest(manifest_path)  # every error of the manifest itself named against its own file
    for kinds in (("wbc",), TELEOP_KINDS):
        _only_of_kind(given, kinds, manifest_path)
    data = yaml.safe_load(manifest_path.read_text())
    runs = []
    for mode in MODES:
        def start(port: int, mode: str = mode) -> WatchdogBench:
            path = work_dir / f"{mode.replace(' ', '_')}.yaml"
            path.write_text(yaml.safe_dump(bench_manifest(data, port, mode == "by kind", manifest_path), sort_keys=False))
            return WatchdogBench(load_manifest(path), mode, work_dir / "logs" / mode.replace(" ", "_"), timeout_s)

        bench = on_a_free_port(start)
        try:
            report(f"{mode}: starting {', '.join(c.entry.name for c in bench.supervisor.children)}")
            before = bench.start()
            report(f"{mode}: following the operator; {load} busy processes for {duration_s:g}s")
            run = bench.measure(before, duration_s, load)
            report(f"{mode}: {run.watchdog_trips} trips in {run.seconds:.0f}s")
            runs.append(run)
        finally:
            bench.close()
    return runs
