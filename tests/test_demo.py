"""A trained policy driving the whole stack in lockstep: `chorus demo` leaves its video, dataset and
outcome, `chorus policy eval` scores it in closed loop; who drives and how are checked choices."""

import json

import pytest

from policy_service.synthetic import write_two_mode_dataset
from policy_service.train import train
from robots import default_spec
from services.recording.episodes import DatasetReader
from tests.conftest import chorus, free_port
from tests.policy_helpers import tiny_config

pytestmark = pytest.mark.integration
CAMERAS = {"head_rgb": "rgb", "head_depth": "depth"}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("policy")
    data = write_two_mode_dataset(root / "data", default_spec(), episodes=4, steps=6, cameras=CAMERAS, image_size=64)
    train(data, root / "run", tiny_config("choice", cameras=CAMERAS), log=lambda _: None, progress=False)
    return root / "run"


def test_a_trained_policy_drives_the_demo_and_leaves_video_dataset_and_outcome(tiny_run, tmp_path):
    out = tmp_path / "demo"
    result = chorus("demo", "--policy", str(tiny_run), "--max-episode-s", "2", "--out", str(out),
                    timeout=300)  # no --port: the router's is drawn
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / "demo.json").read_text())
    assert summary["episodes"] == 1 and summary["outcomes"][0]["end"] == "time limit"
    assert summary["driver"].startswith("policy") and summary["video_frames"] > 10
    assert (out / "demo.mp4").read_bytes()[4:8] == b"ftyp"  # an MP4 container
    [meta] = DatasetReader(out / "dataset").episodes()
    assert meta.strategy["driver"] == "policy:policy@v1"


def test_policy_eval_plays_episodes_in_closed_loop_with_an_ablation(tiny_run, tmp_path):
    report = tmp_path / "eval.json"
    result = chorus("policy", "eval", str(tiny_run), "--episodes", "1", "--max-episode-s", "2", "--selection", "mean",
                    "--port", str(free_port()), "--report", str(report), timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads(report.read_text())
    assert summary["episodes"] == 1 and summary["successes"] == 0 and summary["selection"] == "mean"
    assert summary["sim_s"] >= 2.0 and set(summary["stages"]) == {"pickup", "handover", "insertion"}


def test_policy_eval_in_real_time(tiny_run, tmp_path):
    report = tmp_path / "eval.json"
    result = chorus("policy", "eval", str(tiny_run), "--realtime", "--episodes", "1", "--max-episode-s", "2",
                    "--report", str(report), timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads(report.read_text())
    assert summary["timing"] == "realtime" and summary["episodes"] == 1 and summary["sim_s"] >= 2.0


def test_who_drives_and_how_are_checked_before_anything_starts(tiny_run, tmp_path):
    both = chorus("demo", "--scripted", "--policy", str(tiny_run), "--out", str(tmp_path / "demo"))
    assert both.returncode == 2 and "--scripted and --policy both choose who drives" in both.stderr
    wrong = chorus("policy", "eval", str(tiny_run), "--selection", "best")
    assert wrong.returncode == 2 and "--selection 'best': choose from score, random, mean, head" in wrong.stderr
    fast = chorus("policy", "eval", str(tiny_run), "--inference", "fast")
    assert fast.returncode == 2 and "--inference 'fast': choose sync or async" in fast.stderr
    for option in ("--inference async", "--realtime"):
        in_process = chorus("policy", "eval", str(tiny_run), "--in-process", *option.split())
        assert in_process.returncode == 2 and "--inference and --realtime are the policy service's" in in_process.stderr
    missing = chorus("policy", "eval", str(tmp_path))
    assert missing.returncode == 2 and "not a policy directory" in missing.stderr
