"""Policies as processes over Zenoh, in lockstep with the simulator and the whole-body controller: two
versions of a policy run side by side, `chorus swap` switches between them during a rollout (and refuses a
version that sends no commands), and a third runs in shadow mode, publishing nothing and measuring how far
its actions are from the active one's."""

import json

import numpy as np
import pytest

from policy_service.synthetic import write_two_mode_dataset
from policy_service.train import train
from robots import default_spec
from schemas.messages import PolicyCommand, UpperBodyTargets
from schemas.topics import Topics
from tests.conftest import chorus, client, services_running, wait_for, write_manifest
from tests.policy_helpers import tiny_config

pytestmark = pytest.mark.integration
SPEC = default_spec()
TOPICS = Topics("sim0")


@pytest.fixture
def stack(tmp_path, router):
    data = write_two_mode_dataset(tmp_path / "data", SPEC, episodes=4, steps=5, cameras={"head_rgb": "rgb"},
                                  image_size=64)
    for run, seed in (("run_a", 1), ("run_b", 2)):
        config = tiny_config("choice", cameras={"head_rgb": "rgb"}, train={"epochs": 1, "seed": seed})
        train(data, tmp_path / run, config, log=lambda _: None, progress=False)
    policy = lambda name, version, run, **params: {  # noqa: E731
        "name": name, "kind": "policy", "version": version,
        "params": {"checkpoint": str(tmp_path / run), "name": "choice", "threads": 1, **params}}
    manifest = write_manifest(tmp_path / "policies.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": ["head_rgb"], "camera_resolution": [64, 64]}},
        {"name": "wbc", "kind": "wbc", "params": {"device_frame": "robot", "source": "policy:choice@v1"}},
        policy("policy_v1", "v1", "run_a"),
        policy("policy_v2", "v2", "run_b"),
        policy("policy_shadow", "v3", "run_b", shadow=True, compare_with="choice@v1"),
    ])
    manifest.write_text(manifest.read_text() + "timing: {mode: lockstep, control_hz: 100, lockstep_timeout_s: 30}\n")
    with services_running(manifest, ("wbc", "policy_v1", "policy_v2", "policy_shadow", "sim")):
        yield router


def test_swapping_versions_during_a_rollout_misses_no_controller_tick_and_never_jumps(stack):
    with client(stack, "observer") as bus:
        targets = bus.subscriber(TOPICS.cmd_upper, UpperBodyTargets, spec=SPEC, depth=100_000)
        shadow = bus.subscriber(TOPICS.policy_command("choice", "v3"), PolicyCommand)

        def count(source: str) -> int:
            return sum(1 for r in list(targets._buffer) if r.message.source == source)

        wait_for(lambda: count("policy:choice@v1") >= 30, 180, what="targets driven by choice@v1")
        for version in ("v2", "v1", "v2"):
            before = count(f"policy:choice@{version}")
            result = chorus("swap", "--to", f"choice@{version}", "--connect", stack, "--json")
            assert result.returncode == 0, result.stderr
            assert json.loads(result.stdout)["active"] == f"policy:choice@{version}"
            # 0.8 s of robot time on the new version: past the 0.5 s blend
            wait_for(lambda: count(f"policy:choice@{version}") >= before + 80, 120, what=f"targets from {version}")
        # No such version, and a shadow that publishes nothing: either would put the robot in hold.
        for missing in ("v9", "v3"):
            result = chorus("swap", "--to", f"choice@{missing}", "--connect", stack)
            assert result.returncode == 1 and len(result.stderr.strip().splitlines()) == 1, result.stderr
            assert f"refused policy:choice@{missing}, still on policy:choice@v2" in result.stderr
        before = count("policy:choice@v2")
        wait_for(lambda: count("policy:choice@v2") >= before + 30, 120, what="targets from v2 after the refusals")
        received = [r.message for r in targets.drain()]
        [(_, wbc)] = bus.query("chorus/services/local/wbc/stats")
        [(_, shadow_stats)] = bus.query("chorus/services/local/policy_shadow/stats")
        assert shadow.latest() is None  # the shadow drives nothing

    # Lockstep stamps are sim time: one message per 10 ms control tick, none missing, none repeated.
    stamps = np.array([m.header.stamp_ns for m in received])
    assert (np.diff(stamps) == 10_000_000).all(), "a 100 Hz control tick was skipped"
    sources = [m.source for m in received]
    segments = [s for i, s in enumerate(sources) if i == 0 or s != sources[i - 1]]
    assert segments == ["policy:choice@v1", "policy:choice@v2", "policy:choice@v1", "policy:choice@v2"]
    # Bounded target step: blended in and rate limited, never more than the controller's speed limit.
    upper = SPEC.upper_body_indices
    limit = 0.5 * np.array([SPEC.joints[i].velocity_limit for i in upper]) * 0.01
    steps = np.abs(np.diff(np.stack([m.position for m in received]), axis=0))
    assert (steps <= limit + 1e-9).all(), steps.max()
    assert wbc.custom["watchdog_trips"] == 0 and wbc.custom["source_switches"] == 3
    assert wbc.custom["active_source"] == "policy:choice@v2"
    custom = shadow_stats.custom
    assert custom["shadow"] is True and custom["published"] == 0 and custom["compared"] > 0
    assert custom["action_rmse_rad"] > 0 and custom["action_max_abs_rad"] >= custom["action_rmse_rad"]


def test_chorus_swap_takes_a_source_or_to_but_not_both():
    both = chorus("swap", "teleop", "--to", "choice@v1")
    assert both.returncode == 2 and "one of them" in both.stderr
    neither = chorus("swap")
    assert neither.returncode == 2 and "--to NAME@VERSION" in neither.stderr
    bad = chorus("swap", "--to", "choice")
    assert bad.returncode == 2 and "neither 'teleop' nor 'policy:NAME@VERSION'" in bad.stderr
