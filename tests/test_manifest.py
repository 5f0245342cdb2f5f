import textwrap

import pytest

from deploy import DEFAULT_MANIFEST
from schemas.config_files import ConfigError
from services.manifest import load_manifest

GOOD = """
robot: sim0
hosts:
  workstation:
    zenoh: {listen: [tcp/127.0.0.1:7447]}
  robot:
    zenoh: {listen: [tcp/10.0.0.2:7447]}
services:
  - {name: signal, kind: signal_generator, host: robot, rates: {loop: 100}}
  - {name: monitor, kind: stream_monitor, host: workstation, params: {topic: state}}
"""


def write(tmp_path, text: str):
    path = tmp_path / "manifest.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def test_default_manifest_is_valid_and_runs_on_one_host():
    manifest = load_manifest(DEFAULT_MANIFEST)
    assert list(manifest.hosts) == ["local"] and manifest.local_host() == "local"
    assert {s.kind for s in manifest.services} >= {"sim", "stream_monitor"}
    bus = manifest.service_bus_config("local")
    assert bus.mode == "peer" and bus.multicast is False and bus.connect == ["tcp/127.0.0.1:7447"]


def test_routers_connect_to_the_other_hosts(tmp_path):
    manifest = load_manifest(write(tmp_path, GOOD))
    assert manifest.router_config("workstation").connect == ["tcp/10.0.0.2:7447"]
    assert manifest.router_config("robot").listen == ["tcp/10.0.0.2:7447"]
    assert [s.name for s in manifest.services_on("robot")] == ["signal"]
    with pytest.raises(KeyError, match="pass --host"):
        manifest.local_host()


@pytest.mark.parametrize("edit, field, words", [
    (GOOD.replace("kind: signal_generator", "kind: teleporter"), "services[0].kind",
     "unknown kind 'teleporter'; allowed: "),
    (GOOD.replace("name: monitor", "name: signal"), "services[1].name", "duplicate service name 'signal'"),
    (GOOD.replace("loop: 100", "loop: -5"), "services[0].rates", "must be in (0, 10000]"),
    (GOOD.replace("loop: 100", "physics: 500"), "services[0].rates.physics", "has no rate 'physics'; allowed: loop"),
    (GOOD.replace("host: workstation", "host: laptop"), "services[1].host", "unknown host 'laptop'; hosts are workstation, robot"),
    (GOOD.replace("topic: state", "topic: nowhere"), "services[1].params.topic", "not a topic"),
    (GOOD.replace("params: {topic: state}", "params: {topic: state, speed: 3}"), "services[1].params.speed", "unknown field"),
    (GOOD.replace("tcp/10.0.0.2:7447", "10.0.0.2"), "hosts.robot.zenoh.listen", "is not PROTOCOL/ADDRESS"),
    (GOOD.replace("robot: sim0", "robot: sim0\ncolour: blue"), "colour", "unknown field"),
    (GOOD.replace("robot: sim0", "robot: 'sim/0'"), "robot", "should match pattern"),
    (GOOD.replace("robot: sim0", "robot: schemas"), "robot", "robot id 'schemas' is taken"),
    (GOOD + "  - {name: x, kind: signal_generator}\n", "services[2].host", "Field required"),
])
def test_bad_manifests_name_file_field_and_what_is_allowed(tmp_path, edit, field, words):
    path = write(tmp_path, edit)
    with pytest.raises(ConfigError) as caught:
        load_manifest(path)
    fields = [f for f, _ in caught.value.problems]
    assert field in fields, caught.value.problems
    assert words in str(caught.value) and str(path) in str(caught.value)


@pytest.mark.parametrize("text, words", [
    ("robot: [unclosed\n", "malformed YAML: line 2"),
    ("robot: sim0\nrobot: sim1\nhosts: {}\n", "duplicate key 'robot' (line 2"),
    ("- just\n- a list\n", "a manifest is a mapping"),
    ("", "a manifest is a mapping"),
])
def test_unparseable_manifests_say_where(tmp_path, text, words):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match="manifest.yaml") as caught:
        load_manifest(path)
    assert words in str(caught.value)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_manifest(tmp_path / "absent.yaml")
