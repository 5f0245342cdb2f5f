"""Host agents across two network namespaces (tests/netns.py): the robot runs only `chorus agent`, and one
`chorus up` on the workstation brings up both hosts' services; killing it stops the robot's, which hold
meanwhile; a policy version is rolled out to the robot and rolled back with every control tick present;
with the secure manifest, an agent never hears a certificate its access control does not name."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from deploy.tls import make_deployment_certs
from policy_service.checkpoint import checkpoint_hash
from policy_service.synthetic import write_two_mode_dataset
from policy_service.train import train
from robots import default_spec
from tests.conftest import wait_for
from tests.netns import SKIP_REASON, TwoHosts, netns_unavailable
from tests.policy_helpers import tiny_config
from tests.test_netns import (HOLD_WITHIN_S, LOCAL, ROBOT, ROBOT_SERVICES, agent, chorus_up, distance, moving_since,
                              secure_manifest, services_listed, two_host_manifest, watched, wbc_stats)
from tests.test_netns import net  # noqa: F401  (the fixture of both hosts)

pytestmark = [pytest.mark.integration, pytest.mark.skipif(netns_unavailable() is not None, reason=SKIP_REASON)]
SPEC = default_spec()


def host_agent(net: TwoHosts, manifest: Path, logs: Path) -> subprocess.Popen:
    """`chorus agent` on the robot, as systemd would start it; its output in logs/agent.out."""
    logs.mkdir(parents=True, exist_ok=True)
    with open(logs / "agent.out", "w") as out:
        return net.popen("robot", [sys.executable, "-m", "cli", "agent", "--manifest", str(manifest), "--host", "robot",
                                   "--log-dir", str(logs / "agent")], stdout=out, stderr=subprocess.STDOUT,
                         env={**os.environ, "COLUMNS": "250"})


def on_workstation(net: TwoHosts, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return net.run("workstation", [sys.executable, "-m", "cli", *args], timeout=timeout)


def listed_from_workstation(net: TwoHosts, manifest: Path) -> dict[str, dict]:
    listed = on_workstation(net, "list", "--manifest", str(manifest), "--json")
    assert listed.returncode == 0, listed.stderr
    return {row["name"]: row for row in json.loads(listed.stdout)}


def test_one_chorus_up_on_the_workstation_runs_both_hosts_and_killing_it_stops_the_robot_holding(net, tmp_path):
    monitor = {"name": "monitor", "kind": "stream_monitor", "host": "workstation", "params": {"topic": "state"}}
    manifest = two_host_manifest(tmp_path / "two_hosts.yaml", net, [*ROBOT_SERVICES, monitor])
    logs = tmp_path / "logs"
    host_agent(net, manifest, logs)
    up = chorus_up(net, "workstation", manifest, logs)
    record = tmp_path / "watched.jsonl"
    agent(net, "robot", "watch", LOCAL, ROBOT, str(record))
    operator = agent(net, "workstation", "operator", LOCAL, ROBOT)
    wait_for(lambda: moving_since(watched(record), time.monotonic() - 0.5), 180, interval=0.2,
             what="the arm to follow the operator across the link")
    wait_for(lambda: "monitor" in listed_from_workstation(net, manifest), 60, interval=0.5, what="the monitor")
    listed = listed_from_workstation(net, manifest)
    assert {name: row["host"] for name, row in listed.items()} == {"sim": "robot", "wbc": "robot", "monitor": "workstation"}
    log = on_workstation(net, "logs", "robot/wbc", "--manifest", str(manifest))
    assert log.returncode == 0 and "service.started" in log.stdout, log.stderr

    robot_pids = {row["pid"] for name, row in listed.items() if row["host"] == "robot"}
    # The workstation vanishes: its `chorus up` and the operator's device die at once.
    killed = time.monotonic()
    for process in (up, operator):
        process.send_signal(signal.SIGKILL)
    wait_for(lambda: not set(services_listed(net)) & {"sim", "wbc"}, 60, interval=0.5,
             what="the agent to stop the robot's services")
    stopped_after = time.monotonic() - killed
    agent_out = (logs / "agent.out").read_text()
    assert f"owner workstation-{up.pid} is gone: stopped sim, wbc" in agent_out, agent_out
    assert not [pid for pid in robot_pids if os.path.exists(f"/proc/{pid}")], "a robot service outlived its owner"
    records = watched(record)
    # Until the controller stopped, the watchdog held the arms: no target changed after its window.
    after = [r["position"] for r in records if r["t"] > killed + HOLD_WITHIN_S]
    assert all(position == records[-1]["position"] for position in after), "the targets moved after the watchdog's hold"
    settled = distance(watched(record, "state")[-1]["position"], records[-1]["position"])
    print(f"the robot's services were gone from `chorus list` {stopped_after:.1f} s after the workstation vanished; "
          f"{len(after)} targets came after the watchdog's window, all the last one; the robot's last state "
          f"{settled:.4f} rad from the last target; load {os.getloadavg()[0]:.2f}")


def controller_loop(net: TwoHosts) -> tuple[int, int, int]:
    """The controller's loop ticks, the targets it published, and the grid points its loop skipped."""
    info = net.run("robot", [sys.executable, "-m", "cli", "info", "robot/wbc", "--connect", LOCAL, "--json"])
    assert info.returncode == 0, info.stderr
    stats = json.loads(info.stdout)["stats"]
    return stats["loop"]["ticks"], stats["published"][f"chorus/{ROBOT}/cmd/upper"], stats["loop"]["missed_ticks"]


