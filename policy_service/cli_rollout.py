"""``chorus policy deploy / rollback / versions``: a new policy version started on a host through its agent,
warmed up, optionally compared with the active policy, and switched to (blended by the controller); the
switch undone; the running versions listed. The decisions are ``policy_service.rollout``'s."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.table import Table

from services.cli_common import ConnectOption, JsonOption, ManifestOption, console, fail, router_endpoints, tool_bus
from services.manifest import DEFAULT_ROUTER_ENDPOINT

WbcOption = Annotated[str, typer.Option("--wbc", help="the whole-body controller: NAME or HOST/NAME")]
HistoryOption = Annotated[Optional[Path], typer.Option(
    help="the roll-out history file (default: .chorus/rollouts/ROBOT.json)")]


def _header() -> Any:
    from schemas.messages import SCHEMA_VERSION, Header

    return Header(seq=0, stamp_ns=time.time_ns(), producer="chorus-cli", schema_version=SCHEMA_VERSION)


def _stats(bus: Any, host: str, name: str) -> Any:
    from schemas.service_info import ServiceStats
    from schemas.topics import service_query

    replies = [m for _, m in bus.query(service_query(host, name, "stats"), 1.0) if isinstance(m, ServiceStats)]
    return replies[0] if replies else None


def _controller(bus: Any, wbc: str, endpoints: list[str]) -> tuple[str, str, str]:
    """(host, name, active source) of the controller."""
    from schemas.service_info import ServiceStats
    from schemas.topics import service_query

    host, _, name = wbc.rpartition("/")
    replies = [(k, m) for k, m in bus.query(service_query(host or "*", name, "stats"), 1.0) if isinstance(m, ServiceStats)]
    if not replies:
        fail(f"no controller {wbc!r} answered through {', '.join(endpoints)} (see `chorus list`)", code=1)
    key, stats = replies[0]
    return key.split("/")[2], name, str(stats.custom.get("active_source"))


def _switch(bus: Any, wbc_host: str, wbc_name: str, source: str) -> Any:
    from schemas.messages import SourceState, SwitchSource
    from schemas.topics import service_query

    replies = bus.request(service_query(wbc_host, wbc_name, "source"), SwitchSource(header=_header(), source=source), 5.0)
    states = [m for _, m in replies if isinstance(m, SourceState)]
    if not states:
        fail(f"the controller {wbc_host}/{wbc_name} did not answer the switch to {source}", code=1)
    return states[0]


def _history(history: Path | None, robot: str) -> Any:
    from policy_service.rollout import RolloutHistory

    try:
        return RolloutHistory(history or Path(".chorus") / "rollouts" / f"{robot}.json")
    except ValueError as error:
        fail(str(error))


def _load(manifest: Path | None) -> Any:
    from schemas.config_files import ConfigError
    from services.manifest import load_manifest

    if manifest is None:
        fail("--manifest (or CHORUS_MANIFEST) is needed: the deployment whose hosts run the versions")
    try:
        return load_manifest(manifest)
    except ConfigError as error:
        fail(str(error).replace("\n", "; "))


def _log_end(bus: Any, host: str, service: str) -> str:
    """The last line of a service's log, for an error message."""
    from schemas.agent import LogRequest
    from services.agent_bus import AgentError, ask_agent

    try:
        chunk = ask_agent(bus, host, "logs", LogRequest(header=_header(), service=service, max_bytes=4096), 2.0)
    except AgentError:
        return "(its log is out of reach)"
    lines = [line for line in chunk.text.splitlines() if line.strip()]
    return lines[-1][:300] if lines else "(its log is empty)"


def _stop(bus: Any, host: str, service: str) -> None:
    from schemas.agent import StopServices
    from services.agent_bus import AgentError, ask_agent

    try:
        ask_agent(bus, host, "stop", StopServices(header=_header(), services=[service]))
    except AgentError:
        pass  # gone already, with its agent


