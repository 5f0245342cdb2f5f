"""The runtime's verbs of ``chorus``: start services across machines, look at what runs, and debug streams.
``register`` adds them to the command that ``cli.app`` composes; this module knows no domain."""

from __future__ import annotations

import json
import os
import queue
import signal
import sys
import time
from pathlib import Path
from typing import Annotated, Any, Callable, Optional, TypeVar

import typer
from rich.live import Live
from rich.table import Table

from deploy import DEFAULT_MANIFEST, POLICY_MANIFEST, RESTART_BENCH_MANIFEST, WATCHDOG_BENCH_MANIFEST
from schemas.agent import MAX_LOG_BYTES, AgentService, LogRequest, StartServices, StopServices
from schemas.codec import DecodeError, decode
from schemas.config_files import ConfigError
from schemas.messages import SCHEMA_VERSION, Header
from schemas.service_info import ServiceInfo, ServiceStats, schema_hash
from schemas.topics import SERVICES, agent_token, message_type_of, owner_token, parse_service_token, service_query
from services.agent import HostAgent
from services.agent_bus import AgentError, AgentServer, agent_present, ask_agent, own_up_present
from services.bus import Bus, BusConfig, EndpointInUse, message_class, open_router, zenoh_reason
from services.cli_common import (ConnectOption, JsonOption, ManifestOption, RobotOption, TimeoutOption, console, err,
                                 fail, interrupt, router_endpoints, tool_bus)
from services.inspect import RateMeter, summarize
from services.logs import setup_logging
from services.manifest import DEFAULT_ROUTER_ENDPOINT, Manifest, load_manifest
from services.status import poll_stats, status_table, supervisor_rows
from services.supervisor import Supervisor

T = TypeVar("T")


def absolute_key(key: str, robot: str) -> str:
    return key if key.startswith("chorus/") else f"chorus/{robot}/{key}"


# -- chorus up / agent / logs ---------------------------------------------------------------------------------

def _load_host(manifest: Path, host: str | None) -> tuple[Manifest, str]:
    try:
        loaded = load_manifest(manifest)
        return loaded, loaded.local_host(host)
    except ConfigError as error:
        fail(str(error))
    except KeyError as error:
        fail(error.args[0])


def _host_router(loaded: Manifest, host: str, manifest: Path) -> Bus:
    try:
        return open_router(loaded.router_config(host), f"router-{host}",
                           f"the manifest's hosts.{host}.zenoh.listen ({manifest})")
    except EndpointInUse as error:
        fail(str(error))
    except Exception as error:  # zenoh's ZError says why (a bad endpoint, say)
        fail(f"cannot start the router of host {host} on {loaded.hosts[host].zenoh.listen}: {zenoh_reason(error)}")


def _chosen(loaded: Manifest, only: str | None) -> dict[str, list[str]]:
    """Host -> the names of its services to start (all enabled ones, or those ``--only`` names)."""
    names = only.split(",") if only else None
    if names is not None:
        unknown = sorted(set(names) - {e.name for e in loaded.services if e.enabled})
        if unknown:
            fail(f"--only names {unknown}, which the manifest does not run; its services are "
                 f"{', '.join(e.name for e in loaded.services if e.enabled)}")
    return {host: [e.name for e in loaded.services_on(host) if names is None or e.name in names]
            for host in loaded.hosts}


class RemoteHosts:
    """The other hosts' part of a `chorus up`: their agents start the services and stop them when this
    command stops, or when its owner tokens go with it (killed, or its host cut off)."""

    def __init__(self, bus: Bus, loaded: Manifest, owner: str, agent_timeout_s: float) -> None:
        self.bus, self.loaded, self.owner, self.agent_timeout_s = bus, loaded, owner, agent_timeout_s
        self.owned: list[str] = []  # hosts whose agent runs services for this command
        self.rows: dict[str, list[tuple[str, AgentService]]] = {}
        self.unreachable: set[str] = set()

    def start(self, host: str, names: list[str]) -> str:
        """Ask ``host``'s agent to start ``names``; a line saying what happened. Fails the command when
        no agent answers or it refuses."""
        deadline = time.monotonic() + self.agent_timeout_s
        while not agent_present(self.bus, host, timeout=0.5):
            if own_up_present(self.bus, host, timeout=0.5):
                return f"{host}: runs its own `chorus up`, which starts its services"
            if time.monotonic() > deadline:
                raise AgentError(
                    f"no agent of host {host} within {self.agent_timeout_s:g}s ({agent_token(host)}): start "
                    f"`chorus agent --manifest {self.loaded.path} --host {host}` there (systemd: chorus-agent@{host}), "
                    f"or `chorus up {self.loaded.path} --host {host}`")
        self.bus.declare_token(owner_token(host, self.owner))
        request = StartServices(header=_request_header(), owner=self.owner, manifest=self.loaded.path.read_text(),
                                robot_spec_hash=self.loaded.spec.hash, schema_hash=schema_hash(), services=names)
        reply = ask_agent(self.bus, host, "start", request, timeout=30.0)
        if reply.refused is not None:
            raise AgentError(f"the agent of {host} refused: {reply.refused}")
        self.owned.append(host)
        return f"{host}: its agent started {', '.join(s.name for s in reply.services)}"

    def poll(self) -> list[str]:
        """Every remote host's services, for the status table; a line for an agent that stopped answering."""
        happened = []
        for host in self.owned:
            try:
                status = ask_agent(self.bus, host, "status", timeout=0.5)
            except AgentError as error:
                if host not in self.unreachable:
                    happened.append(str(error))
                self.unreachable.add(host)
                continue
            self.unreachable.discard(host)
            self.rows[host] = [(host, s) for s in status.services]
        return happened

    def stop(self) -> list[str]:
        happened = []
        for host in self.owned:
            try:
                reply = ask_agent(self.bus, host, "stop", StopServices(header=_request_header(), owner=self.owner))
                self.rows[host] = [(host, s) for s in reply.services]
                happened.append(f"{host}: its agent stopped {', '.join(s.name for s in reply.services) or 'nothing'}")
            except AgentError as error:
                happened.append(f"{error} (its agent stops them itself once this command's token is gone)")
        return happened


