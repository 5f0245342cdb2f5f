"""Deployment manifests: which hosts exist, how they reach each other over Zenoh, and which services
each runs with which version, rates and parameters. Validated completely at load time, so a typo is an
error naming the file and the field, not a crash minutes later."""

from __future__ import annotations

import re
import socket
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from robots import DEFAULT_SPEC_PATH, load_spec
from schemas.config_files import ConfigError, problems_of, read_yaml
from schemas.robot_spec import RobotSpec
from schemas.topics import Topics
from services.bus import BusConfig
from services.priority import Priority
from services.registry import KIND_PRIORITY, SERVICE_KINDS, service_class

CHUNK = r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,63}$"  # a Zenoh key chunk without wildcards
ENDPOINT = r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+"
MAX_RATE_HZ = 10_000.0
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


class ZenohSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")

    listen: list[str] = Field(default=[DEFAULT_ROUTER_ENDPOINT], description="the host router's endpoints")
    connect: list[str] | None = Field(default=None, description="routers of other hosts (default: all of them)")
    service_mode: Literal["peer", "client"] = "peer"
    overrides: dict[str, Any] = Field(default={}, description="raw Zenoh config for every session of the host")

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, value: list[str] | None) -> list[str] | None:
        for endpoint in value or []:
            if not isinstance(endpoint, str) or not re.match(ENDPOINT, endpoint):
                raise ValueError(f"endpoint {endpoint!r} is not PROTOCOL/ADDRESS (e.g. tcp/127.0.0.1:7447)")
        return value


class HostEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")
    zenoh: ZenohSettings = ZenohSettings()
    description: str = ""


class ServiceEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(pattern=CHUNK)
    kind: str
    host: str
    version: str = Field(default="0.1.0", pattern=CHUNK)
    rates: dict[str, float] = {}
    params: dict[str, Any] = {}
    restart: Literal["always", "on-failure", "never"] = "on-failure"
    standby: bool | None = Field(default=None, description="a warm standby process that takes over when this "
                                                           "one dies (None: the manifest's standby)")
    priority: Priority | None = Field(
        default=None, description="scheduling: control (niceness -10 relative to the supervisor), command (-5), "
                                  "normal (0) or tool (+10); None: by kind (the simulator and controllers control, "
                                  "teleop and policies command, monitors and recorders tool)")
    enabled: bool = True

    @property
    def scheduling(self) -> Priority:
        """The priority this service runs at: its own, else its kind's."""
        return self.priority or KIND_PRIORITY[self.kind]

    @field_validator("kind")
    @classmethod
    def _known_kind(cls, kind: str) -> str:
        if kind not in SERVICE_KINDS:
            raise ValueError(f"unknown kind {kind!r}; allowed: {', '.join(sorted(SERVICE_KINDS))}")
        return kind

    @field_validator("rates")
    @classmethod
    def _positive_rates(cls, rates: dict[str, float]) -> dict[str, float]:
        for name, hz in rates.items():
            if not 0 < hz <= MAX_RATE_HZ:
                raise ValueError(f"rate {name!r} = {hz} Hz; must be in (0, {MAX_RATE_HZ:g}]")
        return rates


class Timing(BaseModel):
    """How the services of a manifest keep time (DESIGN §5a). Real time: each service runs its own
    wall-clock loop. Lockstep: the simulator is the clock and waits every tick for the services in the
    loop, so a seed gives the same trajectory bit for bit."""

    model_config = ConfigDict(extra="forbid")
    mode: Literal["realtime", "lockstep"] = "realtime"
    control_hz: float = Field(default=100.0, gt=0, le=MAX_RATE_HZ, description="the simulator's control tick")
    lockstep_timeout_s: float = Field(default=5.0, gt=0, description="how long the clock waits for a late service")


