"""`chorus trace` on a live stack: the simulator, the whole-body controller and a small trained policy run
in real time as processes over Zenoh, and the trace follows a camera frame and a robot state through the
policy and the controller to the targets the simulator applied."""

import json
import math

import pytest

from policy_service.synthetic import write_two_mode_dataset
from policy_service.train import train
from robots import default_spec
from schemas.messages import RobotState
from schemas.topics import Topics
from tests.conftest import chorus, client, services_running, wait_for, write_manifest
from tests.policy_helpers import tiny_config

pytestmark = pytest.mark.integration
SPEC = default_spec()
TOPICS = Topics("sim0")
HOPS = ["capture camera/head_rgb → policy_input", "capture state → policy_input", "policy_input → policy_command",
        "policy_command → controller", "controller → applied"]


@pytest.fixture
def stack(tmp_path, router):
    cameras = {"head_rgb": "rgb"}
    data = write_two_mode_dataset(tmp_path / "data", SPEC, episodes=2, steps=5, cameras=cameras, image_size=64)
    train(data, tmp_path / "run", tiny_config("choice", cameras=cameras, train={"epochs": 1}), log=lambda _: None,
          progress=False)
    manifest = write_manifest(tmp_path / "stack.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": ["head_rgb"], "camera_resolution": [64, 64]}},
        {"name": "wbc", "kind": "wbc", "params": {"device_frame": "robot", "source": "policy:choice@v1"}},
        {"name": "policy_v1", "kind": "policy", "version": "v1",
         "params": {"checkpoint": str(tmp_path / "run"), "name": "choice", "threads": 1}},
    ])
    with services_running(manifest, ("sim", "wbc", "policy_v1")):
        yield router


def test_chorus_trace_prints_every_hop_from_capture_to_applied_targets(stack):
    with client(stack, "observer") as bus:
        states = bus.subscriber(TOPICS.state, RobotState)

        def policy_targets_applied() -> bool:
            latest = states.latest()
            return latest is not None and "policy_command" in [hop.stage for hop in latest.message.upper_applied]

        wait_for(policy_targets_applied, 180, what="targets from the policy applied at the simulator")
    result = chorus("trace", "--duration", "4", "--connect", stack, "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    rows = {(row["kind"], row["hop"]): row for row in report["rows"]}
    end_to_end = ("end_to_end", "capture camera/head_rgb+state → applied")
    assert {("hop", name) for name in HOPS} | {end_to_end} <= set(rows), list(rows)
    for (kind, name), row in rows.items():
        latencies = [row[f"{p}_ms"] for p in ("p50", "p90", "p99", "max")]
        assert row["count"] > 0 and all(math.isfinite(v) and v >= 0 for v in latencies), (kind, name, row)
    assert "wall clock" in report["clock"] and report["traces"] > 0

    table = chorus("trace", "--duration", "2", "--connect", stack)
    assert table.returncode == 0, table.stderr
    assert all(name in table.stdout for name in HOPS) and "end to end (first effect)" in table.stdout
    assert "clock: wall clock" in table.stdout and "synchronised" in table.stdout


def test_chorus_trace_says_so_when_nothing_drives_the_robot(router):
    result = chorus("trace", "--duration", "0.5", "--connect", router)
    assert result.returncode == 1
    assert "no traced targets on chorus/sim0/state in 0.5s (0 robot states)" in result.stdout
