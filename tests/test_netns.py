"""Two hosts in network namespaces joined by a veth pair (tests/netns.py), each running `chorus up` for
its part of a manifest, as on two machines: the robot (router, simulator, whole-body controller) and
the workstation (router, and the operator's teleop device). Mid-episode the link is cut and restored,
and each service is killed with SIGKILL; the secure manifest faces an anonymous client, another
certificate and wildcard keys across the link. The processes inside the namespaces are driven and
watched by the small agents of tests/netns_agents.py."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Iterator

import pytest
import yaml

from deploy import DEPLOY_DIR
from deploy.tls import make_deployment_certs
from schemas.topics import Topics
from services.bus import WRONG_KEY
from tests.conftest import wait_for
from tests.netns import SKIP_REASON, TwoHosts, netns_unavailable

pytestmark = [pytest.mark.integration, pytest.mark.skipif(netns_unavailable() is not None, reason=SKIP_REASON)]
ROBOT = "robot1"
LOCAL = "tcp/127.0.0.1:7447"  # each host's router on its own loopback, where its own processes reach it
WATCHDOG_S = 0.2  # DESIGN §6 and issue 23: no command for 200 ms -> the arms hold
# The hold, counted from the cut: the watchdog's 200 ms run from the last command that crossed (up to a
# 20 Hz period before the cut) and it trips on the next 10 ms tick, later on a loaded machine. Usually
# well under 200 ms (the targets freeze once the last command is reached); the bound leaves that slack.
HOLD_WITHIN_S = WATCHDOG_S + 0.05
ROBOT_SERVICES = [
    {"name": "sim", "kind": "sim", "host": "robot", "params": {"task": "none", "cameras": []}},
    {"name": "wbc", "kind": "wbc", "host": "robot", "params": {"device_frame": "robot"}},
]


@pytest.fixture
def net() -> Iterator[TwoHosts]:
    try:
        hosts = TwoHosts()
    except RuntimeError as error:  # root without the right to make namespaces (an unprivileged container)
        pytest.skip(f"{SKIP_REASON} ({error})")
    with hosts:
        yield hosts


def two_host_manifest(path: Path, net: TwoHosts, services: list[dict]) -> Path:
    """Each host's router on loopback and on its veth address; the workstation dials the robot."""
    hosts = {h.name: {"zenoh": {"listen": [LOCAL, f"tcp/{h.address}:7447"], "connect": []}}
             for h in (net.workstation, net.robot)}
    hosts["workstation"]["zenoh"]["connect"] = [f"tcp/{net.robot.address}:7447"]
    path.write_text(yaml.safe_dump({"robot": ROBOT, "hosts": hosts, "services": services}))
    return path


def chorus_up(net: TwoHosts, host: str, manifest: Path, logs: Path) -> subprocess.Popen:
    """`chorus up` for one host in its namespace; its output in logs/up-HOST.out."""
    logs.mkdir(parents=True, exist_ok=True)
    with open(logs / f"up-{host}.out", "w") as out:
        return net.popen(host, [sys.executable, "-m", "cli", "up", str(manifest), "--host", host,
                                "--no-table", "--log-dir", str(logs / host)], stdout=out, stderr=subprocess.STDOUT,
                         env={**os.environ, "COLUMNS": "250"})


def agent(net: TwoHosts, host: str, *args: str, **kwargs) -> subprocess.Popen:
    return net.popen(host, [sys.executable, "-m", "tests.netns_agents", *args], **kwargs)


def watched(path: Path, topic: str = "cmd/upper") -> list[dict]:
    """What the watch agent has written so far of ``topic`` (complete lines only)."""
    text = path.read_text() if path.exists() else ""
    records = [json.loads(line) for line in text.splitlines(keepends=True) if line.endswith("\n")]
    return [r for r in records if r["topic"] == topic]


def moving_since(records: list[dict], since: float) -> bool:
    """Whether the targets changed after ``since``: the arms are following the operator."""
    after = [r["position"] for r in records if r["t"] > since]
    return any(a != b for a, b in zip(after, after[1:]))


def distance(a: list[float], b: list[float]) -> float:
    """The largest joint difference, rad."""
    return max(abs(x - y) for x, y in zip(a, b))


