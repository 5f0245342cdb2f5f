"""The observation encoder: each camera through its own image trunk, proprioception through a 3-layer MLP,
features concatenated into one vector.

RGB goes through a ResNet-18 whose BatchNorms are GroupNorms (batch statistics do not survive batch-1
inference, nor EMA weights), or a plain stack of 3x3 convolutions that keeps a finer feature map for
less compute, both trained from scratch, or through a frozen pretrained DINOv3 when its weights are on
disk. Depth goes through the same kind of trunk as RGB (never DINOv3). Each trunk ends in a spatial
softmax, which keeps *where* things are in the image (a global average would throw that away); its
keypoints are only as fine as the map it reads: ResNet-18 leaves 3x3 of a 96 px image, the default
conv stack 16x16 of a 64 px one.

In training (``module.train()``) an image may be shifted by a few pixels (random shift, as DrQ and
Diffusion Policy's crops do): the policy cannot key on exact pixel positions and must find the object.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policy_service.config import EncoderConfig

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
IMAGE_PREFIX = "observation.images."


def image_key(camera: str) -> str:
    return f"{IMAGE_PREFIX}{camera}"


def depth_in_metres(depth: np.ndarray) -> np.ndarray:
    """float32 metres from either depth encoding on the wire (float32 m, uint16 mm)."""
    if depth.dtype == np.uint16:
        return depth.astype(np.float32) / 1000.0
    return depth.astype(np.float32, copy=False)


def group_norm(channels: int) -> nn.GroupNorm:
    # 16 channels a group, as Diffusion Policy does when it replaces BatchNorm.
    return nn.GroupNorm(max(1, channels // 16), channels)


class BasicBlock(nn.Module):
    def __init__(self, inputs: int, outputs: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inputs, outputs, 3, stride, 1, bias=False)
        self.norm1 = group_norm(outputs)
        self.conv2 = nn.Conv2d(outputs, outputs, 3, 1, 1, bias=False)
        self.norm2 = group_norm(outputs)
        self.shortcut = nn.Identity() if stride == 1 and inputs == outputs else nn.Sequential(
            nn.Conv2d(inputs, outputs, 1, stride, bias=False), group_norm(outputs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.norm1(self.conv1(x)))
        y = self.norm2(self.conv2(y))
        return F.relu(y + self.shortcut(x))


class ResNet18GN(nn.Module):
    """ResNet-18 (four stages of two basic blocks) with GroupNorm; ``width`` channels in the first stage.
    Returns the last feature map, before any pooling."""

    def __init__(self, in_channels: int, width: int = 64) -> None:
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(in_channels, width, 7, 2, 3, bias=False), group_norm(width), nn.ReLU(),
                                  nn.MaxPool2d(3, 2, 1))
        stages, channels = [], width
        for index, out in enumerate((width, 2 * width, 4 * width, 8 * width)):
            stride = 1 if index == 0 else 2
            stages += [BasicBlock(channels, out, stride), BasicBlock(out, out, 1)]
            channels = out
        self.stages = nn.Sequential(*stages)
        self.out_channels = channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x))


class ConvTrunk(nn.Module):
    """3x3 convolutions with GroupNorm and ReLU, one stride a layer (2-2-1-1 by default: a 64 px image
    leaves a 16x16 map)."""

    def __init__(self, in_channels: int, channels: list[int], strides: list[int]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for out, stride in zip(channels, strides):
            layers += [nn.Conv2d(in_channels, out, 3, stride, 1, bias=False), group_norm(out), nn.ReLU()]
            in_channels = out
        self.layers = nn.Sequential(*layers)
        self.out_channels = in_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


def random_shift(images: torch.Tensor, pixels: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Each image [B, C, H, W] moved by up to ``pixels`` in x and y (edge-padded, cropped back)."""
    batch, _, height, width = images.shape
    padded = F.pad(images, (pixels, pixels, pixels, pixels), mode="replicate")
    device = images.device
    dx, dy = torch.randint(0, 2 * pixels + 1, (2, batch), generator=generator, device=device).unbind(0)
    rows = torch.arange(height, device=device).view(1, height, 1) + dy.view(batch, 1, 1)
    cols = torch.arange(width, device=device).view(1, 1, width) + dx.view(batch, 1, 1)
    index = torch.arange(batch, device=device).view(batch, 1, 1)
    return padded.permute(0, 2, 3, 1)[index, rows, cols].permute(0, 3, 1, 2)


