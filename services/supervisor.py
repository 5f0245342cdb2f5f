"""Starts a host's services as child processes and keeps them running.

A child that exits on its own is restarted according to its manifest ``restart`` policy: at once when it
had run for a while (or on its first failure), then with exponential backoff while it keeps failing.
``stop`` asks every child to stop (SIGTERM), then kills the process group of any that has not exited
within the grace period, so nothing is left behind.

A new service process spends seconds (tens of seconds on loaded cores) importing MuJoCo, pinocchio or
torch before it is live. A service with a warm standby (manifest ``standby``) has a second process
behind it, started once the first is live: it has imported everything and waits, holding no bus
session, so it takes nothing of the service's identity (its keys, queryables, token). When the active
process dies the standby is told to take over, opens its session and runs, and a new standby is
started behind it once it is live. The runner (``services.runner``) speaks a two-word protocol to its
supervisor on a pipe: ``ready`` once imported, ``live`` once the service has announced itself; a
standby waits for ``take-over`` on its stdin.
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
from services.priority import niceness_for

State = Literal["running", "backoff", "exited", "failed", "stopped"]
READY, LIVE, TAKE_OVER = "ready", "live", "take-over"  # the runner's protocol
MAX_STANDBY_FAILURES = 3  # standbys that die before they are ready: then the service goes without
RUNNER = (sys.executable, "-m", "services.runner")


class StatusPipe:
    """The read end of a child's status pipe: the lines it wrote so far, never blocking."""

    def __init__(self, fd: int) -> None:
        os.set_blocking(fd, False)
        self.fd: int | None = fd
        self._partial = b""

    def read_lines(self) -> list[str]:
        lines: list[str] = []
        while self.fd is not None:
            try:
                chunk = os.read(self.fd, 4096)
            except BlockingIOError:
                break
            if not chunk:  # the child is gone (or closed its end)
                self.close()
                break
            *complete, self._partial = (self._partial + chunk).split(b"\n")
            lines += [line.decode(errors="replace").strip() for line in complete]
        return lines

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


@dataclass
class Standby:
    """A service's warm standby: imported (once ``ready``), waiting on its stdin to take over."""

    process: subprocess.Popen
    status: StatusPipe
    started_at: float
    ready: bool = False


@dataclass
class Child:
    entry: ServiceEntry
    log_path: Path
    standby_enabled: bool = False
    process: subprocess.Popen | None = None
    status: StatusPipe | None = None
    state: State = "stopped"
    live: bool = False  # the running process has announced itself
    restarts: int = 0
    warm_restarts: int = 0  # restarts its standby took over
    consecutive_failures: int = 0
    started_at: float = 0.0
    next_start_at: float = 0.0
    last_exit_code: int | None = None
    stop_requested: bool = False  # stopped on its own (``stop(names=...)``): never restarted
    standby: Standby | None = None
    standby_failures: int = 0
    events: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None and self.state == "running" else None

    @property
    def standby_state(self) -> Literal["off", "none", "starting", "ready"]:
        if not self.standby_enabled:
            return "off"
        if self.standby is None:
            return "none"
        return "ready" if self.standby.ready else "starting"

    def uptime(self, now: float) -> float:
        return now - self.started_at if self.state == "running" else 0.0


