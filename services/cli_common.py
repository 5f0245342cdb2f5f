"""What every `chorus` verb shares: consoles, common options, errors, and a short-lived bus."""

from __future__ import annotations

import os
import sys
from typing import Annotated, Any

import typer
from rich.console import Console

from services.bus import Bus, BusConfig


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
RobotOption = Annotated[str, typer.Option("--robot", help="robot id for keys given relative to chorus/<robot>/")]


def fail(message: str, code: int = 2) -> None:
    err.print(f"[bold red]error:[/] {message}", highlight=False)
    raise typer.Exit(code)


def interrupt(*_: Any) -> None:
    """SIGTERM handler: stop the way Ctrl-C does."""
    raise KeyboardInterrupt


def tool_bus(connect: str, producer: str = "chorus-cli") -> Bus:
    """A short-lived session for a CLI verb: a client of the given router, multicast off."""
    try:
        return Bus(BusConfig(mode="client", connect=[connect], listen=[]), producer=producer)
    except Exception as error:  # zenoh raises ZError with the reason (unreachable, malformed endpoint)
        fail(f"cannot reach a Zenoh router at {connect}: {error}. Is `chorus up` (or `chorus router`) running?")