def _request_header() -> Header:
    return Header(seq=0, stamp_ns=time.time_ns(), producer="chorus-cli", schema_version=SCHEMA_VERSION)


def up(
    manifest: Annotated[Path, typer.Argument(help="deployment manifest")] = DEFAULT_MANIFEST,
    host: Annotated[Optional[str], typer.Option(help="which host of the manifest this machine is")] = None,
    only: Annotated[Optional[str], typer.Option(help="comma-separated service names to start (of any host)")] = None,
    duration: Annotated[Optional[float], typer.Option(help="stop after this many seconds")] = None,
    log_dir: Annotated[Optional[Path], typer.Option(help="where each service's log goes")] = None,
    table: Annotated[Optional[bool], typer.Option(
        "--table/--no-table", help="live status table (on by default when stdout is a terminal)", show_default=False)] = None,
    local_only: Annotated[bool, typer.Option(
        "--local-only", help="start this host's services only, not the other hosts' through their agents")] = False,
    agent_timeout: Annotated[float, typer.Option(min=0.0, help="seconds to wait for each other host's agent")] = 30.0,
    standby: Annotated[Optional[bool], typer.Option(
        "--standby/--no-standby", help="a warm standby process behind each of this host's restarted services, so "
        "that a killed one is back in about a second (default: as the manifest says; costs one more process's "
        "memory per service, see BENCHMARKS.md)", show_default=False)] = None,
) -> None:
    """Start the services of every host (the others' through their agents), supervise them, show their status.

    This host's router and services run here; every other host's agent (`chorus agent`) starts that host's.
    Stopping this command stops them all; so does its vanishing: each agent stops what it started for it."""
    setup_logging()
    table = sys.stdout.isatty() if table is None else table
    loaded, host_name = _load_host(manifest, host)
    chosen = _chosen(loaded, only)
    router = _host_router(loaded, host_name, manifest)
    try:
        supervisor = Supervisor(loaded, host_name, chosen[host_name], log_dir, standby=standby)
    except KeyError as error:
        router.close()
        fail(error.args[0])
    owner = f"{host_name}-{os.getpid()}"
    agent = HostAgent(loaded, host_name, supervisor.log_dir)
    agent.adopt(owner, supervisor)
    remote = RemoteHosts(router, loaded, owner, agent_timeout)

    signal.signal(signal.SIGTERM, interrupt)
    endpoints = ", ".join(loaded.hosts[host_name].zenoh.listen)
    title = f"{loaded.path.name} · host {host_name} · router {endpoints}"
    console.print(f"chorus up: {title}\nlogs in {supervisor.log_dir}; Ctrl-C stops everything; "
                  "in another terminal: chorus list", highlight=False)
    started = time.monotonic()
    supervisor.start()
    server = AgentServer(router, agent, own_owner=owner)  # after the start: its first status shows them
    stats: dict[tuple[str, str], ServiceStats] = {}

    def rows() -> list[tuple[str, AgentService]]:
        return supervisor_rows(supervisor, owner) + [row for h in remote.owned for row in remote.rows.get(h, [])]

    live = None
    try:
        for other in loaded.hosts:
            if other != host_name and chosen[other] and not local_only:
                console.print(remote.start(other, chosen[other]), highlight=False)
        last_query = 0.0
        live = Live(status_table(rows(), stats, title), console=console, auto_refresh=False) if table else None
        if live:
            live.start()
        while duration is None or time.monotonic() - started < duration:
            for line in server.serve():
                console.print(line, highlight=False)  # above the live table when there is one
            if time.monotonic() - last_query > 1.0:
                for line in remote.poll():
                    console.print(line, highlight=False)
                stats = poll_stats(router)
                last_query = time.monotonic()
                if live:
                    live.update(status_table(rows(), stats, title), refresh=True)
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    except AgentError as error:
        err.print(f"[bold red]error:[/] {error}", highlight=False)
        raise typer.Exit(1)
    finally:
        if live:
            live.stop()
        console.print("stopping services…")
        for line in remote.stop():
            console.print(line, highlight=False)
        server.close()
        router.close()
        console.print(status_table(rows(), stats, "final status"))


