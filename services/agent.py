"""A host agent's core, free of any transport: it starts services of a manifest on its host for an owner
(a `chorus up` on another host, or on this one), stops them on request or when their owner is gone, and
reports their state and logs. ``services.agent_bus`` puts it on the bus; this module only decides.

Each start request becomes a group (one Supervisor) with its owner. A request is refused, with a line
saying why, when the sender speaks other message schemas or knows another robot, when its manifest is
invalid or is for another robot, or when a service it names already runs here."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from itertools import count
from pathlib import Path
from typing import Callable

import yaml

from schemas.agent import AgentReply, AgentService, AgentStatus, LogChunk, LogRequest, StartServices, StopServices
from schemas.config_files import ConfigError
from schemas.messages import SCHEMA_VERSION, Header
from schemas.service_info import schema_hash
from services.manifest import Manifest, load_manifest
from services.supervisor import Child, Supervisor

LIVE_STATES = ("running", "backoff")


@dataclass
class Group:
    owner: str
    supervisor: Supervisor


def service_row(owner: str, child: Child) -> AgentService:
    """A supervised child as a row of an agent's status."""
    state = "restarting" if child.state == "backoff" else child.state
    return AgentService(name=child.entry.name, kind=child.entry.kind, version=child.entry.version, owner=owner,
                        state=state, pid=child.pid, restarts=child.restarts, warm_restarts=child.warm_restarts,
                        standby=child.standby_state,
                        uptime_s=round(child.uptime(time.monotonic()), 1), last_exit_code=child.last_exit_code)


class Refused(Exception):
    """A request the agent will not carry out; the message says why, in one line."""


