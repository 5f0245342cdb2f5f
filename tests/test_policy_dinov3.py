"""The frozen DINOv3 RGB encoder, read from a local checkpoint directory in Hugging Face format. The test
writes a tiny randomly initialised DINOv3 there (real weights are a download the tests cannot make)."""

import numpy as np
import pytest
import torch

from policy_service.config import PolicyConfig
from policy_service.network import PolicyNetwork

transformers = pytest.importorskip("transformers")


@pytest.fixture(scope="module")
def dinov3_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("dinov3")
    config = transformers.DINOv3ViTConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=1,
                                          num_attention_heads=2, patch_size=16, image_size=64)
    torch.manual_seed(0)
    transformers.DINOv3ViTModel(config).save_pretrained(directory)
    return directory


def test_dinov3_encodes_rgb_frozen_and_stays_out_of_the_checkpoint(dinov3_dir):
    config = PolicyConfig.model_validate({
        "policy": "bc", "horizon": 4, "execute_steps": 2, "bc": {"hidden": 32},
        "encoder": {"cameras": {"head_rgb": "rgb"}, "rgb_encoder": "dinov3", "dinov3_path": str(dinov3_dir),
                    "image_size": 64, "state_hidden": 16, "state_features": 8, "camera_features": 8}})
    network = PolicyNetwork(config, state_dim=29, action_dim=29)
    encoder = network.encoder.cameras["head_rgb"]
    assert not any(k.startswith("encoder.cameras.head_rgb.backbone") for k in network.state_dict())
    assert all(not p.requires_grad for p in encoder.backbone.parameters())
    rng = np.random.default_rng(0)
    frames = torch.from_numpy(rng.integers(0, 256, (2, 80, 80, 3), dtype=np.uint8))
    observation = {"state": torch.zeros(2, 29), "observation.images.head_rgb": frames}
    before = {k: v.clone() for k, v in encoder.backbone.state_dict().items()}
    network.train()
    loss = network.loss(observation, torch.zeros(2, 4, 29), torch.ones(2, 4, dtype=torch.bool)).total
    loss.backward()
    assert encoder.head[0].weight.grad is not None  # the projection learns
    assert all(torch.equal(before[k], v) for k, v in encoder.backbone.state_dict().items())
    assert not encoder.backbone.training  # eval mode whatever the policy's mode
    changed = {**observation, "observation.images.head_rgb": 255 - frames}
    assert not torch.allclose(network.act(changed).chunk, network.act(observation).chunk)


def test_dinov3_without_a_path_is_refused():
    with pytest.raises(ValueError, match="dinov3 needs dinov3_path"):
        PolicyConfig.model_validate({"encoder": {"rgb_encoder": "dinov3"}})


def test_moving_the_network_moves_the_backbone_that_is_no_submodule(dinov3_dir):
    config = PolicyConfig.model_validate({
        "policy": "bc", "horizon": 4, "execute_steps": 2, "bc": {"hidden": 32},
        "encoder": {"cameras": {"head_rgb": "rgb"}, "rgb_encoder": "dinov3", "dinov3_path": str(dinov3_dir),
                    "image_size": 64, "state_hidden": 16, "state_features": 8, "camera_features": 8}})
    network = PolicyNetwork(config, state_dim=29, action_dim=29).to("meta")  # as .to("cuda") would
    backbone = network.encoder.cameras["head_rgb"].backbone
    assert {p.device.type for p in backbone.parameters()} == {"meta"}
    assert not any(k.startswith("encoder.cameras.head_rgb.backbone") for k in network.state_dict())