def agent(
    manifest: Annotated[Path, typer.Option("--manifest", envvar="CHORUS_MANIFEST", help="deployment manifest")] = DEFAULT_MANIFEST,
    host: Annotated[Optional[str], typer.Option(help="which host of the manifest this machine is")] = None,
    log_dir: Annotated[Path, typer.Option(help="where the services' logs and the manifests received go")] = Path(".chorus") / "agent",
) -> None:
    """A host's agent: its router, and its services started for a `chorus up` on another host.

    systemd runs it (deploy/systemd/chorus-agent@.service). It stops the services it started for a `chorus up`
    when that command stops them or is gone."""
    setup_logging()
    loaded, host_name = _load_host(manifest, host)
    router = _host_router(loaded, host_name, manifest)
    server = AgentServer(router, HostAgent(loaded, host_name, log_dir))
    signal.signal(signal.SIGTERM, interrupt)
    console.print(f"chorus agent: host {host_name} of {loaded.path.name} · router "
                  f"{', '.join(loaded.hosts[host_name].zenoh.listen)}; logs in {log_dir}", highlight=False)
    try:
        while True:
            for line in server.serve():
                console.print(line, highlight=False)
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        router.close()


def logs(
    service: Annotated[str, typer.Argument(help="HOST/SERVICE, e.g. robot/wbc")],
    follow: Annotated[bool, typer.Option("--follow", "-f", help="keep printing what the service writes")] = False,
    tail: Annotated[int, typer.Option(min=1, max=MAX_LOG_BYTES, help="bytes of the log's end to print first")] = 16 * 1024,
    connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None,
    timeout: TimeoutOption = 2.0,
) -> None:
    """A service's log, from its host's agent (or the `chorus up` that runs it there)."""
    host, slash, name = service.partition("/")
    if not slash or not host or not name or "/" in name:
        fail(f"{service!r}: give HOST/SERVICE, e.g. robot/wbc (`chorus list` shows hosts and services)")
    endpoints = router_endpoints(connect, manifest)
    offset, size = -1, tail
    with tool_bus(endpoints) as bus:
        try:
            while True:
                request = LogRequest(header=_request_header(), service=name, offset=offset, max_bytes=size)
                try:
                    chunk = ask_agent(bus, host, "logs", request, timeout)
                except AgentError as error:
                    fail(f"{error} (through {', '.join(endpoints)})", code=1)
                except ValueError as error:  # a host name that cannot be a key chunk
                    fail(str(error))
                if chunk.size < offset:  # the log was replaced: from its start
                    offset = 0
                    continue
                sys.stdout.write(chunk.text)
                sys.stdout.flush()
                if not follow:
                    return
                offset, size = chunk.next_offset, MAX_LOG_BYTES
                if chunk.next_offset >= chunk.size:
                    time.sleep(0.5)
        except KeyboardInterrupt:
            pass


# -- chorus router -------------------------------------------------------------------------------------------

def router(
    listen: Annotated[list[str], typer.Option(help="endpoint to listen on (repeatable)")] = [DEFAULT_ROUTER_ENDPOINT],
    connect: Annotated[list[str], typer.Option(help="other routers to connect to (repeatable)")] = [],
) -> None:
    """Run a Zenoh router (zenohd is not on PyPI): one per host in multi-host set-ups."""
    try:
        bus = open_router(BusConfig(mode="router", listen=listen, connect=connect), "router", "--listen")
    except EndpointInUse as error:
        fail(str(error))
    except Exception as error:
        fail(f"cannot start a router listening on {listen}: {error}")
    console.print(f"router listening on {', '.join(listen)}; connecting to {', '.join(connect) or 'nothing'}. Ctrl-C stops it.")
    signal.signal(signal.SIGTERM, interrupt)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        bus.close()


# -- chorus list / info --------------------------------------------------------------------------------------

def live_services(bus: Bus, timeout: float) -> list[dict[str, Any]]:
    """Every live service (its liveliness token) with its kind, uptime and loop rate where it answers."""
    tokens = [t for t in (parse_service_token(k) for k in bus.alive(f"{SERVICES}/**", timeout)) if t]
    infos = {(m.host, m.name): m for _, m in bus.query(service_query("*", "*", "info"), timeout) if isinstance(m, ServiceInfo)}
    stats = {tuple(k.split("/")[2:4]): m for k, m in bus.query(service_query("*", "*", "stats"), timeout)
             if isinstance(m, ServiceStats)}
    rows = []
    for token in tokens:
        info, stat = infos.get((token.host, token.name)), stats.get((token.host, token.name))
        rows.append({
            "name": token.name, "host": token.host, "version": token.version, "pid": token.pid,
            "schema_hash": token.schema_hash, "kind": info.kind if info else None,
            "uptime_s": round(stat.uptime_s, 1) if stat else None,
            "loop_hz": round(stat.loop.measured_hz, 2) if stat and stat.loop else None,
            "target_hz": stat.loop.target_hz if stat and stat.loop else None,
        })
    return rows


