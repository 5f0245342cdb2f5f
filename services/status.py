"""The live status table of a supervised stack, every host's services: each one's process state, loop rate, misses and
rejections, and a few words of its own (an episode, a phase, a source)."""

from __future__ import annotations

from rich.table import Table

from schemas.agent import AgentService
from schemas.service_info import ServiceStats
from schemas.topics import service_query
from services.agent import service_row
from services.bus import Bus
from services.supervisor import Supervisor

# What a service kind says of itself in the table's last column (keys of its custom stats).
HIGHLIGHTS = {
    "sim": ("episode", "real_time_factor", "sim_time_s"),
    "wbc": ("active_source", "head_mode", "watchdog_trips"),
    "scripted_teleop": ("episode", "phase"),
    "teleop": ("device", "connected", "camera_frames_sent"),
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


def supervisor_rows(supervisor: Supervisor, owner: str = "") -> list[tuple[str, AgentService]]:
    """A supervisor's children as rows of the status table: (host, service)."""
    return [(supervisor.host, service_row(owner, child)) for child in supervisor.children]


def status_table(rows: list[tuple[str, AgentService]], stats: dict[tuple[str, str], ServiceStats], title: str) -> Table:
    """Every service of ``rows`` (host, service as its agent reports it), with its stats where it answered."""
    table = Table(title=title, title_justify="left")
    for column in ("host", "service", "kind", "state", "pid", "restarts", "standby", "uptime", "loop Hz", "missed",
                   "rejected", "status"):
        table.add_column(column, no_wrap=True)
    for host, service in rows:
        s = stats.get((host, service.name))
        loop = s.loop if s else None
        state = {"running": "[green]running", "restarting": "[yellow]restarting", "failed": "[red]failed"}.get(
            service.state, service.state)
        table.add_row(
            host, service.name, service.kind, state, str(service.pid or "-"),
            f"{service.restarts} ({service.warm_restarts} warm)" if service.warm_restarts else str(service.restarts),
            "-" if service.standby == "off" else service.standby,
            f"{service.uptime_s:.0f}s", f"{loop.measured_hz:.1f}/{loop.target_hz:g}" if loop else "-",
            str(loop.missed_ticks) if loop else "-",
            str(sum(sum(r.values()) for r in s.rejected.values())) if s else "-", _highlight(service.kind, s),
        )
    return table


def poll_stats(bus: Bus, host: str = "*") -> dict[tuple[str, str], ServiceStats]:
    """The stats of every service of ``host`` ('*': of every host), by (host, name)."""
    return {tuple(key.split("/")[2:4]): msg for key, msg in bus.query(service_query(host, "*", "stats"), timeout=0.5)
            if isinstance(msg, ServiceStats)}
