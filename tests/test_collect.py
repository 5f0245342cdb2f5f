"""`chorus collect` end to end (simulator, controller, scripted operator and recorder as processes over
Zenoh, in lockstep), the hand-eye ablation, and what happens when the operator's device vanishes."""

import json
import signal
import subprocess
import time

import numpy as np
import pytest

from robots import default_spec
from schemas.messages import SCHEMA_VERSION, Header, ResetRequest, TeleopCommand, UpperBodyTargets
from schemas.topics import Topics
from services.recording.episodes import DatasetReader
from tests.conftest import chorus, client, free_port, start_service, wait_for, write_manifest

pytestmark = pytest.mark.integration
SPEC = default_spec()
TOPICS = Topics("sim0")
HEAD = SPEC.indices(("head",))
UPPER_HEAD = [list(SPEC.upper_body_indices).index(i) for i in HEAD]


def collect(directory, name: str, *args: str) -> tuple[subprocess.CompletedProcess, DatasetReader]:
    out = directory / name
    result = chorus("collect", "--task", "dishwasher", "--out", str(out), "--keep-failures", "--resolution", "32",
                    "--cameras", "head_rgb,head_depth", "--port", str(free_port()), "--log-dir", str(directory / f"{name}-logs"),
                    *args, timeout=400)
    assert result.returncode == 0, result.stdout + result.stderr
    return result, DatasetReader(out)


@pytest.fixture(scope="module")
def two_episodes(tmp_path_factory):
    directory = tmp_path_factory.mktemp("collect")
    result, dataset = collect(directory, "two", "--episodes", "2", "--seed", "5", "--max-episode-s", "4")
    return directory, result, dataset


def test_collect_two_episodes_over_zenoh(two_episodes):
    directory, result, dataset = two_episodes
    metas = list(dataset.episodes())
    assert len(metas) == 2
    summary = json.loads((directory / "two" / "collect.json").read_text())
    assert summary["episodes"] == 2 and summary["committed"] == 2 and summary["real_time_factor"] > 0
    for meta in metas:
        # The strategy the operator played is stored with the episode, flat, with the hand-eye setting.
        assert meta.strategy["hand_eye"] is True and len(meta.strategy) > 1
        assert all(isinstance(v, (str, int, float, bool)) for v in meta.strategy.values())
        episode = dataset.load(meta.index)
        steps = len(episode)
        assert 70 <= steps <= 110, steps  # 4 s at 20 Hz, and the moments it takes to end it
        assert episode.arrays["action"].shape == (steps, 29)
        assert episode.arrays["observation.images.head_rgb"].shape == (steps, 32, 32, 3)
        assert episode.arrays["observation.images.head_depth"].shape[1:3] == (32, 32)
        # The operator moved the robot: the commanded upper body changes during the episode.
        assert np.ptp(episode.arrays["action"], axis=0).max() > 0.05
    assert metas[0].strategy != metas[1].strategy  # drawn per episode from its seed
    assert "episodes per minute" in result.stdout


def test_a_seed_gives_the_same_episode_bit_for_bit_and_no_hand_eye_fixes_the_head(two_episodes):
    directory, _, first = two_episodes
    _, again = collect(directory, "again", "--episodes", "1", "--seed", "5", "--max-episode-s", "3")
    _, fixed = collect(directory, "fixed", "--episodes", "1", "--seed", "5", "--max-episode-s", "3", "--no-hand-eye")
    a, b = first.load(0).arrays, again.load(0).arrays
    steps = 50  # both runs are longer; they end at different moments
    for name in ("observation.state", "action", "observation.images.head_rgb", "observation.images.head_depth"):
        assert np.array_equal(a[name][:steps], b[name][:steps]), name
    moving = a["observation.state"][:, UPPER_HEAD]
    still = fixed.load(0).arrays["observation.state"][:, UPPER_HEAD]
    assert np.ptp(moving, axis=0).max() > 0.05  # the head tracks the working hand
    assert np.ptp(still, axis=0).max() < 0.01
    assert fixed.episode_meta(0).strategy["hand_eye"] is False


def test_an_operator_that_vanishes_mid_motion_leaves_the_robot_holding_and_picks_the_episode_up_again(tmp_path, router):
    manifest = write_manifest(tmp_path / "m.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "dishwasher", "cameras": []}},
        {"name": "wbc", "kind": "wbc", "params": {"device_frame": "robot"}},
        {"name": "operator", "kind": "scripted_teleop", "params": {"task": "dishwasher"}},
    ])
    processes = {name: start_service(manifest, name) for name in ("sim", "wbc", "operator")}
    try:
        with client(router, "conductor") as bus:
            targets = bus.subscriber(TOPICS.cmd_upper, UpperBodyTargets, spec=SPEC)
            wait_for(lambda: targets.latest(), 90, what="the controller's first targets")
            time.sleep(1.0)  # the operator subscribes before the reset that starts its episode
            header = Header(seq=0, stamp_ns=time.time_ns(), producer="test", schema_version=SCHEMA_VERSION)
            [(_, started)] = wait_for(lambda: bus.request(TOPICS.sim_reset, ResetRequest(header=header, seed=2), timeout=5),
                                      30, what="the reset")
            start = targets.latest().message.position.copy()
            wait_for(lambda: np.abs(targets.latest().message.position - start).max() > 0.05, 30,
                     what="the operator to move an arm")
            processes["operator"].send_signal(signal.SIGKILL)  # mid-motion, nothing said
            processes["operator"].wait()
            time.sleep(0.6)  # past the 200 ms watchdog and the rate-limited settling
            held = targets.latest().message.position.copy()
            time.sleep(1.0)
            assert np.abs(targets.latest().message.position - held).max() < 1e-3
            [(_, stats)] = bus.query("chorus/services/local/wbc/stats")
            assert stats.custom["stale"] is True and stats.custom["watchdog_trips"] >= 1

            # Restarted, it picks up the running episode (its start went by long ago) instead of waiting
            # for the next reset.
            commands = bus.subscriber(TOPICS.teleop_command, TeleopCommand)
            processes["operator"] = start_service(manifest, "operator")
            wait_for(lambda: commands.latest(), 90, what="the restarted operator's commands")
            [(_, operator)] = bus.query("chorus/services/local/operator/stats")
            assert operator.custom["joined_episode"] == started.episode == operator.custom["episode"]
            assert operator.custom["episodes_played"] == 1 and operator.custom["phase"] != "waiting"
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.terminate()
                process.communicate(timeout=20)


def test_an_episode_s_default_fits_the_task_and_the_base(tmp_path):
    """Wiping on the walking policy takes 85-130 s (BENCHMARKS.md): its default leaves room for that; an
    explicit --max-episode-s wins, and a bad one is refused by name."""
    from episodes.stack import StackConfig

    def limit(**kwargs) -> float:
        return StackConfig(episodes=1, out=tmp_path, **kwargs).max_episode_s

    assert limit(task="dishwasher") == 60.0
    assert limit(task="wiping", kinematic_base=True) == 90.0
    assert limit(task="wiping") == 150.0
    assert limit(task="wiping", max_episode_s=20.0) == 20.0
    with pytest.raises(ValueError, match="--max-episode-s"):
        limit(task="wiping", max_episode_s=-1.0)
