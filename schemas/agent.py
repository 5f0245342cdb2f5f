"""What a host agent and the commands that use it say to each other (``chorus agent``, ``chorus up``,
``chorus logs``, ``chorus policy deploy``): requests to start and stop services of a manifest on the
agent's host, the agent's status, and pieces of a service's log."""

from __future__ import annotations

from pydantic import Field

from schemas.messages import Message, Model

CHUNK = r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,63}$"
MAX_LOG_BYTES = 256 * 1024  # one reply's worth of log: well under a message's payload limit


class StartServices(Message):
    """Start services of ``manifest`` (a manifest's YAML text) on the agent's host, owned by ``owner``: the
    agent stops them when the owner's liveliness token goes (its `chorus up` stopped or vanished).
    ``owner`` None: the owner of the services already running there (a roll-out joins the stack)."""

    owner: str | None = Field(default=None, pattern=CHUNK)
    manifest: str = Field(max_length=512 * 1024)
    robot_spec_hash: str = Field(description="the sender's robot spec: the agent refuses another")
    schema_hash: str = Field(description="the sender's message schemas: the agent refuses others")
    services: list[str] | None = Field(default=None, description="names; None: every service of the host")


class StopServices(Message):
    """Stop services on the agent's host: those named, or every service of ``owner``."""

    owner: str | None = Field(default=None, pattern=CHUNK)
    services: list[str] | None = None


class AgentService(Model):
    """One supervised service, as its agent sees it."""

    name: str
    kind: str
    version: str
    owner: str
    state: str = Field(description="running, restarting, exited, failed or stopped")
    pid: int | None = None
    restarts: int = 0
    warm_restarts: int = Field(default=0, description="restarts its warm standby took over")
    standby: str = Field(default="off", description="its warm standby: off, none (being replaced), starting "
                                                    "(importing) or ready")
    uptime_s: float = 0.0
    last_exit_code: int | None = None


class AgentReply(Message):
    """The answer to a start or stop: ``refused`` says why nothing was done; ``services`` what it touched."""

    host: str
    refused: str | None = None
    services: list[AgentService] = []


class AgentStatus(Message):
    host: str
    robot: str
    pid: int
    schema_hash: str
    robot_spec_hash: str
    owners: list[str] = Field(default=[], description="owners whose services run here")
    services: list[AgentService] = []


class LogRequest(Message):
    service: str = Field(pattern=CHUNK)
    offset: int = Field(default=-1, ge=-1, description="byte offset in the log; -1: its last max_bytes")
    max_bytes: int = Field(default=16 * 1024, ge=1, le=MAX_LOG_BYTES)


class LogChunk(Message):
    service: str
    offset: int
    next_offset: int = Field(description="where the next request continues")
    size: int = Field(description="the log's size now, bytes")
    text: str


AGENT_TYPES: dict[str, type[Message]] = {cls.type_name(): cls for cls in (
    StartServices, StopServices, AgentReply, AgentStatus, LogRequest, LogChunk)}