def held_from(records: list[dict], cut: float, healed: float) -> float:
    """When the targets froze after the cut: the time of the first message of the run of identical ones
    that lasts until the heal (the first in which the arms no longer follow the operator)."""
    window = [r for r in records if r["t"] < healed]
    start = next(i for i, r in enumerate(window) if r["t"] > cut) - 1  # the last message before the cut
    window = window[start:]
    changes = [i for i in range(1, len(window)) if window[i]["position"] != window[i - 1]["position"]]
    first_held = changes[-1] + 1 if changes else 1
    assert first_held < len(window), "the targets were still changing when the link came back"
    return window[first_held]["t"]


def logged_at(log: Path, event: str, after: float) -> float:
    """The wall-clock time of the first ``event`` a service logged at or after ``after`` (log lines
    start with an ISO time in milliseconds)."""
    for line in log.read_text().splitlines():
        stamp, _, rest = line.partition(" ")
        if f" {event}" in rest:
            at = datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()
            if at >= after - 0.001:
                return at
    raise AssertionError(f"{log.name} logged no {event} after the cut")


def services_listed(net: TwoHosts) -> dict[str, dict]:
    """`chorus list` on the robot: the live services of both hosts, by name."""
    listed = net.run("robot", [sys.executable, "-m", "cli", "list", "--connect", LOCAL, "--json"])
    assert listed.returncode == 0, listed.stderr
    return {row["name"]: row for row in json.loads(listed.stdout)}


def wbc_stats(net: TwoHosts) -> dict:
    info = net.run("robot", [sys.executable, "-m", "cli", "info", "robot/wbc", "--connect", LOCAL, "--json"])
    assert info.returncode == 0, info.stderr
    return json.loads(info.stdout)["stats"]["custom"]


def test_a_partition_mid_episode_holds_the_arms_within_the_watchdog_and_heals_without_restarts(net, tmp_path):
    manifest = two_host_manifest(tmp_path / "two_hosts.yaml", net, ROBOT_SERVICES)
    chorus_up(net, "robot", manifest, tmp_path / "logs")
    workstation = chorus_up(net, "workstation", manifest, tmp_path / "logs")
    record = tmp_path / "targets.jsonl"
    agent(net, "robot", "watch", LOCAL, ROBOT, str(record))
    agent(net, "workstation", "operator", LOCAL, ROBOT)
    # Imports and model loading: seconds here, much longer on a loaded machine.
    wait_for(lambda: moving_since(watched(record), time.monotonic() - 0.5), 180, interval=0.2,
             what="the arm to follow the operator across the link")
    before = services_listed(net)
    assert set(before) == {"sim", "wbc"}

    cut, cut_wall = time.monotonic(), time.time()
    net.partition()
    time.sleep(1.0)
    healed = time.monotonic()
    net.heal()
    wait_for(lambda: moving_since(watched(record), healed), 60, interval=0.1, what="the arm to follow again")
    time.sleep(0.5)

    records = watched(record)
    assert len([r for r in records if cut < r["t"] < healed]) > 50, "the controller stopped publishing on the robot"
    held = held_from(records, cut, healed)
    hold_s = held - cut
    last_command = [r for r in watched(record, "teleop/command") if r["t"] < held][-1]["t"]
    resumed_s = next(b["t"] for a, b in zip(records, records[1:]) if b["t"] > healed and a["position"] != b["position"]) - healed
    tripped_s = logged_at(tmp_path / "logs" / "robot" / "wbc.log", "watchdog.tripped", cut_wall) - cut_wall
    print(f"targets held {hold_s * 1000:.0f} ms after the cut, {(held - last_command) * 1000:.0f} ms after the last "
          f"command (watchdog tripped {tripped_s * 1000:.0f} ms after the cut); "
          f"following again {resumed_s * 1000:.0f} ms after the heal; load {os.getloadavg()[0]:.2f}")
    assert hold_s <= HOLD_WITHIN_S
    assert tripped_s < healed - cut  # the controller's own verdict came while the link was down
    assert all(r["source"] == "teleop" for r in records)

    stats = wbc_stats(net)
    assert stats["watchdog_trips"] >= 1 and stats["stale"] is False
    after = services_listed(net)
    assert {name: row["pid"] for name, row in after.items()} == {name: row["pid"] for name, row in before.items()}
    assert workstation.poll() is None
    for host in ("robot", "workstation"):
        out = (tmp_path / "logs" / f"up-{host}.out").read_text()
        assert "exited with code" not in out and "restarted" not in out, out


