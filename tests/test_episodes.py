"""In-process episodes (episodes/): execution noise, demonstrations recorded with the recorder's arrays
plus the simulator's object poses, and a trained policy driving the controller in closed loop."""

from __future__ import annotations

import json

import av
import numpy as np
import pytest
from PIL import Image

from episodes.batch import DemoConfig, EvalConfig, evaluate_policy_episode, record_demonstration
from episodes.grid import GridConfig, play_job
from episodes.grid_ray import RayUnavailable, check_reachable
from episodes.noise import ExecutionNoise, NoiseConfig
from episodes.scene_filter import SceneCondition, matching_seeds, parse_condition
from policy_service.train import train
from robots import default_spec
from schemas.config_files import load_yaml_model
from services.recording.episodes import DatasetReader
from tests.conftest import ROOT, chorus
from tests.policy_helpers import tiny_config

SPEC = default_spec()
CAMERAS = ["head_rgb", "right_wrist_rgb"]


def test_execution_noise_is_a_smooth_offset_of_the_arms_only_at_its_stationary_size():
    noise = ExecutionNoise(SPEC, NoiseConfig(sigma_rad=0.02, tau_s=0.5), np.random.default_rng(0), 0.01)
    clean = np.zeros(len(SPEC.upper_body_indices))
    offsets = np.array([noise(clean) for _ in range(20_000)])
    moved = np.flatnonzero(np.abs(offsets).max(axis=0) > 0)
    assert list(moved) == list(noise.columns) and len(moved) == 14  # both arms, not the head or hands
    assert offsets[:, moved].std() == pytest.approx(0.02, rel=0.15)
    assert np.diff(offsets[:, moved], axis=0).std() < 0.25 * 0.02  # drifts over tau: small steps a tick
    silent = ExecutionNoise(SPEC, NoiseConfig(), np.random.default_rng(0), 0.01)
    assert silent(clean) is clean
    with pytest.raises(ValueError, match="not upper-body groups"):
        ExecutionNoise(SPEC, NoiseConfig(sigma_rad=0.01, groups=("left_leg",)), np.random.default_rng(0), 0.01)


@pytest.fixture(scope="module")
def short_demos(tmp_path_factory):
    """Two 3 s scripted dishwasher episodes with execution noise, kept although they cannot succeed."""
    out = tmp_path_factory.mktemp("demos") / "data"
    config = DemoConfig(task="dishwasher", out=out, cameras=CAMERAS, resolution=32, keep_failures=True,
                        max_episode_s=3.0, noise=NoiseConfig(sigma_rad=0.02))
    outcomes = [record_demonstration(config, seed) for seed in (7, 8)]
    return out, outcomes


def test_in_process_demonstrations_have_the_recorders_arrays_the_scene_and_the_clean_action(short_demos):
    out, outcomes = short_demos
    assert all(o.committed and not o.success for o in outcomes)
    reader = DatasetReader(out)
    episode = reader.load(reader.episode_indices()[0])
    meta = reader.episode_meta(reader.episode_indices()[0])
    arrays = episode.arrays
    assert len(episode) == 60  # 3 s at 20 Hz
    assert arrays["observation.state"].shape == (60, 29) and arrays["action"].shape == (60, 29)
    assert arrays["observation.images.head_rgb"].shape == (60, 32, 32, 3)
    assert arrays["observation.scene.plate"].shape == (60, 7)
    assert 0.45 < arrays["observation.scene.plate"][0, 0] < 0.50  # the plate's x on the table
    assert meta.source["noise_sigma_rad"] == 0.02 and meta.source["simulation_only"] == "observation.scene.*"
    assert meta.source["seed"] in (7, 8) and meta.strategy["hand_eye"] is True
    assert [e.kind for e in meta.events][0] == "episode_start" and meta.events[-1].kind == "episode_end"
    # The arms are executed off the recorded (clean) targets: the state lags the action by more than PD alone.
    arms = [list(SPEC.upper_body_indices).index(i) for i in SPEC.indices(("left_arm", "right_arm"))]
    gap = np.abs(arrays["observation.state"][20:, arms] - arrays["action"][19:-1, arms]).max()
    assert gap > 0.01


