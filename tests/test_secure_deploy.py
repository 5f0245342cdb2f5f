"""deploy/secure_two_hosts.yaml's access control, enforced by a real router over real TLS links: the robot's
router, its own services over loopback TCP, the workstation and an intruder of the same CA over mutual
TLS (on loopback here; the manifest's addresses and certificate paths are replaced, its rules are not)."""

import time

import msgpack
import pytest

from deploy import DEPLOY_DIR
from schemas.codec import encode
from schemas.messages import Heartbeat
from schemas.self_description import schema_documents
from schemas.topics import SCHEMAS, Topics, schema_key
from services.bus import Bus, BusConfig
from services.manifest import load_manifest
from tests.conftest import chorus, free_port, wait_for
from tests.netns_agents import tls_settings
from tests.test_codec import header

pytestmark = pytest.mark.integration
TOPICS = Topics("robot1")


def beat(value: float) -> bytes:
    return encode(Heartbeat(header=header(), value=value))


def test_the_robot_admits_only_the_workstation_and_only_its_commands(tmp_path):
    certs = tmp_path / "tls"
    made = chorus("certs", str(certs), "--host", "robot=127.0.0.1", "--host", "workstation=127.0.0.1",
                  "--host", "intruder=127.0.0.1")
    assert made.returncode == 0, made.stderr
    again = chorus("certs", str(certs), "--host", "robot=127.0.0.1")
    assert again.returncode != 0 and "never overwritten" in again.stderr
    robot = load_manifest(DEPLOY_DIR / "secure_two_hosts.yaml").router_config("robot")
    tcp, tls = free_port(), free_port()
    robot.listen, robot.connect = [f"tcp/127.0.0.1:{tcp}", f"tls/127.0.0.1:{tls}"], []
    robot.overrides = {**robot.overrides, **tls_settings(certs, "robot")}
    sessions = [Bus(robot, producer="robot-router")]
    try:
        on_robot = Bus(BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{tcp}"], listen=[]), producer="sim")
        sessions.append(on_robot)
        arrived: list[tuple[str, float]] = []
        on_robot.raw_subscriber(f"{TOPICS.prefix}/**", lambda s: arrived.append(
            (str(s.key_expr), msgpack.unpackb(s.payload.to_bytes())["value"])))
        on_robot.queryable("chorus/services/robot/sim/info", lambda: Heartbeat(header=header(), value=0.0))
        on_robot.session.declare_queryable(TOPICS.sim_reset, lambda query: query.reply(TOPICS.sim_reset, beat(0.0)))
        on_robot.session.declare_queryable(TOPICS.sim_episode, lambda query: query.reply(TOPICS.sim_episode, beat(0.0)))
        on_robot.documents_queryable(f"{SCHEMAS}/**", schema_documents())
        on_robot.documents_queryable(TOPICS.spec, {TOPICS.spec: b"{}"})
        remote = {}
        streams: dict[str, list[str]] = {}
        for name in ("workstation", "intruder"):
            remote[name] = Bus(BusConfig(mode="client", connect=[f"tls/127.0.0.1:{tls}"], listen=[],
                                         overrides=tls_settings(certs, name)), producer=name)
            sessions.append(remote[name])
            streams[name] = []
            remote[name].raw_subscriber(TOPICS.state, lambda s, seen=streams[name]: seen.append(str(s.key_expr)))
        time.sleep(1.0)  # the subscriptions' routes
        sent = {"workstation": 1.0, "intruder": 2.0}
        for name, value in sent.items():
            for key in (TOPICS.teleop_command, TOPICS.policy_command("choice", "v1"), TOPICS.cmd_upper,
                        TOPICS.cmd_base_velocity, "chorus/**"):
                remote[name].session.put(key, beat(value))
        on_robot.session.put(TOPICS.state, beat(0.0))
        wait_for(lambda: len(arrived) >= 3 and streams["workstation"], 5, what="the allowed messages")
        time.sleep(0.5)  # anything denied would have arrived by now
        assert sorted(arrived) == sorted([(TOPICS.state, 0.0), (TOPICS.teleop_command, 1.0),
                                          (TOPICS.policy_command("choice", "v1"), 1.0)])
        assert streams == {"workstation": [TOPICS.state], "intruder": []}

        def answers(name: str, key: str) -> int:
            return sum(1 for reply in remote[name].session.get(key, timeout=1.0) if reply.ok is not None)

        assert answers("workstation", "chorus/services/robot/sim/info") == 1  # chorus list / info / swap
        assert answers("workstation", TOPICS.sim_reset) == 0
        assert answers("workstation", TOPICS.sim_episode) == 1  # a restarted operator joins the running episode
        assert answers("workstation", schema_key("RobotState")) == 1 and answers("workstation", TOPICS.spec) == 1
        assert answers("workstation", "chorus/**") == 0  # a wildcard reaches no queryable (sim/reset) through them
        assert answers("workstation", "chorus/*/sim/*") == 0
        assert answers("intruder", "chorus/services/robot/sim/info") == 0
        assert answers("intruder", TOPICS.sim_episode) == 0
        assert answers("intruder", schema_key("RobotState")) == 0 and answers("intruder", TOPICS.spec) == 0
    finally:
        for session in reversed(sessions):
            session.close()
