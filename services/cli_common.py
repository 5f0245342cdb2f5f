"""What every `chorus` verb shares: consoles, common options, errors, and a short-lived bus."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.console import Console

from services.bus import Bus, BusConfig, zenoh_reason


def _width() -> int | None:
    """Off a terminal (a pipe, a log file, CI) rich assumes 80 columns and cuts keys and table headers:
    200 there, unless COLUMNS says otherwise; a terminal's own width on one."""
    return None if sys.stdout.isatty() or "COLUMNS" in os.environ else 200


console = Console(width=_width())
err = Console(stderr=True, soft_wrap=True)

ConnectOption = Annotated[str, typer.Option(
    "--connect", envvar="CHORUS_CONNECT", help="Zenoh endpoint of a router to reach (e.g. on another machine)")]
JsonOption = Annotated[bool, typer.Option("--json", help="machine-readable output")]
TimeoutOption = Annotated[float, typer.Option(min=0.0, help="seconds to wait for the services' replies")]
ManifestOption = Annotated[Optional[Path], typer.Option(
    "--manifest", envvar="CHORUS_MANIFEST",
    help="reach the routers of this deployment manifest (its hosts' TCP endpoints) instead of --connect")]
RobotOption = Annotated[str, typer.Option("--robot", help="robot id for keys given relative to chorus/<robot>/")]


def fail(message: str, code: int = 2) -> None:
    err.print(f"[bold red]error:[/] {message}", highlight=False)
    raise typer.Exit(code)


def check_screenshot_args(out: Path, chromium: Path, option: str = "") -> None:
    """Refuse a screenshot that could not be written or taken: ``out`` a .png in an existing directory,
    ``chromium`` a file. ``option``: how the command names ``out`` in its errors (an option, or none)."""
    named = f"{option} {out}" if option else str(out)
    if out.suffix.lower() != ".png":
        fail(f"{named}: the screenshot is a .png")
    if not out.parent.is_dir():
        fail(f"{named}: no such directory {out.parent}")
    if not chromium.is_file():
        fail(f"--chromium {chromium}: not found (Debian: apt-get install chromium)")


def interrupt(*_: Any) -> None:
    """SIGTERM handler: stop the way Ctrl-C does."""
    raise KeyboardInterrupt


def router_endpoints(connect: str, manifest: Path | None) -> list[str]:
    """Where a CLI verb looks for a router: ``--connect``, or every TCP endpoint a manifest's hosts listen
    on, loopback first (on one of its hosts, that host's own router is the nearest). TLS and QUIC links
    need a host's certificate, which a tool does not carry."""
    if manifest is None:
        return [connect]
    from schemas.config_files import ConfigError
    from services.manifest import load_manifest

    try:
        loaded = load_manifest(manifest)
    except ConfigError as error:
        fail(str(error).replace("\n", "; "))
    endpoints = list(dict.fromkeys(e for host in loaded.hosts.values() for e in host.zenoh.listen
                                   if e.split("/", 1)[0] == "tcp"))
    if not endpoints:
        fail(f"--manifest {manifest}: no host listens on a TCP endpoint a tool could reach")
    return sorted(endpoints, key=lambda e: not e.split("/", 1)[1].startswith(("127.", "localhost", "[::1]")))


def tool_bus(endpoints: list[str], producer: str = "chorus-cli") -> Bus:
    """A short-lived session for a CLI verb: a client of the first router it reaches, multicast off."""
    try:
        return Bus(BusConfig(mode="client", connect=endpoints, listen=[]), producer=producer)
    except Exception as error:  # zenoh raises ZError with the reason (unreachable, malformed endpoint)
        fail(f"cannot reach a Zenoh router at {', '.join(endpoints)}: {zenoh_reason(error)}. Is `chorus up` (or "
             "`chorus router`) running?")