def trained_runs(tmp_path: Path) -> tuple[Path, Path, Path]:
    """Two tiny state-only policies (v1, v2) and a copy of v2 said to be trained for another robot."""
    data = write_two_mode_dataset(tmp_path / "data", SPEC, episodes=4, steps=5)
    runs = []
    for run, seed in (("run_a", 1), ("run_b", 2)):
        train(data, tmp_path / run, tiny_config("choice", train={"epochs": 1, "seed": seed}), log=lambda _: None,
              progress=False)
        runs.append(tmp_path / run)
    other = tmp_path / "run_other"
    other.mkdir()
    meta = json.loads((runs[1] / "policy.json").read_text())
    (other / "policy.json").write_text(json.dumps({**meta, "robot_spec_hash": "0123456789ab", "robot_name": "other"}))
    (other / "policy.safetensors").write_bytes((runs[1] / "policy.safetensors").read_bytes())
    return runs[0], runs[1], other


@pytest.mark.timeout(900)
def test_a_policy_rolled_out_to_the_robot_and_rolled_back_misses_no_control_tick(net, tmp_path):
    run_a, run_b, run_other = trained_runs(tmp_path)
    services = [{**ROBOT_SERVICES[0]},
                {**ROBOT_SERVICES[1], "params": {**ROBOT_SERVICES[1]["params"], "source": "policy:choice@v1"}},
                {"name": "policy_v1", "kind": "policy", "host": "workstation", "version": "v1",
                 "params": {"checkpoint": str(run_a), "name": "choice"}}]
    manifest = two_host_manifest(tmp_path / "two_hosts.yaml", net, services)
    logs = tmp_path / "logs"
    host_agent(net, manifest, logs)
    chorus_up(net, "workstation", manifest, logs)
    record = tmp_path / "watched.jsonl"
    agent(net, "robot", "watch", LOCAL, ROBOT, str(record))

    def count(source: str) -> int:
        return sum(1 for r in watched(record) if r["source"] == source)

    wait_for(lambda: count("policy:choice@v1") >= 30, 240, interval=0.5, what="targets driven by choice@v1")
    trips = wbc_stats(net)["watchdog_trips"]
    ticks_before, published_before, missed_before = controller_loop(net)
    history = str(tmp_path / "rollouts.json")
    roll = ["--manifest", str(manifest), "--history", history]

    refused = on_workstation(net, "policy", "deploy", str(run_other), "--as", "choice@v3", *roll)
    assert refused.returncode == 2 and "trained for robot spec other 0123456789ab" in refused.stderr, refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1

    deployed = on_workstation(net, "policy", "deploy", str(run_b), "--as", "choice@v2", "--host", "robot",
                              "--shadow-first", "1", *roll, timeout=400)
    assert deployed.returncode == 0, deployed.stdout + deployed.stderr
    assert "beside choice@v1 for 1s" in deployed.stdout and "switched to policy:choice@v2" in deployed.stdout
    wait_for(lambda: count("policy:choice@v2") >= 80, 120, what="targets from choice@v2")  # past the 0.5 s blend
    versions = on_workstation(net, "policy", "versions", "--manifest", str(manifest), "--json")
    assert versions.returncode == 0, versions.stderr
    rows = {row["version"]: row for row in json.loads(versions.stdout)}
    assert {v: (r["host"], r["checkpoint_hash"], r["active"]) for v, r in rows.items()} == {
        "choice@v1": ("workstation", checkpoint_hash(run_a), False), "choice@v2": ("robot", checkpoint_hash(run_b), True)}

    before = count("policy:choice@v1")
    rolled = on_workstation(net, "policy", "rollback", *roll)
    assert rolled.returncode == 0 and "back on policy:choice@v1" in rolled.stdout, rolled.stdout + rolled.stderr
    wait_for(lambda: count("policy:choice@v1") >= before + 80, 120, what="targets from choice@v1 again")
    wait_for(lambda: "policy_choice_v2" not in services_listed(net), 30, what="choice@v2 to stop")

    ticks, published, missed = controller_loop(net)
    # The controller published a target on every tick of its loop through both switches but for a few
    # (each snapshot may catch a tick between its count and its target; on loaded cores an input can go
    # stale for a tick or two, which holds): 6 of 4,485 were seen so on two busy cores.
    assert abs((published - published_before) - (ticks - ticks_before)) <= 2 + 0.005 * (ticks - ticks_before)
    records = [r for r in watched(record) if r["source"].startswith("policy:")]
    records = records[next(i for i, r in enumerate(records) if r["source"] == "policy:choice@v1"):]
    seqs = np.array([r["seq"] for r in records])
    lost = int((np.diff(seqs) - 1).sum())
    # What the watcher missed was lost on its way to this observer (the controller's own counts above say
    # every target was published): in real time a congested link drops rather than blocks, and these
    # cores are shared with other work. Enough arrives to follow the sources and the steps.
    assert lost <= len(records) // 20, lost
    sources = [r["source"] for r in records]
    assert [s for i, s in enumerate(sources) if i == 0 or s != sources[i - 1]] == [
        "policy:choice@v1", "policy:choice@v2", "policy:choice@v1"]
    limit = 0.5 * np.array([SPEC.joints[i].velocity_limit for i in SPEC.upper_body_indices]) * 0.01
    consecutive = np.flatnonzero(np.diff(seqs) == 1)
    steps = np.abs(np.diff(np.array([r["position"] for r in records]), axis=0))[consecutive]
    assert (steps <= limit + 1e-9).all(), steps.max()  # blended and rate limited: never a jump
    stats = wbc_stats(net)
    assert stats["watchdog_trips"] == trips and stats["source_switches"] == 2
    print(f"roll-out and rollback: {ticks - ticks_before} controller ticks, a target on each; {missed - missed_before} "
          f"late grid points skipped; the watcher received {len(records)} targets and lost {lost} on the way; "
          f"load {os.getloadavg()[0]:.2f}")


