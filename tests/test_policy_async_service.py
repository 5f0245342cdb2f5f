"""The policy service with inference that overlaps execution, as a process over Zenoh beside a real-time
simulator: it publishes commands every tick while its worker thread predicts, and reports the splices."""

import pytest

from policy_service.synthetic import write_two_mode_dataset
from policy_service.train import train
from robots import default_spec
from schemas.messages import PolicyCommand
from schemas.topics import Topics
from tests.conftest import client, services_running, wait_for, write_manifest
from tests.policy_helpers import tiny_config

pytestmark = pytest.mark.integration
SPEC = default_spec()
TOPICS = Topics("sim0")


def test_async_policy_service_publishes_commands_while_its_worker_predicts(tmp_path, router):
    data = write_two_mode_dataset(tmp_path / "data", SPEC, episodes=4, steps=5, cameras={"head_rgb": "rgb"},
                                  image_size=64)
    config = tiny_config("choice", cameras={"head_rgb": "rgb"}, horizon=8, execute_steps=6, train={"epochs": 1})
    train(data, tmp_path / "run", config, log=lambda _: None, progress=False)
    manifest = write_manifest(tmp_path / "async.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": ["head_rgb"], "camera_resolution": [64, 64]}},
        {"name": "policy", "kind": "policy", "version": "v1",
         "params": {"checkpoint": str(tmp_path / "run"), "name": "choice", "threads": 1, "inference": "async",
                    "lead_steps": 2, "blend_steps": 2}},
    ])
    with services_running(manifest, ("policy", "sim")), client(router, "observer") as bus:
        commands = bus.subscriber(TOPICS.policy_command("choice", "v1"), PolicyCommand, spec=SPEC, depth=10_000)

        def stats() -> dict:
            replies = bus.query("chorus/services/local/policy/stats")
            return replies[0][1].custom if replies and "predictions" in replies[0][1].custom else {}

        # Several chunks spliced in after the first: each predicted on the worker while another executed.
        wait_for(lambda: stats().get("splice_chunks", 0) >= 4 and stats()["published"] >= 10, 120,
                 what="ten commands and four chunks spliced by the async service")
        custom = stats()
        received = [r.message for r in commands.drain()]
    # Every chunk spliced was predicted; a prediction still in flight, or dropped as late, is not spliced.
    assert custom["inference"] == "async" and custom["predictions"] >= custom["splice_chunks"] >= 4
    assert len(received) >= 10 and all(m.policy == "choice" and m.version == "v1" for m in received)
    # Every command carries the trace of the observation its chunk was planned from.
    assert all(any(hop.stage == "policy_input" for hop in m.header.trace) for m in received[-5:])
    assert custom["splice_dropped_stale"] == 0
