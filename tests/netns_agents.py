"""Small programs the network-namespace tests run inside a namespace, where the test process itself
cannot open a session: ``python -m tests.netns_agents operator|watch|guard|send ...``.

- ``operator ENDPOINT ROBOT``: a teleop device at 20 Hz whose left trigger is held and whose controller
  circles, so an arm that follows it never stops moving; until SIGTERM.
- ``watch ENDPOINT ROBOT OUT``: writes every upper-body joint target, the upper body of every robot
  state and the arrival of every teleop command as a JSON line (monotonic receive time, topic, sequence
  number, positions) to OUT, every 50 ms, until SIGTERM.
- ``guard ENDPOINT ROBOT``: the robot's command subscribers (the ones its simulator and controller
  declare) and a liveliness token; prints "ready", then, on SIGTERM, what they admitted and what they
  rejected, as JSON.
- ``send ENDPOINT ROBOT [--tls-dir DIR [--cert NAME]] [--wait-s S] KEY...``: a valid message on each key
  (on a wildcard key, one of each command type), then a JSON line saying whether the session opened.
- ``ask ENDPOINT ROBOT HOST status|stop [SERVICE...] [--tls-dir DIR --cert NAME]``: a request to HOST's
  agent, then a JSON line saying whether the session opened and whether (and what) the agent answered.

Times are ``time.monotonic()``: one clock for every namespace of the machine, so the test compares them
with its own.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from robots import default_spec
from schemas.codec import encode
from schemas.messages import (SCHEMA_VERSION, BaseCommand, BaseVelocity, ControllerInput, Header, LegTargets,
                              PolicyCommand, Pose, RobotState, TeleopCommand, UpperBodyTargets)
from schemas.topics import Topics, message_type_of
from services.bus import Bus, BusConfig

CIRCLE_RADIUS_M = 0.04
CIRCLE_HZ = 0.5
ROUTER_WAIT_S = 120.0


def tls_settings(directory: Path, name: str) -> dict:
    """A session's mutual-TLS settings with ``name``'s certificate from ``directory`` (see deploy/tls.py); the
    secure-deployment tests open their sessions with it too."""
    return {"transport/link/tls/root_ca_certificate": str(directory / "ca.pem"),
            "transport/link/tls/listen_certificate": str(directory / f"{name}.pem"),
            "transport/link/tls/listen_private_key": str(directory / f"{name}.key"),
            "transport/link/tls/connect_certificate": str(directory / f"{name}.pem"),
            "transport/link/tls/connect_private_key": str(directory / f"{name}.key"),
            "transport/link/tls/enable_mtls": True}


def _until_sigterm() -> threading.Event:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    return stop


def _client(endpoint: str, name: str, overrides: dict | None = None, wait_s: float = 0.0) -> Bus:
    """A client session of the router at ``endpoint``, trying for up to ``wait_s`` while that router
    starts (`chorus up` in the same namespace may still be importing)."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return Bus(BusConfig(mode="client", connect=[endpoint], listen=[], overrides=overrides or {}), producer=name)
        except Exception:  # zenoh's ZError: nobody listens there yet
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _hand(position: np.ndarray, trigger: float) -> ControllerInput:
    return ControllerInput(pose=Pose(position=position, orientation=np.array([1.0, 0.0, 0.0, 0.0])),
                           trigger=trigger, grip=0.0, joystick=np.zeros(2), joystick_pressed=False)


def operator(endpoint: str, robot: str) -> None:
    stop = _until_sigterm()
    with _client(endpoint, "operator", wait_s=ROUTER_WAIT_S) as bus:
        publisher = bus.publisher(Topics(robot).teleop_command, TeleopCommand)
        start = time.monotonic()
        while not stop.wait(0.05):
            phase = 2 * math.pi * CIRCLE_HZ * (time.monotonic() - start)
            left = np.array([0.0, math.cos(phase) - 1.0, math.sin(phase)]) * CIRCLE_RADIUS_M
            publisher.publish(device="script", left=_hand(left, 1.0), right=_hand(np.zeros(3), 0.0))


def watch(endpoint: str, robot: str, out: Path) -> None:
    stop = _until_sigterm()
    spec, topics = default_spec(), Topics(robot)
    pending: list[dict] = []  # filled in Zenoh's thread, which must not wait for the disk
    lock = threading.Lock()

    def keep(record: dict) -> None:
        with lock:
            pending.append({"t": time.monotonic(), **record})

    with open(out, "w") as file, _client(endpoint, "watch", wait_s=ROUTER_WAIT_S) as bus:
        bus.subscriber(topics.cmd_upper, UpperBodyTargets, spec=spec, callback=lambda r: keep(
            {"topic": "cmd/upper", "seq": r.message.header.seq, "source": r.message.source,
             "position": r.message.position.tolist()}))
        bus.subscriber(topics.state, RobotState, spec=spec, callback=lambda r: keep(
            {"topic": "state", "seq": r.message.header.seq,
             "position": r.message.position[spec.upper_body_indices].tolist()}))
        bus.subscriber(topics.teleop_command, TeleopCommand, callback=lambda r: keep(
            {"topic": "teleop/command", "seq": r.message.header.seq}))
        while not stop.wait(0.05):
            with lock:
                records, pending[:] = list(pending), []
            file.writelines(json.dumps(record) + "\n" for record in records)
            file.flush()


GUARD_TOKEN = "chorus/services/robot/guard"  # a key the workstation may see (chorus list does)