def list_services(connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None,
                  json_output: JsonOption = False, timeout: TimeoutOption = 1.0) -> None:
    """The live services: name, version, host, pid, uptime, loop rate, schema hash."""
    endpoints = router_endpoints(connect, manifest)
    with tool_bus(endpoints) as bus:
        rows = live_services(bus, timeout)
    if json_output:
        print(json.dumps(rows))
        return
    if not rows:
        console.print(f"no services found through {', '.join(endpoints)}")
        return
    table = Table()
    for column in ("name", "kind", "version", "host", "pid", "uptime", "loop Hz", "schema"):
        table.add_column(column)
    for r in rows:
        rate = f"{r['loop_hz']:.1f}/{r['target_hz']:g}" if r["loop_hz"] is not None else "-"
        table.add_row(r["name"], r["kind"] or "?", r["version"], r["host"], str(r["pid"]),
                      f"{r['uptime_s']:.0f}s" if r["uptime_s"] is not None else "-", rate, r["schema_hash"])
    console.print(table)


def info(
    service: Annotated[str, typer.Argument(help="service name, or HOST/NAME")],
    connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None, json_output: JsonOption = False,
    timeout: TimeoutOption = 1.0,
) -> None:
    """A service's info, stats and config, through its queryable."""
    endpoints = router_endpoints(connect, manifest)
    host, _, name = service.rpartition("/")
    out: dict[str, Any] = {}
    with tool_bus(endpoints) as bus:
        for what in ("info", "stats", "config"):
            replies = bus.query(service_query(host or "*", name, what), timeout)
            if replies:
                out[what] = replies[0][1].model_dump(mode="json", exclude={"header"})
    if not out:
        fail(f"no service {service!r} answered through {', '.join(endpoints)} (see `chorus list`)", code=1)
    if json_output:
        print(json.dumps(out))
    else:
        console.print_json(json.dumps(out))


def swap(
    source: Annotated[Optional[str], typer.Argument(help="teleop, or policy:NAME@VERSION")] = None,
    to: Annotated[Optional[str], typer.Option("--to", help="policy NAME@VERSION (same as policy:NAME@VERSION)")] = None,
    service: Annotated[str, typer.Option(help="the whole-body controller: NAME or HOST/NAME")] = "wbc",
    connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None, json_output: JsonOption = False,
    timeout: TimeoutOption = 2.0,
) -> None:
    """Switch the robot's command source at run time; the controller blends from the current targets.
    A source that sends no fresh commands is refused (exit code 1) and the active one stays."""
    endpoints = router_endpoints(connect, manifest)
    from pydantic import ValidationError

    from schemas.messages import SourceState, SwitchSource

    if (source is None) == (to is None):
        fail("give the source (teleop or policy:NAME@VERSION) or --to NAME@VERSION, one of them")
    source = source if to is None else (to if to == "teleop" else f"policy:{to}")
    try:
        request = SwitchSource(header=Header(seq=0, stamp_ns=time.time_ns(), producer="chorus-cli",
                                                      schema_version=SCHEMA_VERSION),
                               source=source)
    except ValidationError:
        fail(f"source {source!r} is neither 'teleop' nor 'policy:NAME@VERSION'")
    host, _, name = service.rpartition("/")
    with tool_bus(endpoints) as bus:
        try:
            replies = bus.request(service_query(host or "*", name, "source"), request, timeout)
        except RuntimeError as error:
            fail(str(error))
    states = [m for _, m in replies if isinstance(m, SourceState)]
    if not states:
        fail(f"no controller {service!r} answered through {', '.join(endpoints)} (see `chorus list`)", code=1)
    state = states[0]
    if json_output:
        print(json.dumps(state.model_dump(mode="json", exclude={"header"})))
    if state.refused is not None:
        fail(f"{service}: refused {source}, still on {state.active}: {state.refused}", code=1)
    if not json_output:
        verb = "switched" if state.switched else "already on"
        console.print(f"{service}: {verb} {state.active} (was {state.previous})", highlight=False)


# -- chorus echo / hz ----------------------------------------------------------------------------------------

def _subscribe_raw(bus: Bus, key: str, depth: int = 10_000) -> queue.Queue:
    samples: queue.Queue = queue.Queue(maxsize=depth)

    def on_sample(sample: Any) -> None:
        try:  # never block Zenoh's thread: drop when the printer cannot keep up
            samples.put_nowait((str(sample.key_expr), str(sample.encoding), sample.payload.to_bytes(), time.time_ns()))
        except queue.Full:
            pass

    bus.raw_subscriber(key, on_sample)
    return samples


def _decode_any(key: str, encoding: str, payload: bytes) -> Any:
    cls = message_class(encoding) or message_type_of(key)
    if cls is None:
        raise DecodeError("unknown_type", f"no message type for encoding {encoding!r} on {key}")
    return decode(payload, cls)


