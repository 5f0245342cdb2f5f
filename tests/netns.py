"""Two hosts on one machine: network namespaces "workstation" and "robot" joined by a veth pair, each end
with an address of its own. Processes run inside a namespace (``ip netns exec``); the link can be cut and
restored (the workstation's end goes down and up, as a pulled cable, so the robot's end keeps its
address and its own services stay connected). Everything lives inside the two namespaces: nothing is
added to the machine's own network, and ``close`` removes it all, with every process left inside.

Needs root and iproute2; ``netns_unavailable`` says why not when they are missing."""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from typing import Any

from tests.conftest import ROOT

SKIP_REASON = "needs root and iproute2 (ip netns): run as root / apt install iproute2"
SUBNET = "10.231.0"  # private to the two namespaces: runs side by side never see each other's
_serial = itertools.count()


def netns_unavailable() -> str | None:
    """Why namespaces cannot be built here, or None when they can."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return SKIP_REASON
    return None


@dataclass(frozen=True)
class NetHost:
    name: str  # as in the manifest
    namespace: str
    device: str  # its end of the veth pair
    address: str


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {result.stderr.strip()}")


PREFIX = "chorus-"


def remove_leftovers() -> None:
    """Delete the namespaces of earlier runs whose process is gone (a test run killed before its
    teardown); those of live runs stay."""
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    for namespace in (line.split()[0] for line in listed.splitlines() if line.startswith(PREFIX)):
        pid = namespace.split("-")[-2]
        if pid.isdigit() and not os.path.exists(f"/proc/{pid}"):
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True)


class TwoHosts:
    """The two namespaces and their link; use as a context manager (or call ``close``)."""

    def __init__(self) -> None:
        remove_leftovers()
        tag = f"{os.getpid()}-{next(_serial)}"  # unique per run and per instance: PREFIX<host>-<pid>-<n>
        self.workstation = NetHost("workstation", f"{PREFIX}ws-{tag}", "veth-ws", f"{SUBNET}.1")
        self.robot = NetHost("robot", f"{PREFIX}robot-{tag}", "veth-robot", f"{SUBNET}.2")
        self.processes: list[subprocess.Popen] = []
        self._made: list[str] = []
        try:
            for host in (self.workstation, self.robot):
                _ip("netns", "add", host.namespace)
                self._made.append(host.namespace)
                _ip("-n", host.namespace, "link", "set", "lo", "up")
            # Both ends are made inside the namespaces: the machine's own namespace never holds them.
            _ip("-n", self.workstation.namespace, "link", "add", self.workstation.device, "type", "veth",
                "peer", "name", self.robot.device, "netns", self.robot.namespace)
            for host in (self.workstation, self.robot):
                _ip("-n", host.namespace, "addr", "add", f"{host.address}/24", "dev", host.device)
                _ip("-n", host.namespace, "link", "set", host.device, "up")
        except BaseException:
            self.close()
            raise

    def host(self, name: str) -> NetHost:
        return {"workstation": self.workstation, "robot": self.robot}[name]

    def popen(self, host: str, argv: list[str], **kwargs: Any) -> subprocess.Popen:
        """Start ``argv`` inside ``host``'s namespace, from the repository root; ``close`` stops it."""
        process = subprocess.Popen(["ip", "netns", "exec", self.host(host).namespace, *argv], cwd=ROOT, **kwargs)
        self.processes.append(process)
        return process

    def run(self, host: str, argv: list[str], timeout: float = 60.0) -> subprocess.CompletedProcess:
        """Run ``argv`` inside ``host``'s namespace to its end; its output as text."""
        env = {**os.environ, "COLUMNS": "250"}
        return subprocess.run(["ip", "netns", "exec", self.host(host).namespace, *argv], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=timeout)

    def partition(self) -> None:
        """Cut the link: the workstation's end goes down."""
        _ip("-n", self.workstation.namespace, "link", "set", self.workstation.device, "down")

    def heal(self) -> None:
        _ip("-n", self.workstation.namespace, "link", "set", self.workstation.device, "up")

    def close(self, grace_s: float = 10.0) -> None:
        """SIGTERM what was started (a supervisor stops its services in order), SIGKILL whatever is left
        in the namespaces after ``grace_s``, then delete them: the veth pair goes with them."""
        for process in self.processes:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for process in self.processes:
            try:
                process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5)
        for namespace in self._made:
            # Only what this test started can be inside: the namespace is its own.
            listed = subprocess.run(["ip", "netns", "pids", namespace], capture_output=True, text=True).stdout
            for pid in map(int, listed.split()):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for namespace in self._made:
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True)
        self._made = []

    def __enter__(self) -> TwoHosts:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
