"""Shared fixtures: free ports, a Zenoh router per test, and manifests that point at it."""

from __future__ import annotations

import os

# Offscreen rendering on the CPU; MuJoCo picks its GL backend when first imported, by any test module.
os.environ.setdefault("MUJOCO_GL", "egl")
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import pytest
import yaml

from services.bus import Bus, BusConfig

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def taken_port() -> Iterator[int]:
    """A loopback port that another program listens on: a plain socket, nothing of Zenoh."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


@pytest.fixture
def router(endpoint: str) -> Iterator[str]:
    """A Zenoh router in this process; yields its endpoint."""
    bus = Bus(BusConfig(mode="router", listen=[endpoint]), producer="test-router")
    try:
        yield endpoint
    finally:
        bus.close()


def client(endpoint: str, name: str = "test") -> Bus:
    return Bus(BusConfig(mode="client", connect=[endpoint], listen=[]), producer=name)


def peer(endpoint: str, name: str = "test") -> Bus:
    return Bus(BusConfig(mode="peer", connect=[endpoint]), producer=name)


def write_manifest(path: Path, endpoint: str, services: list[dict], robot: str = "sim0") -> Path:
    path.write_text(yaml.safe_dump({
        "robot": robot,
        "hosts": {"local": {"zenoh": {"listen": [endpoint]}}},
        "services": [{"host": "local", **s} for s in services],
    }))
    return path


def chorus(*args: str, timeout: float = 60.0, env: dict[str, str] | None = None, **kwargs) -> subprocess.CompletedProcess:
    """Run the CLI as a user would, in a fresh interpreter (on a wide terminal, so that messages are
    not wrapped), with ``env`` added to the environment."""
    env = {**os.environ, "COLUMNS": "250", **(env or {})}
    return subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, env=env, **kwargs)


def start_service(manifest: Path, name: str, stdin=None) -> subprocess.Popen:
    """One service of a manifest as its own process, the way the supervisor starts it."""
    return subprocess.Popen([sys.executable, "-m", "services.runner", str(manifest), name], cwd=ROOT, stdin=stdin,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@contextmanager
def services_running(manifest: Path, names: tuple[str, ...]) -> Iterator[dict[str, subprocess.Popen]]:
    """The manifest's services ``names`` as processes, started in that order; on leaving, all stopped
    together, and none may have printed a traceback."""
    processes = {name: start_service(manifest, name) for name in names}
    try:
        yield processes
    finally:
        for process in processes.values():
            process.terminate()
        for name, process in processes.items():
            out, _ = process.communicate(timeout=30)
            assert "Traceback" not in out, f"{name}:\n{out}"


def stop_service(process: subprocess.Popen) -> str:
    """SIGTERM, wait (as long as services_running does: a loaded machine can take that long), and the
    service's output."""
    process.terminate()
    out, _ = process.communicate(timeout=30)
    return out


def wait_for(predicate: Callable[[], object], timeout: float, interval: float = 0.1, what: str = "condition") -> object:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")