class HostAgent:
    """The services one host runs for their owners. ``log_root`` holds each owner's logs and the manifests
    received."""

    def __init__(self, manifest: Manifest, host: str, log_root: Path) -> None:
        if host not in manifest.hosts:
            raise KeyError(f"no host {host!r} in the manifest; hosts are {', '.join(manifest.hosts)}")
        self.manifest = manifest
        self.host = host
        self.log_root = log_root
        self.groups: list[Group] = []
        self._received = count(1)
        self._seq = count(1)

    def header(self) -> Header:
        return Header(seq=next(self._seq), stamp_ns=time.time_ns(), producer=f"agent-{self.host}",
                      schema_version=SCHEMA_VERSION)

    # -- requests -------------------------------------------------------------------------------------

    def adopt(self, owner: str, supervisor: Supervisor) -> None:
        """Take a group started elsewhere (a `chorus up`'s own services on its host)."""
        self.groups.append(Group(owner, supervisor))

    def owners(self) -> list[str]:
        """Owners with a service running (or restarting) here, oldest first."""
        return list(dict.fromkeys(g.owner for g in self.groups
                                  if any(c.state in LIVE_STATES for c in g.supervisor.children)))

    def start(self, request: StartServices, owner_alive: Callable[[str], bool]) -> AgentReply:
        """Start what ``request`` asks (see the module's doc for refusals); ``owner_alive`` says whether
        an owner's liveliness token is present."""
        try:
            owner = self._owner_of(request.owner)
            if not owner_alive(owner):
                raise Refused(f"owner {owner!r} has no liveliness token here: its services would be stopped at once")
            self._check_sender(request)
            manifest = self._received_manifest(request.manifest, owner)
            names = request.services if request.services is not None else [e.name for e in manifest.services_on(self.host)]
            running = {c.entry.name: g.owner for g in self.groups for c in g.supervisor.children
                       if c.state in LIVE_STATES}
            taken = [f"{name} (owner {running[name]})" for name in names if name in running]
            if taken:
                raise Refused(f"already running on {self.host}: {', '.join(taken)}")
            if not names:
                return AgentReply(header=self.header(), host=self.host)
            try:
                supervisor = Supervisor(manifest, self.host, names, self.log_root / owner)
            except KeyError as error:
                raise Refused(error.args[0]) from None
        except Refused as refusal:
            return AgentReply(header=self.header(), host=self.host, refused=str(refusal))
        supervisor.start()
        self.groups.append(Group(owner, supervisor))
        return AgentReply(header=self.header(), host=self.host,
                          services=[service_row(owner, c) for c in supervisor.children])

    def _owner_of(self, requested: str | None) -> str:
        if requested is not None:
            return requested
        owners = self.owners()
        if len(owners) != 1:
            raise Refused(f"no `chorus up` owns services on {self.host}: start the stack first" if not owners else
                          f"several owners run services on {self.host} ({', '.join(owners)}): name one")
        return owners[0]

    def _check_sender(self, request: StartServices) -> None:
        if request.schema_hash != schema_hash():
            raise Refused(f"the sender's message schemas ({request.schema_hash}) differ from {self.host}'s "
                          f"({schema_hash()}): run the same Chorus version on both")
        if request.robot_spec_hash != self.manifest.spec.hash:
            raise Refused(f"the sender's robot spec ({request.robot_spec_hash}) is not {self.host}'s "
                          f"({self.manifest.spec.name} {self.manifest.spec.hash})")

    def _received_manifest(self, text: str, owner: str) -> Manifest:
        """The sender's manifest, validated, written where its services can read it; the robot spec is
        this host's own (the sender's has the same hash, checked above, but its path is the sender's)."""
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise Refused(f"the manifest is not YAML: {str(error).splitlines()[0]}") from None
        if not isinstance(data, dict):
            raise Refused("the manifest is not a mapping with robot, hosts and services")
        data["robot_spec"] = str(self.manifest.spec_path)
        directory = self.log_root / "manifests"
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / f"{owner}-{os.getpid()}-{next(self._received)}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        try:
            manifest = load_manifest(path)
        except ConfigError as error:
            raise Refused(f"invalid manifest: {str(error).replace(chr(10), '; ')}") from None
        if manifest.robot != self.manifest.robot:
            raise Refused(f"the manifest is for robot {manifest.robot!r}; {self.host} serves {self.manifest.robot!r}")
        if self.host not in manifest.hosts:
            raise Refused(f"the manifest has no host {self.host!r}; its hosts are {', '.join(manifest.hosts)}")
        return manifest

    def stop(self, request: StopServices) -> AgentReply:
        """Stop the services named (of ``request.owner`` only, when given), or all of the owner's."""
        if request.services is None and request.owner is None:
            return AgentReply(header=self.header(), host=self.host, refused="name the services or their owner")
        groups = [g for g in self.groups if request.owner is None or g.owner == request.owner]
        if request.services is not None:
            live = {c.entry.name for g in groups for c in g.supervisor.children if c.state in LIVE_STATES}
            missing = sorted(set(request.services) - live)
            if missing:
                return AgentReply(header=self.header(), host=self.host,
                                  refused=f"not running on {self.host}: {', '.join(missing)}")
        stopped = []
        for group in groups:
            names = None if request.services is None else [
                c.entry.name for c in group.supervisor.children if c.entry.name in request.services]
            if names == []:
                continue
            group.supervisor.stop(names=names)
            stopped += [service_row(group.owner, c) for c in group.supervisor.children if names is None or c.entry.name in names]
        self._forget_stopped()
        return AgentReply(header=self.header(), host=self.host, services=stopped)

    def owner_gone(self, owner: str) -> list[str]:
        """The owner's token went: stop its services. Their names."""
        groups = [g for g in self.groups if g.owner == owner]
        names = [c.entry.name for g in groups for c in g.supervisor.children if c.state in LIVE_STATES]
        for group in groups:
            group.supervisor.stop()
        self._forget_stopped()
        return names

    def _forget_stopped(self) -> None:
        self.groups = [g for g in self.groups if any(c.state != "stopped" for c in g.supervisor.children)]

    def stop_all(self) -> None:
        for group in self.groups:
            group.supervisor.stop()
        self.groups = []

    def poll(self) -> list[str]:
        """Reap and restart children; what happened, as log lines."""
        return [line for group in self.groups for line in group.supervisor.poll()]

    # -- reports --------------------------------------------------------------------------------------

    def status(self) -> AgentStatus:
        return AgentStatus(header=self.header(), host=self.host, robot=self.manifest.robot, pid=os.getpid(),
                           schema_hash=schema_hash(), robot_spec_hash=self.manifest.spec.hash, owners=self.owners(),
                           services=[service_row(g.owner, c) for g in self.groups for c in g.supervisor.children])

    def log(self, request: LogRequest) -> LogChunk:
        """A piece of a service's log; KeyError when no service of that name is supervised here."""
        children = [c for g in self.groups for c in g.supervisor.children if c.entry.name == request.service]
        if not children:
            names = sorted({c.entry.name for g in self.groups for c in g.supervisor.children})
            raise KeyError(f"no service {request.service!r} on {self.host}; its services are "
                           f"{', '.join(names) or 'none'}")
        path = children[-1].log_path
        size = path.stat().st_size if path.exists() else 0
        start = max(0, size - request.max_bytes) if request.offset < 0 else min(request.offset, size)
        data = b""
        if size > start:
            with open(path, "rb") as log:
                log.seek(start)
                data = log.read(request.max_bytes)
        return LogChunk(header=self.header(), service=request.service, offset=start, next_offset=start + len(data),
                        size=size, text=data.decode(errors="replace"))
