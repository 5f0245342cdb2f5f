"""Where a policy trains and runs (``--device``): the CPU default trains and predicts as before, a missing GPU
is a one-line refusal before any data is read, checkpoints are CPU tensors, and every tensor the network
makes follows its device. There is no GPU here: the last is checked on torch's "meta" device, where an
operation between a meta tensor and a CPU tensor fails as one between a CUDA and a CPU tensor would."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from policy_service.device import DeviceError, resolve_device
from policy_service.network import PolicyNetwork
from policy_service.policy import Policy
from policy_service.synthetic import write_two_mode_dataset
from policy_service.train import train
from robots import default_spec
from services.recording.episodes import DatasetReader
from tests.conftest import chorus
from tests.policy_helpers import tiny_config

CAMERAS = {"head_rgb": "rgb", "head_depth": "depth"}
# Every path that draws or builds a tensor inside the network: image shifts, state noise and dropout,
# relative actions, the auxiliary head.
AUGMENTED = dict(encoder={"cameras": CAMERAS, "shift_px": 2, "state_noise": 0.03, "state_dropout": 0.3},
                 relative_actions=True)
no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")


def quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return write_two_mode_dataset(tmp_path_factory.mktemp("small") / "data", default_spec(), episodes=6, steps=6,
                                  cameras=CAMERAS, image_size=64)


def first_observation(data) -> dict[str, np.ndarray]:
    episode = DatasetReader(data).load(0)
    return {k: episode.arrays[k][1] for k in ("observation.state", "observation.images.head_rgb",
                                              "observation.images.head_depth")}


def test_cpu_training_records_its_device_and_saves_a_checkpoint_that_predicts_on_the_cpu(small, tmp_path):
    config = tiny_config("choice", **AUGMENTED)
    explicit = train(small, tmp_path / "cpu", config, log=quiet, progress=False, device="cpu")
    default = train(small, tmp_path / "default", config, log=quiet, progress=False)
    assert [{**r, "train_seconds": 0} for r in explicit.metrics] == [{**r, "train_seconds": 0} for r in default.metrics]
    rows = [json.loads(line) for line in (tmp_path / "cpu" / "metrics.jsonl").read_text().splitlines()]
    assert [r["device"] for r in rows] == ["cpu", "cpu"]
    for stem in ("policy", "checkpoint"):
        assert {t.device.type for t in load_file(tmp_path / "cpu" / f"{stem}.safetensors").values()} == {"cpu"}
    observation = first_observation(small)
    for selection in ("score", "random", "mean"):
        on_cpu = Policy.load(tmp_path / "cpu", selection=selection, seed=3, device="cpu").predict(observation)
        plain = Policy.load(tmp_path / "default", selection=selection, seed=3).predict(observation)
        assert on_cpu.chunk.shape == (4, 29) and np.array_equal(on_cpu.chunk, plain.chunk)
        assert np.array_equal(on_cpu.proposals, plain.proposals) and on_cpu.index == plain.index


def test_device_names_resolve_and_a_missing_gpu_is_named(monkeypatch):
    assert resolve_device("cpu") == torch.device("cpu")
    for name in ("tpu", "cuda:x", "gpu"):
        with pytest.raises(DeviceError, match="choose cpu, cuda, cuda:N, or auto"):
            resolve_device(name)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    for name in ("cuda", "cuda:1"):
        with pytest.raises(DeviceError, match=rf"device '{name}': no CUDA device is available "
                                              r"\(torch.cuda.is_available\(\) is False"):
            resolve_device(name)


@no_cuda
def test_chorus_train_on_cuda_without_a_gpu_fails_at_once_in_one_line(tmp_path):
    result = chorus("train", "--device", "cuda", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "run"))
    assert result.returncode == 1 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    # Refused before the dataset is read: the missing directory is never reached.
    assert len(lines) == 1 and lines[0].startswith("error: device 'cuda': no CUDA device is available"), result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("policy", ["choice", "bc", "diffusion"])
def test_every_tensor_of_the_forward_and_loss_paths_follows_the_network_device(policy):
    config = tiny_config(policy, **AUGMENTED)
    network = PolicyNetwork(config, state_dim=29, action_dim=29, auxiliary_dim=3, relative_dim=29).to("meta")
    assert network.device.type == "meta"
    batch = 3
    observation = {"state": torch.zeros(batch, 29, device="meta"),
                   "observation.images.head_rgb": torch.zeros(batch, 64, 64, 3, dtype=torch.uint8, device="meta"),
                   "observation.images.head_depth": torch.zeros(batch, 64, 64, device="meta")}
    action, valid = torch.zeros(batch, 4, 29, device="meta"), torch.ones(batch, 4, dtype=torch.bool, device="meta")
    network.train()
    terms = network.loss(observation, action, valid, auxiliary=torch.zeros(batch, 3, device="meta"))
    assert terms.total.device.type == "meta"
    network.eval()
    for selection in (("score", "random", "mean", "head") if policy == "choice" else ("score",)):
        assert network.act(observation, selection).chunk.device.type == "meta"
