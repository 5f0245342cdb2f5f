"""``chorus bench oversize``: what a huge message does to a running service, against the same service
undisturbed in the same run.

The simulator (no task, no cameras, state at 100 Hz) runs under a Supervisor on a router of its own, on a
free port. Its state stream's arrival gaps and its resident memory are measured while nothing disturbs
it, then while messages of ``size_mb`` (a msgpack list of nils, as an attacker or a broken client would
send) are put on its joint-target input with BLOCK congestion control, so that every one arrives. A
target is at most 1 MiB (``max_payload_bytes``): each is refused unread, as ``too_large``."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import msgpack
import numpy as np
import psutil
import yaml
import zenoh

from schemas.service_info import ServiceStats
from schemas.topics import Topics, service_query
from services.bench_stack import POLL_S
from services.bus import Bus, BusConfig, on_a_free_port, open_router
from services.manifest import load_manifest
from services.supervisor import Supervisor

ROBOT = "sim0"
MEMORY_SAMPLE_S = 0.01


@dataclass
class Phase:
    name: str
    seconds: float
    states: int
    gap_p50_ms: float
    gap_p99_ms: float
    gap_max_ms: float
    rss_mib_start: float
    rss_mib_peak: float


def _stack(port: int) -> dict[str, Any]:
    """The simulator alone, in real time, its router on loopback ``port``."""
    return {"robot": ROBOT, "timing": {"mode": "realtime", "control_hz": 100}, "standby": False,
            "hosts": {"local": {"zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]}}},
            "services": [{"name": "sim", "kind": "sim", "host": "local", "params": {"task": "none", "cameras": []}}]}


class _Watch:
    """State arrivals (in Zenoh's thread) and the simulator's resident memory (a thread of its own)."""

    def __init__(self, pid: int) -> None:
        self.process = psutil.Process(pid)
        self.arrivals: list[float] = []
        self.memory: list[tuple[float, float]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample_memory, daemon=True)
        self._thread.start()

    def on_state(self, _: zenoh.Sample) -> None:
        with self._lock:
            self.arrivals.append(time.monotonic())

    def _sample_memory(self) -> None:
        while not self._stop.wait(MEMORY_SAMPLE_S):
            try:
                rss = self.process.memory_info().rss / 2**20
            except psutil.NoSuchProcess:
                return
            with self._lock:
                self.memory.append((time.monotonic(), rss))

    def phase(self, name: str, start: float, end: float) -> Phase:
        with self._lock:
            times = np.array([t for t in self.arrivals if start <= t < end])
            rss = [m for t, m in self.memory if start <= t < end]
        gaps = np.diff(times) * 1e3 if len(times) > 1 else np.zeros(1)
        return Phase(name, end - start, len(times), float(np.percentile(gaps, 50)), float(np.percentile(gaps, 99)),
                     float(gaps.max()), rss[0] if rss else float("nan"), max(rss) if rss else float("nan"))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


def run_oversize_bench(size_mb: float, count: int, quiet_s: float, work_dir: Path,
                       report: Callable[[str], None] = lambda line: None) -> tuple[list[Phase], dict[str, int]]:
    """The phases (undisturbed, while the messages arrive, after) and the simulator's rejections of its
    joint-target input by reason."""
    topics = Topics(ROBOT)

    def start(port: int) -> tuple[Bus, Supervisor]:
        path = work_dir / "oversize.yaml"
        path.write_text(yaml.safe_dump(_stack(port), sort_keys=False))
        manifest = load_manifest(path)
        router = open_router(manifest.router_config("local"), "bench-oversize-router", "another run (the port is drawn)")
        return router, Supervisor(manifest, "local", log_dir=work_dir / "logs", standby=False)

    router, supervisor = on_a_free_port(start)
    bus = Bus(BusConfig(mode="client", connect=supervisor.manifest.hosts["local"].zenoh.listen, listen=[]),
              producer="bench-oversize")
    watch = None
    try:
        supervisor.start()
        [sim] = supervisor.children
        deadline = time.monotonic() + 120.0
        while not sim.live:
            supervisor.poll()
            if sim.state != "running" or time.monotonic() > deadline:
                raise RuntimeError(f"the simulator did not come up (logs in {supervisor.log_dir})")
            time.sleep(POLL_S)
        watch = _Watch(sim.pid)
        bus.raw_subscriber(topics.state, watch.on_state)
        time.sleep(1.0)  # its stream settles
        oversized = msgpack.packb([None] * int(size_mb * 2**20))
        report(f"undisturbed for {quiet_s:g}s, then {count} messages of {len(oversized) / 2**20:.0f} MiB on "
               f"{topics.cmd_upper}")
        quiet_start = time.monotonic()
        time.sleep(quiet_s)
        flood_start = time.monotonic()
        for _ in range(count):
            bus.session.put(topics.cmd_upper, oversized, congestion_control=zenoh.CongestionControl.BLOCK)
            time.sleep(0.5)
        flood_end = time.monotonic()
        time.sleep(quiet_s)
        after_end = time.monotonic()
        phases = [watch.phase("undisturbed", quiet_start, flood_start),
                  watch.phase(f"{count} × {size_mb:g} MB arriving", flood_start, flood_end),
                  watch.phase("after", flood_end, after_end)]
        rejected: dict[str, int] = {}
        for _, stats in bus.query(service_query("local", "sim", "stats"), timeout=5.0):
            if isinstance(stats, ServiceStats):
                rejected = dict(stats.rejected.get(topics.cmd_upper, {}))
        return phases, rejected
    finally:
        if watch is not None:
            watch.close()
        supervisor.stop()
        bus.close()
        router.close()
