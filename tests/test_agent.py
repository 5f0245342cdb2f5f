"""A host agent's core (services/agent.py) without the bus: what it refuses and why, one line each; a
real service started, reported, its log read, and stopped when its owner is gone. And the roll-out
decisions of policy_service/rollout.py."""

from __future__ import annotations

import time

import pytest
import yaml

from policy_service.rollout import (RolloutHistory, manifest_with, parse_version, rollback_refusal, service_name,
                                    warmed_up)
from schemas.agent import LogRequest, StartServices, StopServices
from schemas.messages import SCHEMA_VERSION, Header
from schemas.service_info import schema_hash
from services.agent import HostAgent
from services.manifest import load_manifest
from tests.conftest import wait_for, write_manifest

HEADER = Header(seq=0, stamp_ns=0, producer="test", schema_version=SCHEMA_VERSION)
SIGNAL = {"name": "signal", "kind": "signal_generator", "rates": {"loop": 50}}


@pytest.fixture
def agent(tmp_path, endpoint):
    manifest = load_manifest(write_manifest(tmp_path / "m.yaml", endpoint, [SIGNAL]))
    host_agent = HostAgent(manifest, "local", tmp_path / "agent")
    yield host_agent
    host_agent.stop_all()


def start(agent: HostAgent, owner: str | None = "ws-1", alive: bool = True, **changes) -> object:
    fields = {"header": HEADER, "owner": owner, "manifest": agent.manifest.path.read_text(),
              "robot_spec_hash": agent.manifest.spec.hash, "schema_hash": schema_hash(), **changes}
    return agent.start(StartServices(**fields), lambda _: alive)


@pytest.mark.parametrize("changes, refusal", [
    ({"schema_hash": "000000000000"}, "the sender's message schemas (000000000000) differ from local's"),
    ({"robot_spec_hash": "0123"}, "the sender's robot spec (0123) is not local's"),
    ({"manifest": "robot: [unclosed"}, "the manifest is not YAML"),
    ({"manifest": "- a list"}, "the manifest is not a mapping"),
    ({"manifest": "robot: sim0\nhosts: {}\n"}, "invalid manifest: "),
    ({"services": ["nope"]}, "--only names ['nope'] not run on host 'local'"),
])
def test_a_request_it_cannot_carry_out_is_refused_with_the_reason(agent, changes, refusal):
    reply = start(agent, **changes)
    assert reply.refused.startswith(refusal) and "\n" not in reply.refused, reply.refused
    assert agent.groups == []


def test_a_manifest_for_another_robot_or_an_owner_without_its_token_is_refused(agent):
    other = yaml.safe_load(agent.manifest.path.read_text()) | {"robot": "robot9"}
    assert start(agent, manifest=yaml.safe_dump(other)).refused == "the manifest is for robot 'robot9'; local serves 'sim0'"
    assert start(agent, alive=False).refused.startswith("owner 'ws-1' has no liveliness token here")
    assert start(agent, owner=None).refused == "no `chorus up` owns services on local: start the stack first"


def test_a_service_runs_for_its_owner_is_reported_and_stops_when_the_owner_goes(agent, router):
    reply = start(agent)
    assert reply.refused is None and [s.name for s in reply.services] == ["signal"]
    assert start(agent, owner="ws-2").refused == "already running on local: signal (owner ws-1)"
    assert agent.owners() == ["ws-1"]
    wait_for(lambda: "service.started" in agent.log(LogRequest(header=HEADER, service="signal")).text, 60,
             what="the signal generator to start")
    chunk = agent.log(LogRequest(header=HEADER, service="signal", offset=0, max_bytes=10))
    assert chunk.offset == 0 and chunk.next_offset == 10 and chunk.size >= 10
    with pytest.raises(KeyError, match="no service 'nope' on local; its services are signal"):
        agent.log(LogRequest(header=HEADER, service="nope"))
    [row] = agent.status().services
    assert (row.name, row.owner, row.state) == ("signal", "ws-1", "running") and row.pid
    assert agent.stop(StopServices(header=HEADER, services=["nope"])).refused == "not running on local: nope"
    assert agent.owner_gone("ws-1") == ["signal"]
    assert agent.status().services == [] and agent.owners() == []
    time.sleep(0.1)
    assert agent.poll() == []  # nothing restarts a stopped service


def test_rollout_decisions():
    assert parse_version("choice@v2") == ("choice", "v2") and service_name("choice", "v2") == "policy_choice_v2"
    with pytest.raises(ValueError, match="'choice' is not NAME@VERSION"):
        parse_version("choice")
    assert warmed_up({"predictions": 1, "inputs_fresh": True})
    assert not warmed_up({"predictions": 0, "inputs_fresh": True}) and not warmed_up({"predictions": 3, "inputs_fresh": False})


def test_the_rollout_history_undoes_the_last_rollout_only_while_it_drives(tmp_path):
    history = RolloutHistory(tmp_path / "h.json")
    assert rollback_refusal(history.last(), "policy:choice@v1").startswith("no roll-out to undo")
    history.record("policy:choice@v1", "policy:choice@v2", "robot", "policy_choice_v2")
    again = RolloutHistory(tmp_path / "h.json")
    last = again.last()
    assert (last.previous, last.deployed, last.host) == ("policy:choice@v1", "policy:choice@v2", "robot")
    assert "not policy:choice@v2" in rollback_refusal(last, "teleop")
    assert rollback_refusal(last, "policy:choice@v2") is None
    again.rolled_back(last)
    assert RolloutHistory(tmp_path / "h.json").last() is None
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="not a roll-out history"):
        RolloutHistory(tmp_path / "bad.json")


def test_a_deployed_version_is_one_more_service_of_the_manifest(tmp_path, endpoint):
    path = write_manifest(tmp_path / "m.yaml", endpoint, [SIGNAL])
    text = manifest_with(path, {"name": "policy_choice_v2", "kind": "policy", "host": "local"})
    assert [s["name"] for s in yaml.safe_load(text)["services"]] == ["signal", "policy_choice_v2"]


def served(server, replies: list) -> list:
    """Serve what is pending; the replies received so far."""
    server.serve()
    return replies


def test_on_the_bus_a_malformed_request_gets_an_error_reply_and_the_agent_goes_on(agent, router):
    from schemas.topics import agent_request
    from services.agent_bus import AgentServer, AgentError, agent_present, ask_agent
    from tests.conftest import client

    with client(router, "agent") as agent_bus, client(router, "cli") as cli:
        server = AgentServer(agent_bus, agent)
        try:
            wait_for(lambda: agent_present(cli, "local", timeout=0.2), 10, what="the agent's token")
            replies: list = []
            cli.session.get(agent_request("local", "start"), replies.append, payload=b"\xc1 not msgpack", timeout=5.0)
            wait_for(lambda: served(server, replies), 5, what="the error reply")
            assert replies[0].err.payload.to_bytes().decode().startswith("bad start request")
            with pytest.raises(AgentError, match="no agent of host nowhere answered"):
                ask_agent(cli, "nowhere", "status", timeout=0.3)
            statuses: list = []
            cli.session.get(agent_request("local", "status"), statuses.append, timeout=5.0)
            wait_for(lambda: served(server, statuses), 5, what="the status")
            assert statuses[0].ok is not None
        finally:
            server.close()
