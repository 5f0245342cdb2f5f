"""The live status table of a supervised stack: each service's process state, loop rate, misses and
rejections, and a few words of its own (an episode, a phase, a source)."""

from __future__ import annotations

import time

from rich.table import Table

from schemas.service_info import ServiceStats
from schemas.topics import service_query
from services.bus import Bus
from services.supervisor import Supervisor

# What a service kind says of itself in the table's last column (keys of its custom stats).
HIGHLIGHTS = {
    "sim": ("episode", "real_time_factor", "sim_time_s"),
    "wbc": ("active_source", "head_mode", "watchdog_trips"),
    "scripted_teleop": ("episode", "phase"),
    "teleop": ("device", "connected"),
    "policy": ("policy", "version", "inference_ms_mean"),
    "episode_recorder": ("episodes_committed", "episodes_dropped"),
    "locomotion": ("mode",),
}


def _highlight(kind: str, stats: ServiceStats | None) -> str:
    if stats is None:
        return ""
    words = []
    for key in HIGHLIGHTS.get(kind, ()):
        if key in stats.custom:
            value = stats.custom[key]
            words.append(f"{key}={value:.2f}" if isinstance(value, float) else f"{key}={value}")
    return " ".join(words)


def status_table(supervisor: Supervisor, stats: dict[str, ServiceStats], title: str) -> Table:
    table = Table(title=title, title_justify="left")
    for column in ("service", "kind", "state", "pid", "restarts", "uptime", "loop Hz", "missed", "rejected", "status"):
        table.add_column(column, no_wrap=True)
    now = time.monotonic()
    for child in supervisor.children:
        s = stats.get(child.entry.name)
        loop = s.loop if s else None
        state = {"running": "[green]running", "backoff": "[yellow]restarting", "failed": "[red]failed"}.get(
            child.state, child.state)
        table.add_row(
            child.entry.name, child.entry.kind, state, str(child.pid or "-"), str(child.restarts),
            f"{child.uptime(now):.0f}s", f"{loop.measured_hz:.1f}/{loop.target_hz:g}" if loop else "-",
            str(loop.missed_ticks) if loop else "-",
            str(sum(sum(r.values()) for r in s.rejected.values())) if s else "-", _highlight(child.entry.kind, s),
        )
    return table


def poll_stats(bus: Bus, host: str) -> dict[str, ServiceStats]:
    return {key.split("/")[3]: msg for key, msg in bus.query(service_query(host, "*", "stats"), timeout=0.5)
            if isinstance(msg, ServiceStats)}