@pytest.fixture(scope="module")
def tiny_run(short_demos, tmp_path_factory):
    """A one-epoch Choice Policy on the short demonstrations: head camera at 32 px, state, velocity."""
    out, _ = short_demos
    config = tiny_config("choice", cameras={"head_rgb": "rgb"},
                         encoder={"state_keys": ["observation.state", "observation.state_velocity"],
                                  "trunk": "conv", "image_size": 32, "conv_channels": [8, 8], "conv_strides": [2, 1],
                                  "shift_px": 2, "state_noise": 0.02, "auxiliary_keys": ["observation.scene.plate"]},
                         train={"epochs": 1, "val_fraction": 0.5})
    run = tmp_path_factory.mktemp("tiny") / "run"
    result = train(out, run, config, log=lambda _: None, progress=False)
    assert "train_auxiliary_loss" in result.metrics[-1]
    return run


def test_a_trained_policy_drives_the_controller_in_process_and_bad_evals_are_refused(tiny_run, tmp_path):
    run = tiny_run
    outcome = evaluate_policy_episode(EvalConfig(task="dishwasher", policy=run, max_episode_s=1.0), 9)
    assert outcome.sim_s == pytest.approx(1.0) and not outcome.success
    assert len(outcome.chosen) == 10  # one Choice prediction every execute_steps (2) of 20 driver ticks
    report = tmp_path / "eval.json"
    ran = chorus("policy", "eval", str(run), "--in-process", "--episodes", "1", "--seed", "9",
                 "--max-episode-s", "0.5", "--report", str(report))
    assert ran.returncode == 0, ran.stderr
    assert json.loads(report.read_text())["outcomes"][0]["seed"] == 9
    refused = chorus("policy", "eval", str(run), "--in-process", "--ood", "sideways")
    assert refused.returncode != 0 and "--ood 'sideways'" in refused.stdout + refused.stderr
    noisy_bus = chorus("collect", "--noise", "0.01", "--out", str(tmp_path / "x"))
    assert noisy_bus.returncode != 0 and "--in-process" in noisy_bus.stdout + noisy_bus.stderr
    (tmp_path / "not_a_dataset").mkdir()
    (tmp_path / "not_a_dataset" / "notes.txt").write_text("mine")
    taken = chorus("collect", "--in-process", "--task", "reach", "--out", str(tmp_path / "not_a_dataset"))
    assert taken.returncode != 0 and "is not a dataset" in taken.stdout + taken.stderr
    assert [p.name for p in (tmp_path / "not_a_dataset").iterdir()] == ["notes.txt"]  # nothing written there


def test_policy_fit_measures_hand_errors_in_metres_by_chunk_step(tiny_run, short_demos, tmp_path):
    out, _ = short_demos
    ran = chorus("policy", "fit", str(tiny_run), "--data", str(out), "--stride", "20", "--json")
    assert ran.returncode == 0, ran.stderr
    fit = json.loads(ran.stdout)
    horizon = fit["horizon"]
    assert fit["episodes"] == 2 and fit["windows"] == 6  # 60 steps, every 20th, two episodes
    assert len(fit["median_m"]) == len(fit["p90_m"]) == horizon
    # One epoch of training on two 3 s episodes: centimetres off, not metres, and never negative.
    assert all(0.0 <= m <= p < 0.5 for m, p in zip(fit["median_m"], fit["p90_m"]))
    assert 0 <= fit["first_move_agrees"] <= 2
    # The tiny policy's auxiliary head was taught the plate's pose: how far its cameras place the plate.
    assert fit["auxiliary"]["key"] == "observation.scene.plate"
    assert 0.0 <= fit["auxiliary"]["median_m"] <= fit["auxiliary"]["p90_m"] and len(fit["auxiliary"]["axis_median_m"]) == 3
    held_out = json.loads(chorus("policy", "fit", str(tiny_run), "--data", str(out), "--stride", "20", "--held-out",
                                 "--json").stdout)
    assert held_out["episodes"] == 1 and held_out["windows"] == 3  # val_fraction 0.5 of two episodes
    blind = tmp_path / "blind"
    made = chorus("collect", "--in-process", "--episodes", "1", "--cameras", "none", "--max-episode-s", "0.5",
                  "--keep-failures", "--out", str(blind))
    assert made.returncode == 0, made.stderr
    refused = chorus("policy", "fit", str(tiny_run), "--data", str(blind))
    assert refused.returncode != 0 and "observation.images.head_rgb" in refused.stdout + refused.stderr