class SpatialSoftmax(nn.Module):
    """Per keypoint channel, the softmax-weighted mean image position (x, y in [-1, 1])."""

    def __init__(self, channels: int, keypoints: int) -> None:
        super().__init__()
        self.project = nn.Conv2d(channels, keypoints, 1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        maps = self.project(features)
        batch, keypoints, height, width = maps.shape
        weights = torch.softmax(maps.flatten(2), dim=-1).view(batch, keypoints, height, width)
        ys = torch.linspace(-1.0, 1.0, height, device=maps.device)
        xs = torch.linspace(-1.0, 1.0, width, device=maps.device)
        x = (weights.sum(dim=2) * xs).sum(dim=-1)
        y = (weights.sum(dim=3) * ys).sum(dim=-1)
        return torch.cat([x, y], dim=1)


def _resize(images: torch.Tensor, size: int) -> torch.Tensor:
    if images.shape[-2:] == (size, size):
        return images
    return F.interpolate(images, size=(size, size), mode="bilinear", align_corners=False, antialias=True)


class CameraEncoder(nn.Module):
    """One camera from its raw frames (rgb uint8 [B, H, W, 3], depth float32 metres [B, H, W]) to features."""

    def __init__(self, kind: str, config: EncoderConfig) -> None:
        super().__init__()
        self.kind = kind
        self.size = config.image_size
        self.depth_max_m = config.depth_max_m
        self.shift_px = config.shift_px
        channels = 3 if kind == "rgb" else 1
        self.trunk = (ConvTrunk(channels, config.conv_channels, config.conv_strides) if config.trunk == "conv"
                      else ResNet18GN(channels, config.resnet_width))
        self.pool = SpatialSoftmax(self.trunk.out_channels, config.keypoints)
        self.head = nn.Sequential(nn.Linear(2 * config.keypoints, config.camera_features), nn.ReLU())
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def prepare(self, frames: torch.Tensor) -> torch.Tensor:
        if self.kind == "rgb":
            images = frames.permute(0, 3, 1, 2).float() / 255.0
            return (_resize(images, self.size) - self.mean) / self.std
        images = frames.float().clamp(0.0, self.depth_max_m).unsqueeze(1) / self.depth_max_m
        return _resize(images, self.size)

    def forward(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        images = self.prepare(frames)
        if self.training and self.shift_px:
            images = random_shift(images, self.shift_px, generator)
        return self.head(self.pool(self.trunk(images)))


class DinoV3Encoder(nn.Module):
    """A frozen DINOv3 ViT read from a local Hugging Face checkpoint directory (``transformers`` needed);
    its class token goes through a trained linear projection. The backbone stays in eval mode and
    receives no gradient; its weights are not copied into policy checkpoints (they point at the path)."""

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        try:
            from transformers import AutoModel
        except ImportError as error:
            raise ImportError("rgb_encoder dinov3 needs the transformers package: pip install -e '.[dinov3]'") from error
        backbone = AutoModel.from_pretrained(config.dinov3_path, local_files_only=True)
        backbone.requires_grad_(False)
        backbone.eval()
        object.__setattr__(self, "backbone", backbone)  # not a submodule: kept out of state_dict and optimizer
        patch = int(getattr(backbone.config, "patch_size", 16))
        self.size = max(patch, config.image_size // patch * patch)
        self.head = nn.Sequential(nn.Linear(backbone.config.hidden_size, config.camera_features), nn.ReLU())
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _apply(self, fn: Callable[[torch.Tensor], torch.Tensor], recurse: bool = True) -> DinoV3Encoder:
        # The backbone is no submodule, so .to(device) would leave it behind: move it along.
        self.backbone._apply(fn, recurse)
        return super()._apply(fn, recurse)

    def forward(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        images = (_resize(frames.permute(0, 3, 1, 2).float() / 255.0, self.size) - self.mean) / self.std
        with torch.no_grad():
            token = self.backbone(pixel_values=images).last_hidden_state[:, 0]
        return self.head(token)


class StateEncoder(nn.Module):
    def __init__(self, inputs: int, config: EncoderConfig) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(inputs, config.state_hidden), nn.ReLU(),
                                 nn.Linear(config.state_hidden, config.state_hidden), nn.ReLU(),
                                 nn.Linear(config.state_hidden, config.state_features))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.mlp(state)


class ObservationEncoder(nn.Module):
    """Every camera and the (already normalised) state the config names, concatenated into one feature."""

    def __init__(self, config: EncoderConfig, state_dim: int) -> None:
        super().__init__()
        self.cameras = nn.ModuleDict({
            name: DinoV3Encoder(config) if kind == "rgb" and config.rgb_encoder == "dinov3" else CameraEncoder(kind, config)
            for name, kind in config.cameras.items()})
        self.state = StateEncoder(state_dim, config) if config.state_keys else None
        self.camera_features = config.camera_features * len(config.cameras)
        self.features = self.camera_features + (config.state_features if self.state else 0)

    def forward(self, observation: dict[str, torch.Tensor], generator: torch.Generator | None = None) -> torch.Tensor:
        """One feature: the cameras' (the first ``camera_features`` values), then the state's."""
        parts = [encoder(observation[image_key(name)], generator) for name, encoder in self.cameras.items()]
        if self.state is not None:
            parts.append(self.state(observation["state"]))
        return torch.cat(parts, dim=-1)