def echo(
    key: Annotated[str, typer.Argument(help="key expression, wildcards allowed; relative keys are under chorus/<robot>/")],
    count: Annotated[Optional[int], typer.Option(help="stop after this many messages")] = None,
    timeout: Annotated[Optional[float], typer.Option(help="stop after this many seconds")] = None,
    robot: RobotOption = "sim0", connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None,
    json_output: JsonOption = False,
) -> None:
    """Print the decoded messages of a topic; images and long vectors are summarised."""
    endpoints = router_endpoints(connect, manifest)
    full_key = absolute_key(key, robot)
    seen = 0
    started = time.monotonic()
    with tool_bus(endpoints) as bus:
        samples = _subscribe_raw(bus, full_key)
        try:
            while (count is None or seen < count) and (timeout is None or time.monotonic() - started < timeout):
                try:
                    sample_key, encoding, payload, _ = samples.get(timeout=0.1)
                except queue.Empty:
                    continue
                seen += 1
                try:
                    message = _decode_any(sample_key, encoding, payload)
                except DecodeError as error:
                    record = {"key": sample_key, "error": str(error)}
                else:
                    record = {"key": sample_key, "type": type(message).type_name(), "message": summarize(message)}
                if json_output:
                    print(json.dumps(record), flush=True)
                else:
                    console.rule(f"{record['key']}  {record.get('type', 'undecodable')}", align="left")
                    console.print(record.get("message", record.get("error")))
        except KeyboardInterrupt:
            pass
    if count is not None and seen < count:
        raise typer.Exit(1)


def hz(
    key: Annotated[str, typer.Argument(help="key expression, wildcards allowed")],
    duration: Annotated[float, typer.Option(min=0.1, help="seconds to measure")] = 5.0,
    robot: RobotOption = "sim0", connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None,
    json_output: JsonOption = False,
) -> None:
    """Rate, period jitter, sequence gaps and message size of each matching topic."""
    endpoints = router_endpoints(connect, manifest)
    meter = RateMeter()
    full_key = absolute_key(key, robot)
    with tool_bus(endpoints) as bus:
        samples = _subscribe_raw(bus, full_key, depth=1_000_000)
        deadline = time.monotonic() + duration
        try:
            while time.monotonic() < deadline:
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
    while not samples.empty():
        sample_key, encoding, payload, arrival = samples.get_nowait()
        try:
            header = _decode_any(sample_key, encoding, payload).header
            meter.add(sample_key, arrival, len(payload), header.producer, header.seq)
        except DecodeError:
            meter.add(sample_key, arrival, len(payload), None, None)
    rows = meter.report()
    if json_output:
        print(json.dumps(rows))
        return
    if not rows:
        console.print(f"no messages on {full_key} in {duration:g}s")
        raise typer.Exit(1)
    table = Table(title=f"{full_key} over {duration:g}s")
    for column in ("key", "count", "rate Hz", "period ms (mean ± std)", "min/max ms", "gaps", "bytes", "KiB/s"):
        table.add_column(column)
    for r in rows:
        period = f"{r['period_mean_ms']:.2f} ± {r['period_std_ms']:.2f}" if r["period_mean_ms"] is not None else "-"
        extremes = f"{r['period_min_ms']:.2f}/{r['period_max_ms']:.2f}" if r["period_min_ms"] is not None else "-"
        table.add_row(r["key"], str(r["count"]), f"{r['rate_hz']:.1f}", period, extremes, str(r["sequence_gaps"]),
                      f"{r['size_mean_bytes']:.0f}", f"{r['bandwidth_kib_s']:.1f}")
    console.print(table)


# -- chorus trace -------------------------------------------------------------------------------------------

def trace(
    duration: Annotated[float, typer.Option(min=0.1, help="seconds to listen")] = 10.0,
    robot: RobotOption = "sim0", connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT, manifest: ManifestOption = None,
    json_output: JsonOption = False,
) -> None:
    """Latency from capture to joint targets applied at the robot, hop by hop (p50/p90/p99), from the
    traces the robot's state reports for the upper-body targets it applied."""
    from schemas.messages import RobotState
    from schemas.topics import Topics
    from schemas.tracing import CLOCK
    from services.inspect import LatencyMeter

    endpoints = router_endpoints(connect, manifest)
    key = Topics(robot).state
    meter = LatencyMeter()
    states = 0
    with tool_bus(endpoints, producer="chorus-trace") as bus:
        subscriber = bus.subscriber(key, RobotState, depth=100_000)
        deadline = time.monotonic() + duration
        try:
            while time.monotonic() < deadline:
                time.sleep(0.05)
                for received in subscriber.drain():
                    states += 1
                    meter.add(received.message.upper_applied)
        except KeyboardInterrupt:
            pass
    rows = meter.report()
    if json_output:
        print(json.dumps({"key": key, "duration_s": duration, "states": states, "traces": meter.traces,
                          "clock": CLOCK, "rows": rows}))
        return
    if not rows:
        console.print(f"no traced targets on {key} in {duration:g}s ({states} robot states): does a controller drive "
                      "the robot, and do the simulator and controller speak schema version 2 or later?",
                      highlight=False)
        raise typer.Exit(1)
    print_trace(rows, f"{key}: {states} robot states over {duration:g}s")