# Every way a key expression can name more than one key: none may reach a command subscriber.
WILDCARD_KEYS = ["**", "chorus/**", "chorus/*/cmd/**", f"chorus/{ROBOT}/**", f"chorus/{ROBOT}/cmd/*",
                 "chorus/*/cmd/upper", f"*/{ROBOT}/cmd/upper", f"chorus/{ROBOT}/cmd/up$*", f"chorus/{ROBOT}/cmd/upper/**",
                 "chorus/*/teleop/command", f"chorus/{ROBOT}/teleop/*", f"chorus/{ROBOT}/*/command",
                 f"chorus/{ROBOT}/policy/**"]


def secure_manifest(path: Path, net: TwoHosts, certs: Path) -> Path:
    """deploy/secure_two_hosts.yaml with the namespaces' addresses and these certificates; its rules as
    shipped. No services: the robot's command subscribers are the guard agent's."""
    text = (DEPLOY_DIR / "secure_two_hosts.yaml").read_text()
    text = text.replace("192.168.1.20", net.robot.address).replace("192.168.1.10", net.workstation.address)
    data = yaml.safe_load(text.replace("/etc/chorus/tls", str(certs)))
    data["services"] = []
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_secure_robot_admits_the_workstation_only_and_never_a_wildcard_across_the_link(net, tmp_path):
    certs = tmp_path / "tls"
    make_deployment_certs(certs, {"robot": net.robot.address, "workstation": net.workstation.address,
                                  "intruder": net.workstation.address})
    manifest = secure_manifest(tmp_path / "secure.yaml", net, certs)
    chorus_up(net, "robot", manifest, tmp_path / "logs")
    chorus_up(net, "workstation", manifest, tmp_path / "logs")
    guard = agent(net, "robot", "guard", LOCAL, ROBOT, stdout=subprocess.PIPE, text=True)
    assert guard.stdout.readline().strip() == "ready"
    topics = Topics(ROBOT)

    def send(endpoint: str, *args: str) -> dict:
        sent = net.run("workstation", [sys.executable, "-m", "tests.netns_agents", "send", endpoint, ROBOT, *args])
        assert sent.returncode == 0, sent.stderr
        return json.loads(sent.stdout.splitlines()[-1])

    robot_tls = f"tls/{net.robot.address}:7448"
    # Without a certificate of the deployment's CA there is no session at all: TLS without a client
    # certificate, plain TCP on the TLS port, or the robot's plain router port (on its loopback only).
    assert not send(robot_tls, "--tls-dir", str(certs), topics.teleop_command)["opened"]
    assert not send(f"tcp/{net.robot.address}:7448", topics.teleop_command)["opened"]
    assert not send(f"tcp/{net.robot.address}:7447", topics.teleop_command)["opened"]
    # Another certificate of the same CA opens a session; nothing it sends arrives.
    assert send(robot_tls, "--tls-dir", str(certs), "--cert", "intruder", topics.teleop_command, topics.cmd_upper)["opened"]
    # The workstation, through its own router as its services would: its teleop and policy commands
    # arrive; joint and base commands, and anything on a wildcard key, do not.
    policy = topics.policy_command("choice", "v1")
    assert send(LOCAL, "--wait-s", "120", topics.teleop_command, policy, topics.cmd_upper, topics.cmd_base_velocity,
                *WILDCARD_KEYS)["opened"]

    guard.terminate()
    report = json.loads(guard.communicate(timeout=30)[0].splitlines()[-1])
    assert sorted(report["admitted"]) == [[policy, "PolicyCommand"], [topics.teleop_command, "TeleopCommand"]]
    # What the access control let through was a wildcard, refused by the subscribers' key check.
    print(f"past the access control, refused by the key check: {report['rejected']}")
    assert all(set(reasons) == {WRONG_KEY} for reasons in report["rejected"].values())


def kill_and_wait_for_return(net: TwoHosts, name: str) -> tuple[float, float]:
    """kill -9 a running service (found with chorus list); (when it was killed, when its restart was
    running again), both on the monotonic clock."""
    old = services_listed(net)[name]["pid"]
    killed = time.monotonic()
    os.kill(old, signal.SIGKILL)

    def running_again() -> bool:
        row = services_listed(net).get(name)
        return row is not None and row["pid"] != old and bool(row["loop_hz"])

    wait_for(running_again, 180, interval=0.5, what=f"{name} to be restarted and running")  # imports: slow when loaded
    return killed, time.monotonic()


