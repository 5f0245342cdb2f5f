"""The base of every service: a transport-free core is wired to the bus here.

A service declares its parameters (a pydantic model), its named rates with defaults (``loop`` is the main
loop), and implements ``setup`` (declare publishers and subscribers), ``step`` (one tick of the main
loop) and optionally ``teardown`` and ``custom_stats``. The base provides the bus, a liveliness token,
a queryable answering ``info``, ``stats`` and ``config`` (and, for the robot's driver, the robot spec and
the message schemas), the drift-free rate loop, SIGINT/SIGTERM handling, and a clean close on every exit
path.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Literal

from pydantic import BaseModel, ConfigDict

from schemas.messages import SCHEMA_VERSION, Header
from schemas.robot_spec import RobotSpec
from schemas.service_info import ServiceConfig, ServiceInfo, ServiceStats, schema_hash
from schemas.self_description import schema_documents, spec_document
from schemas.topics import SCHEMAS, Topics, service_query, service_token
from services.bus import Bus, BusConfig, Received
from services.lockstep import ClockFollower
from services.logs import get_logger, log_event
from services.rate_loop import RateLoop, Tick


class NoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")


@dataclass
class ServiceContext:
    """Everything a service needs to know about where and how it runs."""

    name: str
    kind: str
    host: str
    robot: str
    spec: RobotSpec
    bus_config: BusConfig
    spec_path: Path | None = None  # where the spec was loaded from (MJCF paths are relative to it)
    version: str = "0.1.0"
    rates: dict[str, float] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    timing: Literal["realtime", "lockstep"] = "realtime"
    control_hz: float = 100.0
    lockstep_timeout_s: float = 5.0
    lockstep_followers: dict[str, float] = field(default_factory=dict)  # the clock waits for these


class Service:
    kind: ClassVar[str] = "service"
    Params: ClassVar[type[BaseModel]] = NoParams
    default_rates: ClassVar[dict[str, float]] = {"loop": 100.0}
    # In lockstep, "clock" keeps time for everyone (the simulator), "follow" steps on the clock and the
    # clock waits for it (controllers), "observe" runs on the wall clock and is never waited for.
    lockstep_role: ClassVar[Literal["clock", "follow", "observe"]] = "observe"
    # The robot's driver (the simulator, or a real robot's driver with the same topics) answers the robot
    # spec and every message type's schema on the bus: the process whose streams readers most want to
    # decode, and one answer per key rather than one from every service.
    describes_robot: ClassVar[bool] = False
    # Modules ``setup`` imports lazily (torch, MuJoCo): a warm standby imports them before it takes over.
    warm_imports: ClassVar[tuple[str, ...]] = ()

    def __init__(self, context: ServiceContext) -> None:
        self.context = context
        self.name = context.name
        self.spec = context.spec
        self.topics = Topics(context.robot)
        self.params = self.Params.model_validate(context.params)
        self.rates = {**self.default_rates, **context.rates}
        self.log = get_logger(f"{context.robot}.{context.name}")
        self.loop = RateLoop(self.rates["loop"])
        self.stop_event = threading.Event()
        self.started_ns = time.time_ns()
        self.bus: Bus | None = None
        self.follower: ClockFollower | None = None
        self._introspection_seq = 0
        self._set_up = False  # stats are queryable from the start; a service's own only after setup

    @property
    def lockstep(self) -> bool:
        return self.context.timing == "lockstep" and self.lockstep_role != "observe"

    def now_ns(self) -> int:
        """Time for message stamps: sim time when the simulator keeps the clock, wall time otherwise."""
        if self.lockstep and self.lockstep_role == "follow":
            return self.follower.sim_time_ns if self.follower is not None else 0
        return time.time_ns()

    # -- to implement -------------------------------------------------------------------------------------

    def setup(self) -> None:
        """Declare publishers and subscribers on ``self.bus``."""

    def step(self, tick: Tick) -> None:
        """One tick of the main loop."""

    def teardown(self) -> None:
        """Release what setup acquired (the bus is closed afterwards by the base)."""

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        return {}

    def age_s(self, received: Received | None) -> float:
        """How old an input is: in lockstep sim time since its stamp (both stamps come from the
        simulator's clock), in real time wall time since it arrived (stamps of other machines may be
        skewed). Infinite when nothing has arrived."""
        if received is None:
            return float("inf")
        if self.lockstep:
            return (self.now_ns() - received.message.header.stamp_ns) / 1e9
        return (time.time_ns() - received.received_ns) / 1e9

    def drive(self, max_ticks: int | None) -> None:
        """Run ``step`` until stopped: on the wall clock, or on the simulator's clock in lockstep.
        The simulator overrides this: it is the clock."""
        if self.lockstep and self.lockstep_role == "follow":
            self.follower = ClockFollower(self.bus, self.topics, self.name, self.rates["loop"], self.context.control_hz,
                                          self.context.lockstep_timeout_s)
            self.follower.run(self.step, self.stop_event)
        else:
            self.loop.run(self.step, self.stop_event, max_ticks=max_ticks)

    # -- introspection ------------------------------------------------------------------------------------

    def _header(self) -> Header:
        self._introspection_seq += 1
        return Header(seq=self._introspection_seq, stamp_ns=time.time_ns(), producer=self.name,
                      schema_version=SCHEMA_VERSION)

    def info(self) -> ServiceInfo:
        return ServiceInfo(
            header=self._header(), name=self.name, kind=self.kind, version=self.context.version,
            host=self.context.host, robot=self.context.robot, pid=os.getpid(), started_ns=self.started_ns,
            schema_hash=schema_hash(), robot_spec_hash=self.spec.hash, rates_hz=self.rates,
        )

    def stats(self) -> ServiceStats:
        assert self.bus is not None
        return ServiceStats(
            header=self._header(), uptime_s=(time.time_ns() - self.started_ns) / 1e9, loop=self.loop.stats(),
            custom=self.custom_stats() if self._set_up else {"setting_up": True}, **self.bus.stats.snapshot(),
        )

    def config(self) -> ServiceConfig:
        return ServiceConfig(header=self._header(), config={
            "name": self.name, "kind": self.kind, "version": self.context.version, "host": self.context.host,
            "robot": self.context.robot, "rates": self.rates, "params": self.params.model_dump(mode="json"),
        })

    # -- lifecycle ----------------------------------------------------------------------------------------

    def request_stop(self, *_: Any) -> None:
        self.stop_event.set()

    def _stop_on_signals(self) -> None:
        """SIGINT and SIGTERM stop the service. The handler only writes a byte to a pipe, and a thread of
        its own sets the stop event: setting it in the handler could deadlock, as the handler may run in
        the main thread while that thread is inside the same event's wait, holding the event's lock."""
        read_fd, write_fd = os.pipe()

        def relay() -> None:
            os.read(read_fd, 1)
            self.request_stop()

        threading.Thread(target=relay, name="stop-on-signal", daemon=True).start()
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: os.write(write_fd, b"\0"))

    def run(self, install_signal_handlers: bool = True, max_ticks: int | None = None,
            on_live: Callable[[], None] | None = None) -> None:
        """Open the bus, announce the service, run the loop until stopped, and always clean up.
        ``on_live`` is called once the service has announced itself (its token is declared)."""
        if install_signal_handlers:
            self._stop_on_signals()
        bus_config = self.context.bus_config
        if self.context.timing == "lockstep":
            bus_config = dataclasses.replace(bus_config, lossless=True)  # the loop waits for every sample
        self.bus = Bus(bus_config, producer=self.name, clock_ns=self.now_ns)
        try:
            host, name = self.context.host, self.name
            if self.describes_robot:  # before info answers: a service that answers describes itself already
                self.bus.documents_queryable(f"{SCHEMAS}/**", schema_documents())
                self.bus.documents_queryable(self.topics.spec, {self.topics.spec: spec_document(self.spec)})
            for what, answer in (("info", self.info), ("stats", self.stats), ("config", self.config)):
                self.bus.queryable(service_query(host, name, what), answer)
            self.setup()
            self._set_up = True
            self.bus.declare_token(service_token(host, name, self.context.version, os.getpid(), schema_hash()))
            log_event(self.log, logging.INFO, "service.started", kind=self.kind, pid=os.getpid(),
                      rate_hz=self.rates["loop"], timing=self.context.timing)
            if on_live is not None:
                on_live()
            self.drive(max_ticks)
        finally:
            try:
                self.teardown()
            finally:
                loop = self.loop.stats()
                log_event(self.log, logging.INFO, "service.stopped", ticks=loop.ticks, overruns=loop.overruns,
                          missed_ticks=loop.missed_ticks, rejected=self.bus.stats.rejected_total())
                self.bus.close()