def test_policy_plot_draws_the_runs_curves_and_refuses_what_is_not_a_run(tiny_run, tmp_path):
    out = tmp_path / "curves.png"
    ran = chorus("policy", "plot", str(tiny_run), "--out", str(out))
    assert ran.returncode == 0, ran.stderr
    with Image.open(out) as image:
        assert image.format == "PNG" and image.size == (1500, 400)  # loss, validation, and the Choice heads
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metrics.jsonl").write_text('{"epoch": 1, "train_loss": 0.5}\nnot json\n')
    for run, message in ((tmp_path, "no metrics.jsonl"), (tmp_path / "broken", "metrics.jsonl:2: not an epoch's")):
        refused = chorus("policy", "plot", str(run), "--out", str(tmp_path / "x.png"))
        assert refused.returncode != 0 and message in refused.stdout + refused.stderr


def test_an_evaluation_grid_plays_each_cell_resumes_and_summarises(tiny_run, tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text(f"task: dishwasher\nepisodes: 2\nseed: 40\nmax_episode_s: 0.5\npolicies:\n  tiny: {tiny_run}\n"
                    "conditions: [in_distribution, head_best, select_mean, ood_colour]\n")
    results = tmp_path / "results.jsonl"
    ran = chorus("eval", str(grid), "--results", str(results), "--workers", "2")
    assert ran.returncode == 0, ran.stdout + ran.stderr
    lines = [json.loads(line) for line in results.read_text().splitlines()]
    assert sorted((r["condition"], r["seed"]) for r in lines) == sorted(
        (c, s) for c in ("in_distribution", "head_best", "select_mean", "ood_colour") for s in (40, 41))
    assert all(r["outcome"]["sim_s"] == pytest.approx(0.5) for r in lines)
    colour = [r["outcome"]["scene"] for r in lines if r["condition"] == "ood_colour"]
    assert all(scene["ood_kind"] == "colour" and scene["plate_colour"] == "green" for scene in colour)
    mse = json.loads((tiny_run / "metrics.jsonl").read_text().splitlines()[-1])["val_per_proposal_mse"]
    summary = json.loads(chorus("eval", str(grid), "--results", str(results), "--summary-only", "--json").stdout)
    assert [(row["condition"], row["episodes"]) for row in summary] == [
        ("in_distribution", 2), ("head_best", 2), ("select_mean", 2), ("ood_colour", 2)]
    assert summary[1]["head"] == int(np.argmin(mse))
    again = chorus("eval", str(grid), "--results", str(results), "--plot", str(tmp_path / "plots"))
    assert again.returncode == 0 and "8 of 8 episodes already played" in again.stdout
    drawn = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert drawn == ["choices_tiny_in_distribution.png", "choices_tiny_ood_colour.png", "stages.png"]
    assert len(results.read_text().splitlines()) == 8  # nothing played twice
    with results.open("a") as sink:
        sink.write('{"policy": "tiny", "condi')  # a line cut by a kill
    cut = chorus("eval", str(grid), "--results", str(results), "--summary-only")
    assert cut.returncode == 0 and "1 unreadable lines ignored" in cut.stdout
    for text, message in (("policies: {a: %s}\nconditions: [upside_down]\n" % tiny_run, "unknown conditions ['upside_down']"),
                          ("policies: {a: %s}\n" % (tmp_path / "none"), "not a run directory"),
                          ("policies: {}\n", "policies"), ("task: juggling\npolicies: {a: x}\n", "unknown task")):
        grid.write_text(text)
        refused = chorus("eval", str(grid), "--results", str(tmp_path / "other.jsonl"))
        assert refused.returncode != 0 and message in refused.stdout + refused.stderr, text


def test_a_grid_runs_on_a_local_ray_instance_as_in_process_and_films_its_first_episodes(tiny_run, tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text(f"task: dishwasher\nepisodes: 2\nseed: 40\nmax_episode_s: 0.5\nvideos: 1\n"
                    f"policies:\n  tiny: {tiny_run}\nconditions: [in_distribution]\n")
    results = tmp_path / "results.jsonl"
    ran = chorus("eval", str(grid), "--results", str(results), "--ray", "local", "--workers", "1", timeout=240)
    assert ran.returncode == 0, ran.stdout + ran.stderr
    assert "on Ray at local" in ran.stdout
    rows = {r["seed"]: r for r in map(json.loads, results.read_text().splitlines())}
    assert sorted(rows) == [40, 41] and "video" not in rows[41]
    # A Ray task plays the episode this process plays: same stages, same proposals chosen.
    here = evaluate_policy_episode(EvalConfig(task="dishwasher", policy=tiny_run, max_episode_s=0.5), 41)
    assert rows[41]["outcome"]["chosen"] == here.chosen and rows[41]["outcome"]["stages"] == here.stages
    assert rows[41]["outcome"]["scene"] == json.loads(json.dumps(here.scene))
    video = results.parent / rows[40]["video"]
    assert video.parent.name == "results_videos"
    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        assert (stream.width, stream.height) == (560, 268)  # head 240 px beside a 4:3 view, and the caption
        frames = [frame.to_ndarray(format="rgb24") for frame in container.decode(stream)]
    assert len(frames) == 10 + 20  # 0.5 s at 20 Hz, then the outcome held for a second
    assert frames[5][28:].std() > 10  # a scene, not a blank picture
    again = chorus("eval", str(grid), "--results", str(results), "--ray", "local")
    assert again.returncode == 0 and "2 of 2 episodes already played" in again.stdout
    assert len(results.read_text().splitlines()) == 2


def test_a_filmed_episode_in_this_process_comes_back_with_its_mp4(tiny_run, tmp_path):
    played = play_job(EvalConfig(task="dishwasher", policy=tiny_run, max_episode_s=0.3), 43, "tiny, seed 43")
    assert played.outcome.seed == 43 and played.video is not None
    (tmp_path / "rollout.mp4").write_bytes(played.video)
    with av.open(str(tmp_path / "rollout.mp4")) as container:
        assert sum(1 for _ in container.decode(video=0)) == 6 + 20  # 0.3 s at 20 Hz, then the outcome
    assert play_job(EvalConfig(task="dishwasher", policy=tiny_run, max_episode_s=0.3), 43, None).video is None


def test_the_operator_takes_over_from_a_policy_and_only_its_part_is_recorded(tiny_run, tmp_path):
    out = tmp_path / "corrections"
    config = DemoConfig(task="dishwasher", out=out, cameras=CAMERAS, resolution=32, keep_failures=True,
                        max_episode_s=2.5, takeover_from=tiny_run, takeover_window_s=(1.0, 1.0))
    outcome = record_demonstration(config, 11)
    assert outcome.committed and outcome.strategy["takeover_s"] == 1.0
    reader = DatasetReader(out)
    index = reader.episode_indices()[0]
    meta, arrays = reader.episode_meta(index), reader.load(index).arrays
    assert meta.source["takeover_s"] == 1.0 and meta.source["takeover_from"] == str(tiny_run)
    assert len(arrays["action"]) == 30  # 1.0-2.5 s at 20 Hz: the policy's second is not kept
    assert (arrays["timestamp_ns"][0] - meta.events[0].stamp_ns) / 1e9 == pytest.approx(1.0)
    # The operator drives after the takeover (the button switched the controller's source): past the
    # 0.5 s blend its arm moves toward the plate, where a policy left without commands would hold.
    arms = [list(SPEC.upper_body_indices).index(i) for i in SPEC.indices(("left_arm", "right_arm"))]
    assert np.abs(arrays["action"][-1, arms] - arrays["action"][12, arms]).max() > 0.02
    for bad, message in ((["--takeover-window", "5"], "expected START:END"),
                         (["--takeover-window", "9:3"], "takeover window must be"),
                         (["--cameras", "none"], "not recorded; add them to --cameras"),
                         (["--cameras", "head_rgb", "--resolution", "64"], "record with --resolution 32")):
        refused = chorus("collect", "--in-process", "--episodes", "1", "--out", str(tmp_path / "bad"),
                         "--takeover-from", str(tiny_run), *bad)
        assert refused.returncode != 0 and message in refused.stdout + refused.stderr
    missing = chorus("collect", "--in-process", "--out", str(tmp_path / "bad"), "--takeover-from", str(tmp_path / "no"))
    assert missing.returncode != 0 and "--takeover-from" in missing.stdout + missing.stderr
    on_bus = chorus("collect", "--takeover-from", str(tiny_run), "--out", str(tmp_path / "bad"))
    assert on_bus.returncode != 0 and "--in-process" in on_bus.stdout + on_bus.stderr


def test_pinned_strategies_and_camera_less_demonstrations(tmp_path):
    out = tmp_path / "data"
    ran = chorus("collect", "--in-process", "--task", "dishwasher", "--episodes", "1", "--seed", "3", "--cameras",
                 "none", "--max-episode-s", "1", "--keep-failures", "--out", str(out),
                 "--strategy", "slide_hand=left", "--strategy", "rack_slot=1")
    assert ran.returncode == 0, ran.stdout + ran.stderr
    reader = DatasetReader(out)
    index = reader.episode_indices()[0]
    assert reader.episode_meta(index).strategy["slide_hand"] == "left"
    assert reader.episode_meta(index).strategy["rack_slot"] == 1
    assert not [key for key in reader.load(index).arrays if key.startswith("observation.images.")]
    pinned = tmp_path / "pinned.yaml"
    pinned.write_text("rack_slot: 2\nslide_hand: right\n")
    out_file = tmp_path / "from_file"
    ran = chorus("collect", "--in-process", "--episodes", "1", "--seed", "3", "--cameras", "none", "--max-episode-s",
                 "0.5", "--keep-failures", "--out", str(out_file), "--strategy-file", str(pinned),
                 "--strategy", "rack_slot=0")
    assert ran.returncode == 0, ran.stdout + ran.stderr
    reader = DatasetReader(out_file)
    drawn = reader.episode_meta(reader.episode_indices()[0]).strategy
    assert drawn["slide_hand"] == "right" and drawn["rack_slot"] == 0  # --strategy overrides the file
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    for bad, message in ((["--strategy-file", str(tmp_path / "list.yaml")], "expected a mapping"),
                         (["--strategy", "grip=1"], "draws no strategy grip"),
                         (["--strategy", "rack_slot=two"], "rack_slot='two': must be of type int"),
                         (["--strategy", "rack_slot"], "expected KEY=VALUE")):
        refused = chorus("collect", "--in-process", "--episodes", "1", "--out", str(tmp_path / "bad"), *bad)
        assert refused.returncode != 0 and message in refused.stdout + refused.stderr


def test_seeds_from_an_earlier_report_records_only_its_successes_not_yet_in_the_dataset(tmp_path):
    out = tmp_path / "data"
    common = ("--cameras", "none", "--max-episode-s", "0.5", "--keep-failures", "--out", str(out))
    first = chorus("collect", "--in-process", "--episodes", "1", "--seed", "5", *common)
    assert first.returncode == 0, first.stdout + first.stderr
    report = tmp_path / "collect_seed3.json"
    report.write_text(json.dumps({"outcomes": [{"seed": 3, "success": True}, {"seed": 4, "success": False},
                                               {"seed": 5, "success": True}]}))
    ran = chorus("collect", "--in-process", "--seeds-from", str(report), *common)
    assert ran.returncode == 0, ran.stdout + ran.stderr
    reader = DatasetReader(out)
    assert sorted(meta.source["seed"] for meta in reader.episodes()) == [3, 5]  # 4 failed, 5 was recorded
    assert json.loads((out / "collect_seed3.json").read_text())["seeds_from"] == str(report)
    again = chorus("collect", "--in-process", "--seeds-from", str(report), *common)
    assert again.returncode == 0 and "already in" in again.stdout
    (tmp_path / "broken.json").write_text('{"outcomes": [{"seed": 3}]}')
    for bad, message in ((tmp_path / "broken.json", "not a collection report"), (tmp_path / "none.json", "No such file")):
        refused = chorus("collect", "--in-process", "--seeds-from", str(bad), *common)
        assert refused.returncode != 0 and message in refused.stdout + refused.stderr
    on_bus = chorus("collect", "--seeds-from", str(report), "--out", str(tmp_path / "bad"))
    assert on_bus.returncode != 0 and "--in-process" in on_bus.stdout + on_bus.stderr


def test_where_plays_only_the_seeds_whose_scene_draw_meets_every_condition(tmp_path):
    out = tmp_path / "data"
    common = ("--cameras", "none", "--max-episode-s", "0.5", "--keep-failures", "--out", str(out))
    ran = chorus("collect", "--in-process", "--episodes", "2", "--seed", "10", "--where", "plate_y<-0.05",
                 "--where", "plate_x>=0", *common)
    assert ran.returncode == 0, ran.stdout + ran.stderr
    reader = DatasetReader(out)
    recorded = [reader.episode_meta(i) for i in reader.episode_indices()]
    assert len(recorded) == 2 and all(meta.source["seed"] >= 10 for meta in recorded)
    expected = matching_seeds("dishwasher", 10, 2, [parse_condition("plate_y<-0.05")])
    assert sorted(meta.source["seed"] for meta in recorded) == expected
    report = json.loads((out / f"collect_seed{expected[0]}.json").read_text())
    assert report["where"] == ["plate_y<-0.05", "plate_x>=0"]
    for bad, message in ((["--where", "plate_y"], "expected KEY OP VALUE"),
                         (["--where", "bowl_y<0"], "draws no bowl_y"),
                         (["--where", "plate_y<-1"], "only 0 of seeds"),
                         (["--where", "plate_y<0", "--seeds-from", str(tmp_path / "r.json")], "give one")):
        refused = chorus("collect", "--in-process", "--episodes", "1", *common, *bad)
        assert refused.returncode != 0 and message in refused.stdout + refused.stderr, bad
    on_bus = chorus("collect", "--where", "plate_y<0", "--out", str(tmp_path / "bad"))
    assert on_bus.returncode != 0 and "--in-process" in on_bus.stdout + on_bus.stderr


def test_a_scene_condition_parses_numbers_and_text():
    assert parse_condition(" plate_y <= -0.09 ") == SceneCondition("plate_y", "<=", -0.09)
    assert parse_condition("plate_colour==red").holds({"plate_colour": "red"})
    assert not parse_condition("plate_x>0.5").holds({"plate_x": 0.47})
    with pytest.raises(ValueError, match="compares only with == or !="):
        parse_condition("plate_colour<red").holds({"plate_colour": "red"})


@pytest.mark.parametrize("grid_file", sorted((ROOT / "episodes" / "grids").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_grid_file_is_a_valid_grid(grid_file):
    grid = load_yaml_model(GridConfig, grid_file)
    assert grid.episodes >= 30 and grid.policies  # the paper's tables: at least 30 held-out seeds a cell


def test_grid_policy_names_are_plain_file_name_parts():
    with pytest.raises(ValueError, match=r"policy names \['a/b'\]: use letters"):
        GridConfig(policies={"a/b": "runs/x", "ok_1.2-b": "runs/y"})


def test_a_ray_address_that_is_not_one_or_answers_nothing_is_refused_at_once():
    for address, message in (("nonsense", "give ray://HOST:PORT"), ("ray://127.0.0.1:1", "nothing answers at 127.0.0.1:1"),
                             ("127.0.0.1:1", "nothing answers at 127.0.0.1:1")):
        with pytest.raises(RayUnavailable, match=message):
            check_reachable(address)
