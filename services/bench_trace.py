"""``chorus bench trace``: capture → joint targets applied, hop by hop, in a real-time stack started here.

The manifest (deploy/sim_policy.yaml by default: the simulator, the controller and the shipped Choice
Policy driving it, in real time) runs under a Supervisor on a router of its own, on a free port, without
standbys. Once the robot's state carries the trace of targets applied from a policy command, a warm-up
passes, and then the traces of ``duration_s`` are measured as ``chorus trace`` measures them
(``LatencyMeter``: each hop at its first effect, end to end, the age of the applied targets)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import yaml

from schemas.messages import RobotState
from schemas.topics import Topics
from schemas.tracing import POLICY_INPUT
from services.bench_stack import POLL_S, one_host_on_port
from services.bus import Bus, BusConfig, on_a_free_port, open_router
from services.inspect import LatencyMeter
from services.manifest import load_manifest
from services.supervisor import Supervisor


@dataclass
class TraceResult:
    rows: list[dict[str, Any]]  # LatencyMeter.report()
    states: int  # robot states received while measuring
    traces: int  # of them, those whose targets came through a policy
    load: dict[str, Any]  # load averages before and after, and the CPUs


def _from_a_policy(state: RobotState) -> bool:
    return any(hop.stage == POLICY_INPUT for hop in state.upper_applied)


def run_trace_bench(manifest_path: Path, warmup_s: float, duration_s: float, timeout_s: float, work_dir: Path,
                    report: Callable[[str], None] = lambda line: None) -> TraceResult:
    load_manifest(manifest_path)  # every error of the manifest itself named against its own file
    data = yaml.safe_load(manifest_path.read_text())
    load_before = os.getloadavg()

    def start(port: int) -> tuple[Bus, Supervisor]:
        path = work_dir / "trace.yaml"
        # Without standbys: their imports would load the machine while it is measured.
        traced = one_host_on_port(data, port, manifest_path, "trace", False, {"standby": False})
        path.write_text(yaml.safe_dump(traced, sort_keys=False))
        manifest = load_manifest(path)
        host = next(iter(manifest.hosts))
        router = open_router(manifest.router_config(host), "bench-trace-router", "another run (the port is drawn)")
        return router, Supervisor(manifest, host, log_dir=work_dir / "logs", standby=False)

    router, supervisor = on_a_free_port(start)
    manifest = supervisor.manifest
    bus = Bus(BusConfig(mode="client", connect=manifest.hosts[supervisor.host].zenoh.listen, listen=[]),
              producer="bench-trace")
    try:
        states = bus.subscriber(Topics(manifest.robot).state, RobotState, depth=100_000)
        report(f"starting {', '.join(c.entry.name for c in supervisor.children)}")
        supervisor.start()

        def poll(seconds: float, stop_at: Callable[[RobotState], bool] | None = None) -> list[RobotState]:
            """Tend the supervisor for ``seconds``, or until a state meets ``stop_at``; the states that arrived."""
            arrived: list[RobotState] = []
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                for line in supervisor.poll():
                    if "exited" in line:
                        raise RuntimeError(f"{line} (logs in {supervisor.log_dir})")
                batch = [received.message for received in states.drain()]
                arrived += batch
                if stop_at is not None and any(stop_at(state) for state in batch):
                    break
                time.sleep(POLL_S)
            return arrived

        if not any(_from_a_policy(state) for state in poll(timeout_s, stop_at=_from_a_policy)):
            raise RuntimeError(f"no targets from a policy reached the robot in {timeout_s:g}s "
                               f"(logs in {supervisor.log_dir})")
        report(f"a policy drives the robot; warming up {warmup_s:g}s, then measuring {duration_s:g}s")
        poll(warmup_s)
        meter = LatencyMeter()
        measured = poll(duration_s)
        for state in measured:
            meter.add(state.upper_applied)
        return TraceResult(meter.report(), len(measured), sum(_from_a_policy(s) for s in measured),
                           {"before": load_before, "after": os.getloadavg(), "cpus": os.cpu_count()})
    finally:
        supervisor.stop()
        bus.close()
        router.close()