def print_trace(rows: list[dict], title: str) -> None:
    """LatencyMeter.report() rows as the table of ``chorus trace``."""
    from schemas.tracing import CLOCK

    table = Table(title=title)
    for column in ("", "hop", "count", "p50 ms", "p90 ms", "p99 ms", "max ms"):
        table.add_column(column)
    titles = {"hop": "hop", "end_to_end": "end to end (first effect)", "age": "age of applied targets"}
    for r in rows:
        table.add_row(titles[r["kind"]], r["hop"], str(r["count"]),
                      *(f"{r[name]:.1f}" for name in ("p50_ms", "p90_ms", "p99_ms", "max_ms")))
    console.print(table)
    console.print(f"clock: {CLOCK}", highlight=False)


# -- chorus bench --------------------------------------------------------------------------------------------

def certs(
    out: Annotated[Path, typer.Argument(help="directory for ca.pem, ca.key and each host's .pem and .key")],
    host: Annotated[list[str], typer.Option(help="NAME=ADDRESS: a host of the manifest and the address the others "
                                                 "dial (repeatable)")],
) -> None:
    """A CA and a certificate per host for a deployment's TLS links (deploy/secure_two_hosts.yaml)."""
    from deploy.tls import make_deployment_certs

    hosts = {}
    for item in host:
        name, equals, address = item.partition("=")
        if not equals or not name or not address:
            fail(f"--host {item!r}: expected NAME=ADDRESS, e.g. robot=192.168.1.20")
        hosts[name] = address
    if out.exists() and any(out.iterdir()):
        fail(f"{out}: not empty; certificates are never overwritten (a new CA would lock out every host)")
    try:
        written = make_deployment_certs(out, hosts)
    except ValueError as error:
        fail(str(error))
    console.print("written: " + ", ".join(str(p) for p in written) + f" (and their keys, mode 0600, in {out})",
                  highlight=False)


def bench_bus(
    quick: Annotated[bool, typer.Option(help="a tenth of the messages (a smoke run, not a measurement)")] = False,
    endpoint: Annotated[Optional[str], typer.Option(
        help="where the benchmark's own router listens (default: a free loopback port)")] = None,
    json_output: JsonOption = False,
) -> None:
    """Typed messages against raw Zenoh bytes: one-way latency and throughput, 44-joint state and 224x224 RGB."""
    from services import bench_bus as bench

    try:
        rows = bench.run_benchmark(quick=quick, endpoint=endpoint)
    except EndpointInUse as error:
        fail(str(error))
    ratio_rows = bench.ratios(rows)
    codec_rows = bench.codec_costs(quick=quick)
    stage_rows = bench.codec_stages(quick=quick)
    if json_output:
        print(json.dumps({"cases": rows, "ratios": ratio_rows, "codec": codec_rows, "stages": stage_rows}))
        return
    table = Table(title="bus: separate publisher and subscriber processes through one router, loopback")
    for column in ("case", "bytes", "p50 µs", "p99 µs", "latency recv/sent", "throughput msg/s", "MiB/s", "burst recv/sent"):
        table.add_column(column)
    for r in rows:
        table.add_row(r["case"], str(r["bytes"]), f"{r['p50_us']:.0f}", f"{r['p99_us']:.0f}",
                      f"{r['latency_received']}/{r['latency_sent']}", f"{r['throughput_msg_s']:.0f}",
                      f"{r['throughput_msg_s'] * r['bytes'] / 2**20:.1f}", f"{r['burst_received']}/{r['burst_sent']}")
    console.print(table)
    ratio_table = Table(title="typed / raw (latency: lower is better; throughput: higher is better)")
    for column in ("payload", "p50 ratio", "p99 ratio", "throughput ratio"):
        ratio_table.add_column(column)
    for r in ratio_rows:
        ratio_table.add_row(r["payload"], f"{r['p50_ratio']:.2f}", f"{r['p99_ratio']:.2f}", f"{r['throughput_ratio']:.2f}")
    console.print(ratio_table)
    codec_table = Table(title="codec alone, same process, no network: CPU µs per message (median); raw = stamp, copy, "
                              "read the stamp")
    for column in ("payload", "pacing", "typed build + encode", "typed decode", "typed", "raw", "typed - raw",
                   "typed / raw"):
        codec_table.add_column(column)
    for r in codec_rows:
        for pacing in ("paced", "hot"):
            c = r[pacing]
            codec_table.add_row(r["payload"], "500 Hz" if pacing == "paced" else "back to back",
                                f"{c['typed_encode_us']:.1f}", f"{c['typed_decode_us']:.1f}", f"{c['typed_us']:.1f}",
                                f"{c['raw_us']:.1f}", f"{c['typed_minus_raw_us']:.1f}", f"{c['ratio']:.0f}")
    console.print(codec_table)
    stage_table = Table(title="where a typed message's time goes: CPU µs per step (median), 500 Hz")
    stage_table.add_column("step")
    for r in stage_rows:
        stage_table.add_column(r["payload"])
    for name, what in (*bench.STAGES.items(), ("typed", "all of the above"), ("raw", "the raw peer's whole work")):
        stage_table.add_row(f"{name}: {what}", *(f"{r[name + '_us']:.1f}" for r in stage_rows))
    console.print(stage_table)


