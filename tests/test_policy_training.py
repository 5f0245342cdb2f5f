"""Training on synthetic episode datasets: Choice against BC on two equally likely modes, reproducibility
and resume, checkpoints without pickle, and errors that name the bad file."""

import json

import numpy as np
import pytest
import torch

from safetensors.torch import load_file

from policy_service.checkpoint import CheckpointError, export_policy, load_policy
from policy_service.modes import proposals_by_strategy
from policy_service.policy import Policy
from policy_service.synthetic import expected_action, write_two_mode_dataset
from policy_service.train import learning_rate, train
from robots import default_spec
from services.recording.episodes import DatasetError, DatasetReader, DatasetWriter
from tests.conftest import chorus
from tests.policy_helpers import tiny_config

SPEC = default_spec()
SEPARATION = 0.3  # the modes are +-d with d = 0.3 rad on every joint


def quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def two_modes(tmp_path_factory):
    return write_two_mode_dataset(tmp_path_factory.mktemp("two_modes") / "data", SPEC, episodes=40, steps=4,
                                  separation=SEPARATION)


def rms(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def test_bc_averages_two_modes_and_choice_puts_a_proposal_on_each_and_executes_one(two_modes, tmp_path):
    settings = dict(bc={"hidden": 128}, choice={"num_proposals": 2, "hidden": 128},
                    train={"epochs": 120, "lr": 3e-3, "batch_size": 32, "warmup_steps": 10, "ema_decay": 0.95,
                           "val_fraction": 0.0})
    for policy in ("bc", "choice"):
        train(two_modes, tmp_path / policy, tiny_config(policy, **settings), log=quiet, progress=False)
    bc, choice = Policy.load(tmp_path / "bc"), Policy.load(tmp_path / "choice")
    reader = DatasetReader(two_modes)
    states = [reader.load(i).arrays["observation.state"][0] for i in reader.episode_indices()[::2]]
    d = SEPARATION
    for state in states:  # every state was demonstrated once in each mode
        plus, minus = expected_action(state, 1, d), expected_action(state, -1, d)
        middle = (plus + minus) / 2
        observation = {"observation.state": state}
        averaged = bc.predict(observation).chunk
        assert rms(averaged, middle) < 0.25 * d and min(rms(averaged, plus), rms(averaged, minus)) > 0.75 * d
        prediction = choice.predict(observation)
        assert min(rms(p, plus) for p in prediction.proposals) < 0.25 * d
        assert min(rms(p, minus) for p in prediction.proposals) < 0.25 * d
        assert min(rms(prediction.chunk, plus), rms(prediction.chunk, minus)) < 0.25 * d
        assert rms(prediction.chunk, middle) > 0.75 * d
        assert np.array_equal(prediction.chunk, prediction.proposals[prediction.index])


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return write_two_mode_dataset(tmp_path_factory.mktemp("small") / "data", SPEC, episodes=6, steps=6,
                                  cameras={"head_rgb": "rgb", "head_depth": "depth"}, image_size=64)


CAMERAS = {"head_rgb": "rgb", "head_depth": "depth"}


def weights(run) -> dict[str, torch.Tensor]:
    return load_policy(run)[0].state_dict()


@pytest.mark.parametrize("policy", ["choice", "diffusion"])
def test_a_seed_makes_training_deterministic_and_resume_continues_exactly(small, tmp_path, policy):
    config = tiny_config(policy, cameras=CAMERAS, train={"warmup_steps": 0})  # the cosine decay spans both epochs
    full = train(small, tmp_path / "full", config, log=quiet, progress=False)
    again = train(small, tmp_path / "again", config, log=quiet, progress=False)
    assert full.metrics == [{**row, "train_seconds": full.metrics[i]["train_seconds"]} for i, row in enumerate(again.metrics)]

    def interrupt_after_first_epoch(line: str) -> None:  # as Ctrl-C would, once epoch 1 is checkpointed
        if line.startswith("epoch 1:"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(small, tmp_path / "split", config, log=interrupt_after_first_epoch, progress=False)
    resumed = train(small, tmp_path / "split", resume=True, log=quiet, progress=False)
    assert resumed.epochs == 2 and len(resumed.metrics) == 1
    reference = weights(tmp_path / "full")
    for run in ("again", "split"):
        assert all(torch.equal(reference[k], v) for k, v in weights(tmp_path / run).items()), run
    rows = [json.loads(line) for line in (tmp_path / "split" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2] and rows[1]["val_loss"] == full.metrics[1]["val_loss"]
    with pytest.raises(FileExistsError, match="already holds a run"):
        train(small, tmp_path / "full", config, log=quiet, progress=False)


def test_a_run_extended_on_a_grown_dataset_still_decays_its_rate_to_zero(small, tmp_path):
    config = tiny_config("choice", cameras=CAMERAS, train={"warmup_steps": 0, "epochs": 1})
    train(small, tmp_path / "run", config, log=quiet, progress=False)
    grown = write_two_mode_dataset(tmp_path / "grown", SPEC, episodes=12, steps=6, cameras=CAMERAS, image_size=64)
    lines = []
    train(grown, tmp_path / "run", resume=True, epochs=3, log=lines.append, progress=False)
    state = json.loads((tmp_path / "run" / "checkpoint.json").read_text())
    last_rate = state["optimizer"]["param_groups"][0]["lr"]
    # The cosine's last step, where the run ends, not a rate left mid-way by a schedule of 3 grown epochs.
    assert last_rate == pytest.approx(learning_rate(state["step"] - 1, state["step"], config))
    assert any(line.startswith("the learning rate goes on from") for line in lines)


def test_validation_reports_each_proposal_its_wins_and_the_score_quality(small, tmp_path):
    result = train(small, tmp_path / "run", tiny_config("choice", cameras=CAMERAS, choice={"num_proposals": 3}),
                   log=quiet, progress=False)
    row = result.metrics[-1]
    assert len(row["val_per_proposal_mse"]) == 3 and sum(row["val_win_rate"]) == pytest.approx(1.0)
    assert row["val_best_of_k_mse"] <= min(row["val_per_proposal_mse"]) + 1e-6
    assert row["val_random_choice_mse"] == pytest.approx(np.mean(row["val_per_proposal_mse"]), rel=1e-5)
    for key in ("val_mse", "val_mean_choice_mse", "val_score_mae", "val_score_corr", "val_score_picks_best"):
        assert np.isfinite(row[key]), key


def test_checkpoints_are_safetensors_and_json_and_rebuild_the_same_policy(small, tmp_path):
    train(small, tmp_path / "run", tiny_config("choice", cameras=CAMERAS), log=quiet, progress=False)
    run = tmp_path / "run"
    for stem in ("policy", "checkpoint"):
        raw = (run / f"{stem}.safetensors").read_bytes()
        header = int.from_bytes(raw[:8], "little")
        assert json.loads(raw[8:8 + header])  # the safetensors layout: a JSON header, then raw tensors
        assert b"\x80\x04" not in raw[:2] and json.loads((run / f"{stem}.json").read_text())
    meta = json.loads((run / "policy.json").read_text())
    assert meta["config"]["encoder"]["cameras"] == CAMERAS and meta["action_dims"] == {"action": 29}
    episode = DatasetReader(small).load(0)
    observation = {k: episode.arrays[k][0] for k in ("observation.state", "observation.images.head_rgb",
                                                      "observation.images.head_depth")}
    first, second = Policy.load(run).predict(observation), Policy.load(run).predict(observation)
    assert np.array_equal(first.chunk, second.chunk) and first.chunk.shape == (4, 29)
    (run / "policy.safetensors").unlink()
    with pytest.raises(CheckpointError, match="policy.safetensors: missing"):
        load_policy(run)


def test_missing_or_misshapen_data_is_named(tmp_path):
    writer = DatasetWriter(tmp_path / "data", SPEC)
    with writer.begin_episode("t", 20.0) as episode:
        for step in range(3):
            episode.append(step + 1, {"observation.state": np.zeros(29, np.float32), "action": np.zeros(29, np.float32),
                                      "observation.images.head_rgb": np.zeros((8, 8), np.float32)})
        episode.commit(True)
    with pytest.raises(DatasetError, match=r"observation.images.head_rgb.npy: expected an rgb camera: uint8 of "
                                           r"shape \[T, H, W, 3\]; got float32 \(3, 8, 8\)"):
        train(tmp_path / "data", tmp_path / "run", tiny_config("bc", cameras={"head_rgb": "rgb"}), log=quiet)
    with pytest.raises(DatasetError, match=r"observation.images.wrist: missing: the policy config needs it"):
        train(tmp_path / "data", tmp_path / "run", tiny_config("bc", cameras={"wrist": "depth"}), log=quiet)
    with pytest.raises(DatasetError, match="action.base: missing"):
        train(tmp_path / "data", tmp_path / "run", tiny_config("bc", action_keys=["action", "action.base"]), log=quiet)


def test_chorus_train_from_the_command_line(small, tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(json.dumps(tiny_config("bc").model_dump(mode="json")))  # proprioception only: quick
    result = chorus("train", "--policy", "bc", "--data", str(small), "--out", str(tmp_path / "run"),
                    "--config", str(config), "--no-progress", timeout=240)
    assert result.returncode == 0, result.stderr
    assert "epoch 2:" in result.stdout and (tmp_path / "run" / "policy.safetensors").exists()
    report = chorus("policy", "report", str(tmp_path / "run"), "--json")
    assert report.returncode == 0 and json.loads(report.stdout)[0]["policy"] == "bc"
    missing = chorus("train", "--policy", "bc", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "other"))
    assert missing.returncode == 1 and "nowhere: not a directory" in missing.stderr


def test_a_half_precision_export_is_half_the_size_keeps_the_statistics_and_acts_the_same(small, tmp_path):
    run, shipped = tmp_path / "run", tmp_path / "shipped"
    train(small, run, tiny_config("choice", cameras=CAMERAS), log=quiet, progress=False)
    export_policy(run, shipped, half=True, dataset="two modes")
    exported = load_file(shipped / "policy.safetensors")
    network, _ = load_policy(run)
    learned = dict(network.named_parameters())
    assert all(exported[k].dtype == (torch.float16 if k in learned else v.dtype) for k, v in network.state_dict().items())
    assert (shipped / "policy.safetensors").stat().st_size < 0.6 * (run / "policy.safetensors").stat().st_size
    assert json.loads((shipped / "policy.json").read_text())["dataset"] == "two modes"
    episode = DatasetReader(small).load(0)
    observation = {k: episode.arrays[k][0] for k in ("observation.state", "observation.images.head_rgb",
                                                      "observation.images.head_depth")}
    original, copy = Policy.load(run).predict(observation), Policy.load(shipped).predict(observation)
    assert copy.index == original.index and np.allclose(copy.chunk, original.chunk, atol=1e-2)
    result = chorus("policy", "export", str(run), "--out", str(tmp_path / "cli"), "--half", "--check-data", str(small),
                    timeout=240)
    assert result.returncode == 0, result.stderr
    assert "float16 weights" in result.stdout and "largest difference of an executed action" in result.stdout
    export_policy(run, tmp_path / "longer", execute_steps=3)  # a serving choice: the weights are the same
    assert Policy.load(tmp_path / "longer").config.execute_steps == 3
    with pytest.raises(CheckpointError, match="execute_steps must be in"):
        export_policy(run, tmp_path / "too_long", execute_steps=99)


def test_proposals_by_strategy_count_each_modes_winners_and_executed_proposals(small, tmp_path):
    train(small, tmp_path / "run", tiny_config("choice", cameras=CAMERAS), log=quiet, progress=False)
    rows = proposals_by_strategy(tmp_path / "run", small, "strategy", windows=8)
    assert set(rows) == {"mode_plus", "mode_minus"}
    for row in rows.values():
        assert row["episodes"] == 3 and row["windows"] == 8
        assert sum(row["wins"]) == pytest.approx(1.0) and sum(row["executed"]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="has no strategy field 'slot'; it has \\['strategy'\\]"):
        proposals_by_strategy(tmp_path / "run", small, "slot")
    train(small, tmp_path / "bc", tiny_config("bc"), log=quiet, progress=False)
    result = chorus("policy", "modes", str(tmp_path / "bc"), "--data", str(small), "--key", "strategy", timeout=120)
    assert result.returncode == 1 and "only the Choice Policy has proposals" in result.stderr
