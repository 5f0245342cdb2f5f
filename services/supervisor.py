"""Starts a host's services as child processes and keeps them running.

A child that exits on its own is restarted with exponential backoff (reset once it has run for a while),
according to its manifest ``restart`` policy. ``stop`` asks every child to stop (SIGTERM), then kills
the process group of any that has not exited within the grace period, so nothing is left behind.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from services.manifest import Manifest, ServiceEntry

State = Literal["running", "backoff", "exited", "failed", "stopped"]


@dataclass
class Child:
    entry: ServiceEntry
    log_path: Path
    process: subprocess.Popen | None = None
    state: State = "stopped"
    restarts: int = 0
    consecutive_failures: int = 0
    started_at: float = 0.0
    next_start_at: float = 0.0
    last_exit_code: int | None = None
    stop_requested: bool = False  # stopped on its own (``stop(names=...)``): never restarted
    events: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None and self.state == "running" else None

    def uptime(self, now: float) -> float:
        return now - self.started_at if self.state == "running" else 0.0


class Supervisor:
    def __init__(self, manifest: Manifest, host: str, only: list[str] | None = None, log_dir: Path | None = None,
                 backoff_initial_s: float = 0.5, backoff_max_s: float = 10.0, stable_after_s: float = 10.0) -> None:
        entries = manifest.services_on(host)
        if only:
            unknown = sorted(set(only) - {e.name for e in entries})
            if unknown:
                raise KeyError(f"--only names {unknown} not run on host {host!r}; "
                               f"its services are {', '.join(e.name for e in entries)}")
            entries = [e for e in entries if e.name in only]
        self.manifest = manifest
        self.host = host
        self.log_dir = log_dir or Path(".chorus") / "logs" / time.strftime("%Y%m%d-%H%M%S")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.children = [Child(e, self.log_dir / f"{e.name}.log") for e in entries]
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.stable_after_s = stable_after_s
        self.stopping = False

    def _spawn(self, child: Child, now: float) -> None:
        command = [sys.executable, "-m", "services.runner", str(self.manifest.path), child.entry.name,
                   "--host", self.host, "--parent-pid", str(os.getpid())]
        log = open(child.log_path, "ab")
        try:
            # A session of its own: a Ctrl-C in the terminal reaches the supervisor only, which then
            # stops the children in order instead of racing them. The child dies with the thread that
            # spawns it (--parent-pid: Linux's parent-death signal), so spawn from a long-lived one.
            child.process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                             start_new_session=True)
        finally:
            log.close()
        child.state = "running"
        child.started_at = now
        child.events.append(f"started pid {child.process.pid}")

    def start(self) -> None:
        now = time.monotonic()
        for child in self.children:
            self._spawn(child, now)

    def poll(self) -> list[str]:
        """Reap exited children, schedule or perform restarts. Returns what happened, as log lines."""
        now = time.monotonic()
        happened = []
        for child in self.children:
            if child.state == "running" and child.process is not None:
                code = child.process.poll()
                if code is None:
                    continue
                child.last_exit_code = code
                if self.stopping or child.stop_requested:
                    child.state = "stopped"
                    continue
                ran_for = now - child.started_at
                child.consecutive_failures = 1 if ran_for >= self.stable_after_s else child.consecutive_failures + 1
                policy = child.entry.restart
                if policy == "always" or (policy == "on-failure" and code != 0):
                    delay = min(self.backoff_max_s, self.backoff_initial_s * 2 ** (child.consecutive_failures - 1))
                    child.state = "backoff"
                    child.next_start_at = now + delay
                    happened.append(f"{child.entry.name} exited with code {code} after {ran_for:.1f}s; "
                                    f"restarting in {delay:.1f}s")
                else:
                    child.state = "exited" if code == 0 else "failed"
                    happened.append(f"{child.entry.name} exited with code {code}; policy {policy}: not restarting")
            elif child.state == "backoff" and child.stop_requested:
                child.state = "stopped"
            elif child.state == "backoff" and now >= child.next_start_at and not self.stopping:
                child.restarts += 1
                self._spawn(child, now)
                happened.append(f"{child.entry.name} restarted (restart {child.restarts}), pid {child.process.pid}")
        for line in happened:
            name = line.split(" ", 1)[0]
            next(c for c in self.children if c.entry.name == name).events.append(line)
        return happened

    def stop(self, grace_s: float = 3.0, names: list[str] | None = None) -> None:
        """Stop every child, or only those ``names`` (the others keep running and restarting)."""
        chosen = self.children if names is None else [c for c in self.children if c.entry.name in names]
        if names is None:
            self.stopping = True
        for child in chosen:
            child.stop_requested = True
        running = [c for c in chosen if c.process is not None and c.process.poll() is None]
        for child in running:
            _signal_group(child.process, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for child in running:
            try:
                child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(child.process, signal.SIGKILL)
                child.process.wait(timeout=2.0)
                child.events.append("killed after the grace period")
        for child in chosen:
            # The group may hold grandchildren that outlived their parent.
            if child.process is not None:
                _signal_group(child.process, signal.SIGKILL)
            child.state = "stopped"


def _signal_group(process: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(process.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