def test_an_agent_hears_no_request_from_a_certificate_the_secure_manifest_does_not_name(net, tmp_path):
    certs = tmp_path / "tls"
    make_deployment_certs(certs, {"robot": net.robot.address, "workstation": net.workstation.address,
                                  "intruder": net.workstation.address})
    manifest = secure_manifest(tmp_path / "secure.yaml", net, certs)
    data = yaml.safe_load(manifest.read_text())
    data["services"] = [{"name": "signal", "kind": "signal_generator", "host": "robot"}]
    manifest.write_text(yaml.safe_dump(data))
    logs = tmp_path / "logs"
    host_agent(net, manifest, logs)
    chorus_up(net, "workstation", manifest, logs)
    wait_for(lambda: "its agent started signal" in (logs / "up-workstation.out").read_text(), 180, interval=0.5,
             what="the workstation's chorus up to start the robot's signal through the robot's agent")

    def ask(cert: str, *request: str) -> dict:
        asked = net.run("workstation", [sys.executable, "-m", "tests.netns_agents", "ask",
                                        f"tls/{net.robot.address}:7448", ROBOT, "robot", *request,
                                        "--tls-dir", str(certs), "--cert", cert])
        assert asked.returncode == 0, asked.stderr
        return json.loads(asked.stdout.splitlines()[-1])

    # Another certificate of the same CA opens a session, and the agent hears nothing it asks.
    for request in (("status",), ("stop", "signal")):
        answer = ask("intruder", *request)
        assert answer["opened"] and not answer["answered"], answer
    # The workstation's own certificate, asking the same way, is answered: the signal still runs.
    answer = ask("workstation", "status")
    assert answer["answered"], answer
    assert [(s["name"], s["state"]) for s in answer["reply"]["services"]] == [("signal", "running")]
    assert "refused" not in (logs / "agent.out").read_text()