def deploy(
    run: Annotated[Path, typer.Argument(help="the run directory (or exported policy) of the new version, at the same "
                                             "path on the host that runs it")],
    as_: Annotated[str, typer.Option("--as", help="NAME@VERSION of the new version on the bus, e.g. choice@v2")],
    host: Annotated[Optional[str], typer.Option(help="the host that runs it (default: the active policy's)")] = None,
    shadow_first: Annotated[float, typer.Option(min=0.0, help="seconds beside the active policy before the switch, "
                                                              "printing its distance to it")] = 0.0,
    warmup_timeout: Annotated[float, typer.Option(min=1.0, help="seconds to wait for its first inference on fresh "
                                                                "inputs")] = 300.0,
    wbc: WbcOption = "wbc", manifest: ManifestOption = None, connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT,
    history: HistoryOption = None,
) -> None:
    """Start a new policy version on a host, wait until it has warmed up, then switch the robot to it (blended).

    Refused before it starts when it was trained for another robot spec, when the host's message schemas differ,
    or when the version already runs. The previous version keeps running, for `chorus policy rollback`."""
    from policy_service.checkpoint import CheckpointError, read_policy_meta
    from policy_service.rollout import deploy_entry, manifest_with, parse_version, spec_refusal, warmed_up
    from schemas.agent import StartServices
    from schemas.service_info import schema_hash
    from services.agent_bus import AgentError, ask_agent
    from services.cli import live_services
    from services.manifest import ServiceEntry, validate_service_settings
    from wbc_service.mux import policy_source

    try:
        name, version = parse_version(as_)
    except ValueError as error:
        fail(f"--as {error}")
    loaded = _load(manifest)
    try:
        meta = read_policy_meta(run)
    except CheckpointError as error:
        fail(str(error))
    refusal = spec_refusal(meta, loaded.spec, run)
    if refusal is not None:
        fail(f"refused {as_}: {refusal}")
    source = policy_source(name, version)
    endpoints = router_endpoints(connect, manifest)
    with tool_bus(endpoints) as bus:
        services = live_services(bus, 1.0)
        wbc_host, wbc_name, active = _controller(bus, wbc, endpoints)
        controller = next((s for s in services if s["host"] == wbc_host and s["name"] == wbc_name), None)
        if controller is None:
            fail(f"the controller {wbc_host}/{wbc_name} answers but has no liveliness token: is it stopping?", code=1)
        if controller["schema_hash"] != schema_hash():
            fail(f"refused {as_}: the controller speaks message schemas {controller['schema_hash']}, this machine "
                 f"{schema_hash()}: run the same Chorus version on both")
        versions = {(s["host"], s["name"]): _stats(bus, s["host"], s["name"]) for s in services if s["kind"] == "policy"}
        for (running_host, running_name), stats in versions.items():
            if stats is not None and (stats.custom.get("policy"), stats.custom.get("version")) == (name, version):
                fail(f"refused {as_}: it already runs on {running_host} ({running_name})")
        active_host = next((h for (h, _), st in versions.items() if st is not None and
                            policy_source(str(st.custom.get("policy")), str(st.custom.get("version"))) == active), None)
        target = host or active_host
        if target is None:
            fail(f"give --host: the active source {active} runs on no policy service to take the host of")
        if target not in loaded.hosts:
            fail(f"--host {target!r}: no such host in {manifest}; hosts are {', '.join(loaded.hosts)}")
        compare_with = active.removeprefix("policy:") if active.startswith("policy:") else None
        entry = deploy_entry(run, name, version, target, compare_with)
        problems = validate_service_settings(ServiceEntry.model_validate(entry), len(loaded.services), loaded.timing)
        if problems:
            fail(f"refused {as_}: " + "; ".join(f"{where}: {what}" for where, what in problems))
        text = manifest_with(loaded.path, entry)
        request = StartServices(header=_header(), manifest=text, robot_spec_hash=loaded.spec.hash,
                                schema_hash=schema_hash(), services=[entry["name"]])
        try:
            reply = ask_agent(bus, target, "start", request, timeout=30.0)
        except AgentError as error:
            fail(str(error), code=1)
        if reply.refused is not None:
            fail(f"{target} refused {as_}: {reply.refused}", code=1)
        console.print(f"started {as_} on {target} ({entry['name']}); waiting for its first inference on fresh inputs…",
                      highlight=False)
        deadline = time.monotonic() + warmup_timeout
        while True:
            stats = _stats(bus, target, entry["name"])
            if stats is not None and warmed_up(stats.custom):
                break
            status = ask_agent(bus, target, "status", timeout=2.0)
            state = next((s for s in status.services if s.name == entry["name"]), None)
            if state is None or state.state in ("failed", "exited", "stopped") or state.restarts:
                ended = _log_end(bus, target, entry["name"])
                _stop(bus, target, entry["name"])
                fail(f"{as_} on {target} exited before warming up; its log ends: {ended}", code=1)
            if time.monotonic() > deadline:
                _stop(bus, target, entry["name"])
                fail(f"{as_} on {target} made no inference on fresh inputs within {warmup_timeout:g}s; stopped it", code=1)
            time.sleep(0.5)
        console.print(f"{as_} warmed up: inference {stats.custom.get('inference_ms_mean', 0.0):.1f} ms", highlight=False)
        if shadow_first > 0 and compare_with is not None:
            time.sleep(shadow_first)
            custom = _stats(bus, target, entry["name"]).custom
            console.print(f"beside {compare_with} for {shadow_first:g}s: {custom.get('compared', 0)} comparisons, "
                          f"action RMSE {custom.get('action_rmse_rad', -1.0):.4f} rad, largest difference "
                          f"{custom.get('action_max_abs_rad', 0.0):.4f} rad", highlight=False)
        elif shadow_first > 0:
            console.print(f"no active policy to compare with ({active} drives): switching", highlight=False)
        state = _switch(bus, wbc_host, wbc_name, source)
        if state.refused is not None:
            _stop(bus, target, entry["name"])
            fail(f"{wbc_host}/{wbc_name}: refused {source}, still on {state.active}: {state.refused}", code=1)
    _history(history, loaded.robot).record(previous=state.previous, deployed=source, host=target, service=entry["name"])
    console.print(f"{wbc_host}/{wbc_name}: switched to {source} (was {state.previous}); `chorus policy rollback` "
                  f"returns to {state.previous}", highlight=False)