def _bench_work_dir(work_dir: Path | None, bench: str) -> Path:
    """Where a benchmark's manifests and logs go: ``work_dir``, or a new folder under .chorus/bench."""
    work_dir = work_dir or Path(".chorus") / "bench" / f"{bench}-{time.strftime('%Y%m%d-%H%M%S')}"
    work_dir.mkdir(parents=True, exist_ok=True)
    return work_dir


def _run_stack_bench(run: Callable[[Callable[[str], None]], T]) -> T:
    """A benchmark that starts a stack of its own, its progress on stderr: a manifest it cannot run is a
    usage error (2), a stack that does not do what it measures a failure (1)."""
    try:
        return run(lambda line: err.print(line, highlight=False))
    except ConfigError as error:
        fail(str(error))
    except KeyError as error:
        fail(error.args[0])
    except (RuntimeError, EndpointInUse) as error:
        fail(str(error), code=1)


def bench_restart(
    manifest: Annotated[Path, typer.Argument(help="a manifest of one host: its services are killed in turn")] = RESTART_BENCH_MANIFEST,
    repeats: Annotated[int, typer.Option(min=1, max=100, help="kills of each service per run")] = 3,
    only: Annotated[Optional[str], typer.Option(help="comma-separated names of the services to kill")] = None,
    timeout: Annotated[float, typer.Option(min=1.0, help="seconds a service may take to be live again")] = 180.0,
    stable_after: Annotated[float, typer.Option(
        min=0.0, help="seconds a service runs before its kill: the supervisor's measure of a stable service, whose "
        "restart is then immediate")] = 10.0,
    work_dir: Annotated[Optional[Path], typer.Option(help="where the runs' manifests and logs go")] = None,
    json_output: JsonOption = False,
) -> None:
    """Seconds from kill -9 to live again (its first sample on the bus) per service, restarted cold and by its
    warm standby in the same run, with the ratio and the standby's memory; on a router of its own, on a free port."""
    from services import bench_restart as bench

    work_dir = _bench_work_dir(work_dir, "restart")
    load_before = os.getloadavg()
    restarts = _run_stack_bench(lambda report: bench.run_restart_bench(
        manifest, repeats, only.split(",") if only else None, timeout, work_dir, stable_after, report=report))
    rows = bench.restart_rows(restarts)
    load = {"before": load_before, "after": os.getloadavg(), "cpus": os.cpu_count()}
    if json_output:
        print(json.dumps({"rows": rows, "restarts": [vars(r) for r in restarts], "load": load}))
        return

    def seconds(row: dict, mode: str) -> str:
        if row[f"{mode}_median_s"] is None:
            return "-"
        return f"{row[f'{mode}_median_s']:.2f} ({row[f'{mode}_max_s']:.2f})"

    table = Table(title=f"{manifest.name}: kill -9 to live again, median (worst) of {repeats}; load average "
                        f"{load_before[0]:.1f} before, {load['after'][0]:.1f} after, {load['cpus']} CPUs")
    for column in ("service", "kind", "live on", "cold s", "warm standby s", "cold / warm", "standby MiB RSS / own"):
        table.add_column(column)
    for r in rows:
        memory = "-" if r["standby_rss_mib"] is None else f"{r['standby_rss_mib']:.0f} / {r['standby_uss_mib']:.0f}"
        table.add_row(r["service"], r["kind"], r["live_on"], seconds(r, "cold"), seconds(r, "warm"),
                      f"{r['ratio']:.1f}" if r["ratio"] is not None else "-", memory)
    console.print(table)
    console.print(f"logs in {work_dir}", highlight=False)


def bench_watchdog(
    manifest: Annotated[Path, typer.Argument(help="a manifest of one host with a wbc and a teleop source")] = WATCHDOG_BENCH_MANIFEST,
    duration: Annotated[float, typer.Option(min=1.0, help="seconds each mode runs loaded, once the controller follows")] = 180.0,
    load: Annotated[int, typer.Option(min=0, max=64, help="busy processes beside the stack, at this command's niceness")] = 2,
    timeout: Annotated[float, typer.Option(min=1.0, help="seconds the stack may take to start")] = 300.0,
    work_dir: Annotated[Optional[Path], typer.Option(help="where the runs' manifests and logs go")] = None,
    json_output: JsonOption = False,
) -> None:
    """False trips of the controller's 200 ms command watchdog beside busy processes, with every service at
    normal priority and at the priorities of their kinds (or manifest), in the same run."""
    from services import bench_watchdog as bench

    work_dir = _bench_work_dir(work_dir, "watchdog")
    load_before = os.getloadavg()
    runs = _run_stack_bench(lambda report: bench.run_watchdog_bench(manifest, duration, load, timeout, work_dir,
                                                                    report=report))
    if json_output:
        print(json.dumps({"runs": [{**vars(r), "trips_per_10_min": r.trips_per_10_min} for r in runs],
                          "load": {"before": load_before, "cpus": os.cpu_count(), "busy_processes": load}}))
        return
    table = Table(title=f"{manifest.name}: 200 ms command watchdog with {load} busy processes on {os.cpu_count()} "
                        f"CPUs; load average {load_before[0]:.1f} before")
    for column in ("priorities", "niceness", "s", "trips", "trips / 10 min", "state trips", "teleop Hz",
                   "wbc missed ticks", "wbc lateness p99 ms", "load avg"):
        table.add_column(column)
    for r in runs:
        table.add_row(r.mode, ", ".join(f"{name} {n}" for name, n in r.niceness.items()), f"{r.seconds:.0f}",
                      str(r.watchdog_trips), f"{r.trips_per_10_min:.1f}", str(r.state_watchdog_trips),
                      f"{r.teleop_hz:.1f}", str(r.missed_ticks), f"{r.period_error_p99_us / 1000:.1f}",
                      f"{r.load_average:.1f}")
    console.print(table)
    console.print(f"logs in {work_dir}", highlight=False)