@pytest.mark.timeout(900)  # three restarts, each 17-41 s of imports on a loaded machine
def test_chaos_kill_9_of_each_service_mid_episode_holds_the_robot_and_the_service_returns(net, tmp_path):
    monitor = {"name": "monitor", "kind": "stream_monitor", "host": "workstation", "params": {"topic": "state"}}
    manifest = two_host_manifest(tmp_path / "two_hosts.yaml", net, [*ROBOT_SERVICES, monitor])
    chorus_up(net, "robot", manifest, tmp_path / "logs")
    chorus_up(net, "workstation", manifest, tmp_path / "logs")
    record = tmp_path / "watched.jsonl"
    agent(net, "robot", "watch", LOCAL, ROBOT, str(record))
    operator = agent(net, "workstation", "operator", LOCAL, ROBOT)
    wait_for(lambda: moving_since(watched(record), time.monotonic() - 0.5), 180, interval=0.2,
             what="the arm to follow the operator across the link")
    wait_for(lambda: "monitor" in services_listed(net), 60, interval=0.5, what="the workstation's monitor")
    took: dict[str, float] = {}

    # The controller: the simulator holds its last targets; the new controller starts where the robot is.
    killed, back = kill_and_wait_for_return(net, "wbc")
    took["wbc"] = back - killed
    last_old = [r for r in watched(record) if r["t"] < killed][-1]
    first_new = next(r for r in watched(record) if r["t"] > killed and r["seq"] < last_old["seq"])
    states = [r for r in watched(record, "state") if killed < r["t"] < first_new["t"]]
    assert distance(states[-1]["position"], last_old["position"]) < 0.01  # held on the last targets
    assert distance(first_new["position"], states[-1]["position"]) < 1e-3  # and started from there: no jump
    wait_for(lambda: moving_since(watched(record), back), 60, what="the arm to follow the operator again")

    # The simulator: it comes back in its start pose. The controller, without fresh state, fell silent:
    # no target meant for the robot as it was reaches the new one, which holds its start pose until the
    # controller starts over from its state.
    killed, back = kill_and_wait_for_return(net, "sim")
    took["sim"] = back - killed
    stale = [r for r in watched(record) if r["t"] < killed][-1]["position"]
    last_seq = [r for r in watched(record, "state") if r["t"] < killed][-1]["seq"]
    new_states = [r for r in watched(record, "state") if r["t"] > killed and r["seq"] < last_seq]
    start = new_states[0]
    assert not [r for r in watched(record) if killed + 2 * WATCHDOG_S < r["t"] < start["t"]]
    first_new = next(r for r in watched(record) if r["t"] > start["t"])
    assert distance(first_new["position"], start["position"]) < 1e-3
    drift = max(distance(s["position"], start["position"]) for s in new_states if s["t"] < first_new["t"])
    assert drift < 1e-3  # it held its start pose until then
    stats = wbc_stats(net)
    # A start-over from the new simulator's state, and its late episode_start changes nothing. On loaded
    # cores the state can also go stale for 200 ms now and then, each a trip of the fail-safe: at least one.
    assert stats["state_watchdog_trips"] >= 1 and stats["episode_restarts"] == 0
    wait_for(lambda: moving_since(watched(record), back), 60, what="the arm to follow the operator again")

    # A service of the workstation.
    killed, back = kill_and_wait_for_return(net, "monitor")
    took["monitor"] = back - killed

    # The operator's device: the controller's watchdog holds the arms; a new device is followed again.
    trips = wbc_stats(net)["watchdog_trips"]
    operator.send_signal(signal.SIGKILL)
    operator.wait()
    dead = time.monotonic()
    time.sleep(1.0)
    assert not moving_since(watched(record), dead + HOLD_WITHIN_S)
    assert wbc_stats(net)["watchdog_trips"] == trips + 1
    again = time.monotonic()
    agent(net, "workstation", "operator", LOCAL, ROBOT)
    wait_for(lambda: moving_since(watched(record), again), 120, interval=0.2, what="the arm to follow the new device")

    out = {host: (tmp_path / "logs" / f"up-{host}.out").read_text() for host in ("robot", "workstation")}
    for host, name in (("robot", "wbc"), ("robot", "sim"), ("workstation", "monitor")):
        assert f"{name} exited with code -9" in out[host] and f"{name} restarted (restart 1)" in out[host]
    print("back, running, after kill -9: " + ", ".join(f"{name} {s:.1f} s" for name, s in took.items())
          + f"; the restarted simulator moved {drift:.4f} rad from its start pose before the controller's first "
          f"target (the last before the kill: {distance(stale, start['position']):.3f} rad away); "
          f"load {os.getloadavg()[0]:.2f}")