def rollback(
    keep: Annotated[bool, typer.Option("--keep", help="leave the rolled-back version running")] = False,
    wbc: WbcOption = "wbc", manifest: ManifestOption = None, connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT,
    history: HistoryOption = None,
) -> None:
    """Switch the robot back to the version before the last `chorus policy deploy` (blended), and stop that one."""
    from policy_service.rollout import rollback_refusal

    loaded = _load(manifest)
    rollouts = _history(history, loaded.robot)
    rollout = rollouts.last()
    endpoints = router_endpoints(connect, manifest)
    with tool_bus(endpoints) as bus:
        wbc_host, wbc_name, active = _controller(bus, wbc, endpoints)
        refusal = rollback_refusal(rollout, active)
        if refusal is not None:
            fail(f"nothing rolled back: {refusal}", code=1)
        state = _switch(bus, wbc_host, wbc_name, rollout.previous)
        if state.refused is not None:
            fail(f"{wbc_host}/{wbc_name}: refused {rollout.previous}, still on {state.active}: {state.refused}", code=1)
        rollouts.rolled_back(rollout)
        stopped = ""
        if not keep:
            _stop(bus, rollout.host, rollout.service)
            stopped = f"; stopped {rollout.deployed} on {rollout.host}"
    console.print(f"{wbc_host}/{wbc_name}: back on {rollout.previous} (was {rollout.deployed}){stopped}", highlight=False)


def versions(
    wbc: WbcOption = "wbc", manifest: ManifestOption = None, connect: ConnectOption = DEFAULT_ROUTER_ENDPOINT,
    json_output: JsonOption = False,
) -> None:
    """The running policy versions: host, service, checkpoint hash, which one drives, inference time, and the
    distance of each one's actions to the version it was compared with when deployed."""
    from wbc_service.mux import policy_source
    from services.cli import live_services

    endpoints = router_endpoints(connect, manifest)
    with tool_bus(endpoints) as bus:
        services = [s for s in live_services(bus, 1.0) if s["kind"] == "policy"]
        _, _, active = _controller(bus, wbc, endpoints)
        rows = []
        for service in services:
            custom = getattr(_stats(bus, service["host"], service["name"]), "custom", {})
            source = policy_source(str(custom.get("policy", "?")), service["version"])
            rows.append({"version": source.removeprefix("policy:"), "host": service["host"], "service": service["name"],
                         "checkpoint_hash": custom.get("checkpoint_hash"), "active": source == active,
                         "shadow": custom.get("shadow"), "inference_ms_mean": custom.get("inference_ms_mean"),
                         "compare_with": custom.get("compare_with"), "action_rmse_rad": custom.get("action_rmse_rad")})
    if json_output:
        print(json.dumps(rows))
        return
    if not rows:
        console.print(f"no policy service runs (through {', '.join(endpoints)})", highlight=False)
        return
    table = Table(title=f"policy versions; the controller runs {active}")
    for column in ("version", "host", "service", "checkpoint", "drives", "inference ms", "action RMSE (rad) to"):
        table.add_column(column)
    for r in rows:
        rmse = r["action_rmse_rad"]
        table.add_row(r["version"], r["host"], r["service"], r["checkpoint_hash"] or "?", "yes" if r["active"] else "",
                      f"{r['inference_ms_mean']:.1f}" if r["inference_ms_mean"] is not None else "-",
                      f"{rmse:.4f} to {r['compare_with']}" if rmse is not None and rmse >= 0 else "-")
    console.print(table)


def register(policy_app: typer.Typer) -> None:
    policy_app.command("deploy")(deploy)
    policy_app.command("rollback")(rollback)
    policy_app.command("versions")(versions)
