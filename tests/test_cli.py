"""The chorus CLI against real processes: `chorus up` supervising services, and the reading verbs."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
import yaml

from tests.conftest import ROOT, chorus, free_port, wait_for, write_manifest

pytestmark = pytest.mark.integration

SERVICES = [
    {"name": "signal", "kind": "signal_generator", "rates": {"loop": 100}},
    {"name": "monitor", "kind": "stream_monitor", "params": {"topic": "state"}},
]


def _default_sigint() -> None:
    # A suite started in the background (`make test &`) runs with SIGINT ignored, and a child inherits
    # that: Python then never raises KeyboardInterrupt, and the SIGINT these tests send would be lost.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_up(manifest, *args: str) -> subprocess.Popen:
    """`chorus up`, as from a terminal, with its output in ``up.out`` beside the manifest (a pipe read
    only at the end could fill and block it)."""
    with open(Path(manifest).with_name("up.out"), "w") as out:
        return subprocess.Popen([sys.executable, "-m", "cli", "up", str(manifest), "--no-table", *args],
                                stdout=out, stderr=subprocess.STDOUT, text=True, cwd=ROOT, preexec_fn=_default_sigint)


def listed(endpoint: str) -> list[dict]:
    """The live services, or [] while `chorus up` has no router yet."""
    result = chorus("list", "--connect", endpoint, "--json")
    if result.returncode != 0:
        assert "cannot reach a Zenoh router" in result.stderr, result.stderr
        return []
    return json.loads(result.stdout)


def running_services(endpoint: str, count: int) -> list[dict]:
    def ready() -> list[dict] | None:
        rows = listed(endpoint)
        return rows if len(rows) == count and all(r["loop_hz"] for r in rows) else None

    return wait_for(ready, 30, interval=0.5, what=f"{count} services in chorus list")


@pytest.fixture
def stack(tmp_path, endpoint):
    manifest = write_manifest(tmp_path / "stack.yaml", endpoint, SERVICES)
    up = start_up(manifest, "--log-dir", str(tmp_path / "logs"))
    try:
        yield up, endpoint, tmp_path
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()


def test_up_list_info_echo_hz_and_clean_shutdown(stack):
    up, endpoint, tmp_path = stack
    rows = running_services(endpoint, 2)
    by_name = {r["name"]: r for r in rows}
    assert by_name["signal"]["kind"] == "signal_generator" and by_name["signal"]["host"] == "local"
    assert by_name["signal"]["version"] == "0.1.0" and len(by_name["signal"]["schema_hash"]) == 12
    children = {c.pid for c in psutil.Process(up.pid).children(recursive=True)}
    assert {r["pid"] for r in rows} <= children

    info = json.loads(chorus("info", "signal", "--connect", endpoint, "--json").stdout)
    assert info["info"]["kind"] == "signal_generator" and info["config"]["config"]["rates"] == {"loop": 100.0}
    assert info["stats"]["loop"]["target_hz"] == 100.0 and info["stats"]["published"]["chorus/sim0/state"] > 0

    echo = chorus("echo", "state", "--count", "2", "--connect", endpoint, "--json")
    assert echo.returncode == 0, echo.stderr
    records = [json.loads(line) for line in echo.stdout.splitlines()]
    assert len(records) == 2 and all(r["type"] == "RobotState" for r in records)
    assert records[0]["message"]["position"]["array"] == "float64[44]"
    assert records[1]["message"]["header"]["seq"] > records[0]["message"]["header"]["seq"]

    wildcard = chorus("echo", "chorus/sim0/**", "--count", "1", "--connect", endpoint)
    assert wildcard.returncode == 0 and "RobotState" in wildcard.stdout

    [rate] = json.loads(chorus("hz", "state", "--duration", "2", "--connect", endpoint, "--json").stdout)
    assert rate["key"] == "chorus/sim0/state" and rate["count"] > 10 and rate["sequence_gaps"] == 0
    assert rate["undecodable"] == 0 and rate["size_mean_bytes"] > 1000

    # A manifest names the routers instead of --connect: the first it can reach serves (here the second,
    # behind a host whose router is down), and one that reaches nothing says where it looked.
    unreachable = f"tcp/127.0.0.1:{free_port()}"
    hosts = {"robot": {"zenoh": {"listen": [unreachable]}}, "workstation": {"zenoh": {"listen": [endpoint]}}}
    both = tmp_path / "both.yaml"
    both.write_text(yaml.safe_dump({"robot": "sim0", "hosts": hosts, "services": []}))
    through = json.loads(chorus("list", "--manifest", str(both), "--json").stdout)
    assert sorted(r["name"] for r in through) == ["monitor", "signal"]
    nowhere = tmp_path / "nowhere.yaml"
    nowhere.write_text(yaml.safe_dump({"robot": "sim0", "hosts": {"robot": hosts["robot"]}, "services": []}))
    lost = chorus("list", "--manifest", str(nowhere))
    assert lost.returncode != 0 and f"cannot reach a Zenoh router at {unreachable}" in lost.stderr
    assert chorus("info", "signal", "--json", env={"CHORUS_MANIFEST": str(both)}).returncode == 0

    monitor = json.loads(chorus("info", "local/monitor", "--connect", endpoint, "--json").stdout)
    assert monitor["stats"]["custom"]["stale"] is False and monitor["stats"]["received"]["chorus/sim0/state"] > 0

    pids = [r["pid"] for r in rows]
    up.send_signal(signal.SIGINT)
    up.wait(timeout=60)  # usually a second or two; the bound only keeps a hung shutdown from hanging the suite
    assert not any(psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE for pid in pids)
    assert "stopping services" in (tmp_path / "up.out").read_text()
    log = (tmp_path / "logs" / "signal.log").read_text()
    assert "service.started" in log and "service.stopped" in log


def test_a_killed_service_is_restarted_and_the_table_says_so(stack):
    up, endpoint, tmp_path = stack
    rows = running_services(endpoint, 2)
    victim = next(r for r in rows if r["name"] == "monitor")
    os.kill(victim["pid"], signal.SIGKILL)
    again = wait_for(lambda: next((r for r in listed(endpoint) if r["name"] == "monitor" and r["pid"] != victim["pid"]), None),
                     30, interval=0.5, what="the restarted monitor")
    assert psutil.Process(again["pid"]).ppid() == up.pid
    up.send_signal(signal.SIGTERM)
    up.wait(timeout=60)
    out = (tmp_path / "up.out").read_text()
    assert "monitor exited with code -9" in out and "monitor restarted (restart 1) cold" in out


def test_with_standby_a_killed_service_is_taken_over_by_its_standby_and_the_table_says_so(tmp_path, endpoint,
                                                                                          monkeypatch):
    monkeypatch.setenv("COLUMNS", "250")  # the final table whole, not cut to a default width
    manifest = write_manifest(tmp_path / "stack.yaml", endpoint, SERVICES[:1])
    up = start_up(manifest, "--standby", "--log-dir", str(tmp_path / "logs"))
    try:
        [victim] = running_services(endpoint, 1)

        def standby() -> psutil.Process | None:
            waiting = [c for c in psutil.Process(up.pid).children() if c.pid != victim["pid"] and "--standby" in c.cmdline()]
            return waiting[0] if waiting and "service.standby" in (tmp_path / "logs" / "signal.log").read_text() else None

        waiting = wait_for(standby, 30, interval=0.2, what="the signal's standby")
        os.kill(victim["pid"], signal.SIGKILL)
        wait_for(lambda: [r for r in listed(endpoint) if r["pid"] == waiting.pid], 30, interval=0.2,
                 what="the standby to take over")
    finally:
        up.send_signal(signal.SIGTERM)
        up.wait(timeout=60)
    out = (tmp_path / "up.out").read_text()
    assert f"signal restarted (restart 1) by its warm standby, pid {waiting.pid}" in out
    final = out[out.index("final status"):]
    assert "1 (1 warm)" in final  # restarts, of which its standby took over


def test_services_stop_when_their_supervisor_is_killed(stack):
    up, endpoint, _ = stack
    pids = [r["pid"] for r in running_services(endpoint, 2)]
    up.kill()
    up.wait()
    wait_for(lambda: not any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE for p in pids),
             10, what="orphaned services to stop")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_services_still_importing_die_with_their_supervisor(tmp_path, endpoint):
    # The simulator imports MuJoCo and the controller pinocchio: a second on an idle machine, tens of
    # seconds on a loaded one, all before a service could watch its parent; the kernel's parent-death
    # signal ends them meanwhile.
    manifest = write_manifest(tmp_path / "slow.yaml", endpoint, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": []}},
        {"name": "wbc", "kind": "wbc"}])
    up = start_up(manifest, "--log-dir", str(tmp_path / "logs"))

    def runners() -> list[psutil.Process] | None:
        children = psutil.Process(up.pid).children()
        return children if len(children) == 2 and all("services.runner" in c.cmdline() for c in children) else None

    def alive(processes: list[psutil.Process]) -> list[psutil.Process]:
        return [p for p in processes if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]

    children: list[psutil.Process] = []
    try:
        children = wait_for(runners, 30, interval=0.01, what="chorus up to start its services")
        up.kill()
        up.wait()
        wait_for(lambda: not alive(children), 5, interval=0.05, what="the starting services to die")
        for name in ("sim", "wbc"):
            assert "service.started" not in (tmp_path / "logs" / f"{name}.log").read_text()
    finally:
        up.kill()
        up.wait()
        for process in alive(children):
            process.kill()


def test_only_starts_the_named_services(tmp_path, endpoint):
    manifest = write_manifest(tmp_path / "m.yaml", endpoint, SERVICES)
    up = start_up(manifest, "--only", "signal", "--duration", "4")
    try:
        rows = running_services(endpoint, 1)
        assert rows[0]["name"] == "signal"
    finally:
        up.wait(timeout=20)
    assert up.returncode == 0


def test_bad_input_gets_clear_errors(tmp_path, endpoint):
    bad = write_manifest(tmp_path / "bad.yaml", endpoint, [{"name": "x", "kind": "warp_drive"}])
    result = chorus("up", str(bad), "--no-table")
    assert result.returncode == 2
    assert "bad.yaml: services[0].kind: unknown kind 'warp_drive'" in " ".join(result.stderr.split())
    good = write_manifest(tmp_path / "good.yaml", endpoint, SERVICES)
    result = chorus("up", str(good), "--only", "ghost", "--no-table")
    assert result.returncode == 2 and "ghost" in result.stderr
    result = chorus("list", "--connect", "nonsense")
    assert result.returncode == 2 and "cannot reach a Zenoh router at nonsense" in " ".join(result.stderr.split())
    assert chorus("echo").returncode == 2  # missing KEY: typer's usage error


def test_info_for_an_absent_service_fails_with_a_pointer(router):
    result = chorus("info", "nobody", "--connect", router, "--timeout", "0.5")
    assert result.returncode == 1 and "chorus list" in result.stderr