def guard(endpoint: str, robot: str) -> None:
    stop = _until_sigterm()
    topics, spec = Topics(robot), default_spec()
    admitted: list[list[str]] = []
    with _client(endpoint, "guard", wait_s=ROUTER_WAIT_S) as bus:
        for key, cls in ((topics.cmd_upper, UpperBodyTargets), (topics.cmd_legs, LegTargets),
                         (topics.cmd_base_velocity, BaseVelocity), (topics.teleop_command, TeleopCommand),
                         (f"{topics.prefix}/policy/*/*/command", PolicyCommand)):
            bus.subscriber(key, cls, spec=spec, callback=lambda r: admitted.append([r.key, type(r.message).__name__]))
        bus.declare_token(GUARD_TOKEN)
        print("ready", flush=True)
        stop.wait()
        print(json.dumps({"admitted": admitted, "rejected": bus.stats.snapshot()["rejected"]}), flush=True)


def payloads(key: str, sender: str) -> list[bytes]:
    """What a sender puts on ``key``: a valid message of the key's own type, and on a wildcard key one
    of each type the robot's controller and simulator take."""
    spec = default_spec()
    header = Header(seq=1, stamp_ns=time.time_ns(), producer=sender, schema_version=SCHEMA_VERSION)
    messages = {
        TeleopCommand: TeleopCommand(header=header, device="script", left=_hand(np.zeros(3), 1.0),
                                     right=_hand(np.zeros(3), 0.0)),
        UpperBodyTargets: UpperBodyTargets(header=header, robot_spec_hash=spec.hash, source=sender,
                                           position=spec.default_positions()[spec.upper_body_indices]),
        BaseVelocity: BaseVelocity(header=header, source=sender, command=BaseCommand(vx=0.5, vy=0.0, yaw_rate=0.0, move=True)),
        PolicyCommand: PolicyCommand(header=header, robot_spec_hash=spec.hash, policy="choice", version="v1",
                                     upper_body=spec.default_positions()[spec.upper_body_indices]),
    }
    own = message_type_of(key) if "*" not in key else None
    return [encode(messages[own])] if own in messages else [encode(m) for m in messages.values()]


def send(endpoint: str, robot: str, keys: list[str], tls_dir: Path | None, cert: str | None, wait_s: float) -> None:
    """Put on ``keys``; with ``wait_s``, first wait that long for the robot's guard to be visible (the
    link between the routers is up)."""
    overrides = {}
    if tls_dir is not None:
        overrides = tls_settings(tls_dir, cert) if cert else {"transport/link/tls/root_ca_certificate": str(tls_dir / "ca.pem")}
    sender = cert or "anonymous"
    try:
        bus = _client(endpoint, sender, overrides, wait_s=wait_s)
    except Exception as error:  # zenoh says why it could not connect
        print(json.dumps({"opened": False, "error": str(error)}), flush=True)
        return
    with bus:
        deadline = time.monotonic() + wait_s
        while wait_s and not bus.alive(GUARD_TOKEN, timeout=0.5):
            if time.monotonic() > deadline:
                raise SystemExit(f"the robot's guard was not visible within {wait_s}s")
        time.sleep(1.0)  # the routes of the robot's subscriptions
        for key in keys:
            for payload in payloads(key, sender):
                bus.session.put(key, payload)
        time.sleep(0.5)  # the session's queue drains before it closes
    print(json.dumps({"opened": True}), flush=True)


def ask(endpoint: str, host: str, verb: str, services: list[str], tls_dir: Path | None, cert: str | None) -> None:
    """A request to ``host``'s agent (status, or a stop of ``services``) with ``cert``'s certificate; a JSON
    line saying whether the session opened and whether the agent answered, and with what."""
    from schemas.agent import StopServices
    from services.agent_bus import AgentError, ask_agent

    overrides = tls_settings(tls_dir, cert) if tls_dir is not None and cert else {}
    try:
        bus = _client(endpoint, cert or "anonymous", overrides)
    except Exception as error:  # zenoh says why it could not connect
        print(json.dumps({"opened": False, "error": str(error)}), flush=True)
        return
    with bus:
        time.sleep(1.0)  # the routes of the agent's queryables
        header = Header(seq=1, stamp_ns=time.time_ns(), producer=cert or "anonymous", schema_version=SCHEMA_VERSION)
        request = StopServices(header=header, services=services) if verb == "stop" else None
        try:
            reply = ask_agent(bus, host, verb, request, timeout=3.0)
        except AgentError as error:
            print(json.dumps({"opened": True, "answered": False, "error": str(error)}), flush=True)
            return
    print(json.dumps({"opened": True, "answered": True, "reply": reply.model_dump(mode="json", exclude={"header"})}),
          flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m tests.netns_agents")
    parser.add_argument("agent", choices=["operator", "watch", "guard", "send", "ask"])
    parser.add_argument("endpoint")
    parser.add_argument("robot")
    parser.add_argument("rest", nargs="*")
    parser.add_argument("--tls-dir", type=Path)
    parser.add_argument("--cert")
    parser.add_argument("--wait-s", type=float, default=0.0)
    args = parser.parse_intermixed_args(argv)
    if args.agent == "operator":
        operator(args.endpoint, args.robot)
    elif args.agent == "watch":
        watch(args.endpoint, args.robot, Path(args.rest[0]))
    elif args.agent == "guard":
        guard(args.endpoint, args.robot)
    elif args.agent == "ask":
        ask(args.endpoint, args.rest[0], args.rest[1], args.rest[2:], args.tls_dir, args.cert)
    else:
        send(args.endpoint, args.robot, args.rest, args.tls_dir, args.cert, args.wait_s)


if __name__ == "__main__":
    sys.exit(main())
