"""What the benchmarks that start a stack of their own share: a one-host manifest moved to a free port."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from schemas.config_files import ConfigError

POLL_S = 0.05  # as chorus up polls its supervisor


def one_host_on_port(data: dict[str, Any], port: int, source: Path, benchmark: str, standby: bool,
                     service_fields: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a manifest of one host) with its router listening on loopback ``port``, the manifest's
    ``standby`` set, and ``service_fields`` set on every service. ``source``: where ``data`` was read,
    and ``benchmark`` the command, for the error that names them."""
    hosts = data.get("hosts")
    if not isinstance(hosts, dict) or len(hosts) != 1:
        raise ConfigError(source, [("hosts", f"the {benchmark} benchmark runs a manifest of exactly one host")])
    [(host, entry)] = hosts.items()
    zenoh_settings = {**(entry or {}).get("zenoh", {}), "listen": [f"tcp/127.0.0.1:{port}"]}
    services = [{**s, **service_fields} for s in data.get("services", [])]
    return {**data, "standby": standby, "hosts": {host: {**(entry or {}), "zenoh": zenoh_settings}},
            "services": services}