class Supervisor:
    """``standby`` None: each service as its manifest says (its ``standby``, else the manifest's);
    True or False: for every service. ``runner``: the command that starts one service process."""

    def __init__(self, manifest: Manifest, host: str, only: list[str] | None = None, log_dir: Path | None = None,
                 backoff_initial_s: float = 0.5, backoff_max_s: float = 10.0, stable_after_s: float = 10.0,
                 standby: bool | None = None, runner: tuple[str, ...] = RUNNER) -> None:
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
        self.children = [Child(e, self.log_dir / f"{e.name}.log",
                               standby_enabled=manifest.wants_standby(e) if standby is None else
                               standby and e.restart != "never")
                         for e in entries]
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.stable_after_s = stable_after_s
        self.runner = runner
        self.stopping = False

    # -- processes ----------------------------------------------------------------------------------------

    def _launch(self, child: Child, standby: bool) -> tuple[subprocess.Popen, StatusPipe]:
        read_fd, write_fd = os.pipe()
        # A standby runs at its service's priority: it may take over at any moment, and without root a
        # process can lower its priority but never raise it back.
        niceness = niceness_for(child.entry.scheduling, os.getpriority(os.PRIO_PROCESS, 0))
        command = [*self.runner, str(self.manifest.path), child.entry.name, "--host", self.host,
                   "--parent-pid", str(os.getpid()), "--status-fd", str(write_fd), "--niceness", str(niceness),
                   *(["--standby"] if standby else [])]
        log = open(child.log_path, "ab")
        try:
            # A session of its own: a Ctrl-C in the terminal reaches the supervisor only, which then
            # stops the children in order instead of racing them. The child dies with the thread that
            # spawns it (--parent-pid: Linux's parent-death signal), so spawn from a long-lived one.
            process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.PIPE if standby else subprocess.DEVNULL,
                                       pass_fds=(write_fd,), start_new_session=True)
        except BaseException:
            os.close(read_fd)
            raise
        finally:
            log.close()
            os.close(write_fd)
        return process, StatusPipe(read_fd)

    def _spawn(self, child: Child, now: float) -> None:
        if child.status is not None:
            child.status.close()
        child.process, child.status = self._launch(child, standby=False)
        child.state, child.started_at, child.live = "running", now, False
        child.events.append(f"started pid {child.process.pid}")

    def _take_over(self, child: Child, now: float) -> bool:
        """Hand the service to its standby; False when there is none able to take it."""
        standby, child.standby = child.standby, None
        if standby is None or standby.process.poll() is not None:
            if standby is not None:
                standby.status.close()
            return False
        try:
            standby.process.stdin.write(f"{TAKE_OVER}\n".encode())
            standby.process.stdin.close()
        except (BrokenPipeError, OSError):  # it died a moment ago
            standby.status.close()
            return False
        if child.status is not None:
            child.status.close()
        child.process, child.status = standby.process, standby.status
        child.state, child.started_at, child.live = "running", now, False
        child.warm_restarts += 1
        return True

    def _restart(self, child: Child, now: float) -> str:
        child.restarts += 1
        ready = child.standby is not None and child.standby.ready
        if self._take_over(child, now):
            how = "by its warm standby" if ready else "by its standby (still importing)"
        else:
            self._spawn(child, now)
            how = "cold"
        return f"{child.entry.name} restarted (restart {child.restarts}) {how}, pid {child.process.pid}"

    def _tend_standby(self, child: Child, now: float) -> list[str]:
        """Start a standby behind a live service, note when it is ready, replace one that died."""
        if not child.standby_enabled or self.stopping or child.stop_requested:
            return []
        standby = child.standby
        if standby is None:
            if child.state == "running" and child.live and child.standby_failures < MAX_STANDBY_FAILURES:
                process, status = self._launch(child, standby=True)
                child.standby = Standby(process, status, now)
                child.events.append(f"standby started pid {process.pid}")
            return []
        if READY in standby.status.read_lines() and not standby.ready:
            standby.ready = True
            child.standby_failures = 0
            child.events.append(f"standby ready after {now - standby.started_at:.1f}s, pid {standby.process.pid}")
        code = standby.process.poll()
        if code is None:
            return []
        standby.status.close()
        child.standby = None
        child.standby_failures += 1
        give_up = child.standby_failures >= MAX_STANDBY_FAILURES
        return [f"{child.entry.name} standby exited with code {code}"
                + ("; no more standbys for it (see its log)" if give_up else "; starting another")]

    @staticmethod
    def _dismiss_standby(child: Child) -> None:
        """End the standby of a service that will not be restarted: it has nothing to take over."""
        standby, child.standby = child.standby, None
        if standby is None:
            return
        standby.process.stdin.close()  # an end of its stdin ends a standby, imported or not
        _signal_group(standby.process, signal.SIGTERM)
        try:
            standby.process.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            _signal_group(standby.process, signal.SIGKILL)
            standby.process.wait(timeout=2.0)
        standby.status.close()
        child.events.append(f"standby pid {standby.process.pid} dismissed")

    def start(self) -> None:
        now = time.monotonic()
        for child in self.children:
            self._spawn(child, now)

    def poll(self) -> list[str]:
        """Reap exited children, schedule or perform restarts, tend the standbys. Returns what happened,
        as log lines."""
        now = time.monotonic()
        happened: list[tuple[Child, str]] = []
        for child in self.children:
            if child.status is not None and LIVE in child.status.read_lines():
                child.live = True
            happened += [(child, line) for line in self._tend_standby(child, now)]
            if child.state == "running" and child.process is not None:
                code = child.process.poll()
                if code is None:
                    continue
                child.last_exit_code = code
                child.live = False
                if self.stopping or child.stop_requested:
                    child.state = "stopped"
                    continue
                ran_for = now - child.started_at
                child.consecutive_failures = 1 if ran_for >= self.stable_after_s else child.consecutive_failures + 1
                policy = child.entry.restart
                if policy == "always" or (policy == "on-failure" and code != 0):
                    delay = self.backoff_s(child.consecutive_failures)
                    child.state = "backoff"
                    child.next_start_at = now + delay
                    happened.append((child, f"{child.entry.name} exited with code {code} after {ran_for:.1f}s; "
                                            + ("restarting now" if delay == 0 else f"restarting in {delay:.1f}s")))
                else:
                    child.state = "exited" if code == 0 else "failed"
                    self._dismiss_standby(child)
                    happened.append((child, f"{child.entry.name} exited with code {code}; policy {policy}: not restarting"))
            if child.state == "backoff" and child.stop_requested:
                child.state = "stopped"
            elif child.state == "backoff" and now >= child.next_start_at and not self.stopping:
                happened.append((child, self._restart(child, now)))
        for child, line in happened:
            child.events.append(line)
        return [line for _, line in happened]

    def backoff_s(self, consecutive_failures: int) -> float:
        """How long to wait before a restart: none for a first failure (a service that ran stably, or
        failed once), then doubling from the initial backoff up to the maximum."""
        if consecutive_failures <= 1:
            return 0.0
        return min(self.backoff_max_s, self.backoff_initial_s * 2 ** (consecutive_failures - 2))

    def stop(self, grace_s: float = 3.0, names: list[str] | None = None) -> None:
        """Stop every child, or only those ``names`` (the others keep running and restarting); their
        standbys with them."""
        chosen = self.children if names is None else [c for c in self.children if c.entry.name in names]
        if names is None:
            self.stopping = True
        for child in chosen:
            child.stop_requested = True
        standbys = [c.standby.process for c in chosen if c.standby is not None]
        running = [c.process for c in chosen if c.process is not None and c.process.poll() is None]
        running += [p for p in standbys if p.poll() is None]
        for process in running:
            _signal_group(process, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for process in running:
            try:
                process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(process, signal.SIGKILL)
                process.wait(timeout=2.0)
                next(c for c in chosen if process in (c.process, c.standby and c.standby.process)).events.append(
                    f"pid {process.pid} killed after the grace period")
        for child in chosen:
            # The group may hold grandchildren that outlived their parent.
            for process in (child.process, child.standby.process if child.standby else None):
                if process is not None:
                    _signal_group(process, signal.SIGKILL)
            for pipe in (child.status, child.standby.status if child.standby else None):
                if pipe is not None:
                    pipe.close()
            if child.standby is not None and child.standby.process.stdin is not None:
                child.standby.process.stdin.close()
            child.standby = None
            child.state = "stopped"


def _signal_group(process: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(process.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