class Manifest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    robot: str = Field(default="sim0", pattern=CHUNK, description="robot id: topics live under chorus/<robot>/")
    robot_spec: str | None = Field(default=None, description="path to a spec.yaml, relative to the manifest")
    timing: Timing = Timing()
    standby: bool = Field(default=False, description="a warm standby for every restarted service that does not "
                                                      "say otherwise: a restart in about a second instead of the "
                                                      "new process's imports, for one more process's memory each")
    hosts: dict[str, HostEntry] = Field(min_length=1)
    services: list[ServiceEntry] = []
    path: Path | None = Field(default=None, exclude=True)

    @field_validator("robot")
    @classmethod
    def _robot_id(cls, robot: str) -> str:
        Topics(robot)  # refuses the ids of the bus's own key spaces (chorus/services, chorus/schemas)
        return robot

    @model_validator(mode="after")
    def _references(self) -> Manifest:
        names = [s.name for s in self.services]
        for index, service in enumerate(self.services):
            if names.index(service.name) != index:
                raise ValueError(f"services[{index}].name: duplicate service name {service.name!r}")
            if service.host not in self.hosts:
                raise ValueError(
                    f"services[{index}].host: unknown host {service.host!r}; hosts are {', '.join(self.hosts)}"
                )
        for host in self.hosts:
            if not re.match(CHUNK, host):
                raise ValueError(f"hosts.{host}: host name must match {CHUNK}")
        return self

    # -- derived ------------------------------------------------------------------------------------------

    @cached_property
    def spec(self) -> RobotSpec:
        return load_spec(self.spec_path)

    def service(self, name: str) -> ServiceEntry:
        for entry in self.services:
            if entry.name == name:
                return entry
        raise KeyError(f"no service {name!r} in the manifest; services are {', '.join(s.name for s in self.services)}")

    @property
    def spec_path(self) -> Path:
        if self.robot_spec is None:
            return DEFAULT_SPEC_PATH
        return (self.path.parent if self.path else Path.cwd()) / self.robot_spec

    def lockstep_followers(self) -> dict[str, float]:
        """Services the lockstep clock waits for, with the rate at which each acts."""
        followers = {}
        for entry in self.services:
            cls = service_class(entry.kind)
            if entry.enabled and cls.lockstep_role == "follow":
                followers[entry.name] = {**cls.default_rates, **entry.rates}["loop"]
        return followers

    def wants_standby(self, entry: ServiceEntry) -> bool:
        """Whether ``entry`` runs with a warm standby: never for a service that is not restarted."""
        return entry.restart != "never" and (self.standby if entry.standby is None else entry.standby)

    def services_on(self, host: str) -> list[ServiceEntry]:
        return [s for s in self.services if s.host == host and s.enabled]

    def local_host(self, requested: str | None = None) -> str:
        """The host this machine plays: ``requested``, else the one named like this machine, else the
        only host."""
        if requested is not None:
            if requested not in self.hosts:
                raise KeyError(f"no host {requested!r} in the manifest; hosts are {', '.join(self.hosts)}")
            return requested
        hostname = socket.gethostname().split(".")[0]
        if hostname in self.hosts:
            return hostname
        if len(self.hosts) == 1:
            return next(iter(self.hosts))
        raise KeyError(f"this machine ({hostname}) is none of the hosts {', '.join(self.hosts)}: pass --host")

    def router_config(self, host: str) -> BusConfig:
        settings = self.hosts[host].zenoh
        connect = settings.connect
        if connect is None:
            connect = [e for name, h in self.hosts.items() if name != host for e in h.zenoh.listen]
        return BusConfig(mode="router", listen=list(settings.listen), connect=connect,
                         overrides=dict(settings.overrides))

    def service_bus_config(self, host: str) -> BusConfig:
        settings = self.hosts[host].zenoh
        listen = ["tcp/127.0.0.1:0"] if settings.service_mode == "peer" else []
        return BusConfig(mode=settings.service_mode, connect=list(settings.listen), listen=listen,
                         overrides=dict(settings.overrides))


def validate_service_settings(entry: ServiceEntry, index: int, timing: Timing) -> list[tuple[str, str]]:
    """Check rates and params against what the service kind declares."""
    cls = service_class(entry.kind)
    problems = []
    loop_hz = {**cls.default_rates, **entry.rates}["loop"]
    if timing.mode == "lockstep" and cls.lockstep_role == "follow":
        ticks = timing.control_hz / loop_hz
        if abs(ticks - round(ticks)) > 1e-9:
            problems.append((f"services[{index}].rates.loop", f"{loop_hz} Hz must divide the lockstep control rate "
                             f"{timing.control_hz:g} Hz (the service acts every whole number of ticks)"))
    for name in entry.rates:
        if name not in cls.default_rates:
            problems.append((f"services[{index}].rates.{name}",
                             f"{entry.kind} has no rate {name!r}; allowed: {', '.join(cls.default_rates)}"))
    try:
        cls.Params.model_validate(entry.params)
    except ValidationError as error:
        problems += problems_of(error, ("services", index, "params"))
    return problems


def load_manifest(path: str | Path, check_services: list[str] | None = None) -> Manifest:
    """The manifest at ``path``, validated; the rates and params of the services ``check_services`` names
    only (None: of every service). Checking a service imports its kind's module (MuJoCo, torch): a
    service's own process checks its own entry, which its supervisor had checked with all the others."""
    path = Path(path)
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(path, [("", f"a manifest is a mapping with robot, hosts and services; got {type(data).__name__}")])
    try:
        manifest = Manifest.model_validate(data)
    except ValidationError as error:
        problems = []
        for field, message in problems_of(error):
            # Cross-field checks report their own location at the start of the message.
            if not field and message.startswith("Value error, ") and ": " in message:
                where, _, what = message.removeprefix("Value error, ").partition(": ")
                problems.append((where, what))
            else:
                problems.append((field, message.removeprefix("Value error, ")))
        raise ConfigError(path, problems) from None
    manifest.path = path.resolve()
    problems = [p for index, entry in enumerate(manifest.services)
                if check_services is None or entry.name in check_services
                for p in validate_service_settings(entry, index, manifest.timing)]
    if problems:
        raise ConfigError(path, problems)
    try:
        manifest.spec
    except ConfigError as error:
        raise ConfigError(path, [("robot_spec", str(error))]) from None
    return manifest