def bench_trace(
    manifest: Annotated[Path, typer.Argument(help="a manifest of one host in which a policy drives the robot")] = POLICY_MANIFEST,
    warmup: Annotated[float, typer.Option(min=0.0, help="seconds after a policy first drives the robot before "
                                                        "measuring")] = 20.0,
    duration: Annotated[float, typer.Option(min=1.0, help="seconds measured")] = 20.0,
    timeout: Annotated[float, typer.Option(min=1.0, help="seconds the stack may take until a policy drives")] = 300.0,
    work_dir: Annotated[Optional[Path], typer.Option(help="where the run's manifest and logs go")] = None,
    json_output: JsonOption = False,
) -> None:
    """Latency from capture to joint targets applied, hop by hop (chorus trace), in a real-time stack started
    here with the shipped policy driving it; on a router of its own, on a free port."""
    from services import bench_trace as bench

    work_dir = _bench_work_dir(work_dir, "trace")
    result = _run_stack_bench(lambda report: bench.run_trace_bench(manifest, warmup, duration, timeout, work_dir,
                                                                   report=report))
    if json_output:
        print(json.dumps({"rows": result.rows, "states": result.states, "traces": result.traces,
                          "load": result.load}))
        return
    load = result.load
    print_trace(result.rows, f"{manifest.name}: {result.states} robot states over {duration:g}s "
                             f"({result.traces} with a policy's targets); load average {load['before'][0]:.1f} "
                             f"before, {load['after'][0]:.1f} after, {load['cpus']} CPUs")
    console.print(f"logs in {work_dir}", highlight=False)


def bench_oversize(
    size_mb: Annotated[float, typer.Option("--size-mb", min=1.0, max=1024.0, help="size of each message")] = 50.0,
    count: Annotated[int, typer.Option(min=1, max=100, help="messages sent, half a second apart")] = 3,
    quiet: Annotated[float, typer.Option(min=1.0, help="seconds undisturbed before them, and measured after")] = 5.0,
    work_dir: Annotated[Optional[Path], typer.Option(help="where the run's manifest and logs go")] = None,
    json_output: JsonOption = False,
) -> None:
    """A running simulator's state stream (arrival gaps) and memory while huge messages arrive on its input,
    against the same simulator undisturbed, in the same run; and how it counted them."""
    from services import bench_oversize as bench

    work_dir = _bench_work_dir(work_dir, "oversize")
    phases, rejected = _run_stack_bench(lambda report: bench.run_oversize_bench(size_mb, count, quiet, work_dir,
                                                                                report=report))
    if json_output:
        print(json.dumps({"phases": [vars(p) for p in phases], "rejected": rejected, "cpus": os.cpu_count(),
                          "load": os.getloadavg()}))
        return
    table = Table(title=f"the simulator's 100 Hz state while {count} messages of {size_mb:g} MB arrive on its "
                        f"joint-target input; load average {os.getloadavg()[0]:.1f}, {os.cpu_count()} CPUs")
    for column in ("phase", "s", "states", "gap p50 ms", "gap p99 ms", "gap max ms", "× undisturbed max",
                   "RSS MiB at start", "RSS MiB peak"):
        table.add_column(column)
    quiet_max = phases[0].gap_max_ms
    for p in phases:
        table.add_row(p.name, f"{p.seconds:.1f}", str(p.states), f"{p.gap_p50_ms:.1f}", f"{p.gap_p99_ms:.1f}",
                      f"{p.gap_max_ms:.1f}", f"{p.gap_max_ms / quiet_max:.2f}" if quiet_max else "-",
                      f"{p.rss_mib_start:.0f}", f"{p.rss_mib_peak:.0f}")
    console.print(table)
    console.print(f"rejected on the joint-target input: {rejected or 'none'}; logs in {work_dir}", highlight=False)


def register(app: typer.Typer, bench_app: typer.Typer) -> None:
    app.command()(up)
    app.command()(agent)
    app.command()(logs)
    app.command()(router)
    app.command("list")(list_services)
    app.command()(info)
    app.command()(swap)
    app.command()(echo)
    app.command()(hz)
    app.command()(trace)
    app.command()(certs)
    bench_app.command("bus")(bench_bus)
    bench_app.command("restart")(bench_restart)
    bench_app.command("watchdog")(bench_watchdog)
    bench_app.command("trace")(bench_trace)
    bench_app.command("oversize")(bench_oversize)
