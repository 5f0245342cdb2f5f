"""What a policy is: its observation encoder, its action head (Choice, BC or Diffusion), the action chunk,
and how it is trained. One pydantic model, stored in every checkpoint, so a checkpoint rebuilds itself."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.config_files import load_yaml_model

PolicyKind = Literal["choice", "bc", "diffusion"]
CameraKind = Literal["rgb", "depth"]
# Arrays only a simulator knows (object poses): never a default input; reading one makes a policy privileged.
SIMULATION_ONLY_PREFIX = "observation.scene."


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class EncoderConfig(_Strict):
    """The observation encoder. The defaults keep the whole Choice Policy inside half a 20 Hz tick on one
    CPU thread (BENCHMARKS.md, `chorus bench policy`): the head RGB-D camera at 96x96, each image through
    a ResNet-18-GN of width 24 (ResNet-18 has 64: several times the cost), plus proprioception."""

    cameras: dict[str, CameraKind] = Field(
        default={"head_rgb": "rgb", "head_depth": "depth"},
        description="camera name -> kind; each is read from observation.images.<name>")
    state_keys: list[str] = Field(default=["observation.state"], description="proprioception arrays, concatenated")
    image_size: int = Field(default=96, ge=32, le=512,
                            description="frames are resized to this square size; resnet18_gn downsamples 32x, conv "
                                        "by the product of its strides, and the spatial softmax needs a map of at "
                                        "least 2x2")
    trunk: Literal["resnet18_gn", "conv"] = Field(
        default="resnet18_gn", description="image trunk: a ResNet-18 with GroupNorm, or a plain stack of 3x3 "
                                           "convolutions (conv_channels, conv_strides) that keeps a finer feature map")
    resnet_width: int = Field(default=24, ge=8, le=128, description="channels of the first stage (64 in ResNet-18)")
    conv_channels: list[int] = Field(default=[32, 32, 64, 64], min_length=1, description="conv trunk: channels per layer")
    conv_strides: list[int] = Field(default=[2, 2, 1, 1], min_length=1, description="conv trunk: stride per layer")
    shift_px: int = Field(default=0, ge=0, le=32,
                          description="training only: each image is shifted by up to this many pixels (edge-padded, "
                                      "then cropped back), a random shift per sample")
    state_noise: float = Field(default=0.0, ge=0.0,
                               description="training only: Gaussian noise of this std (robot units, rad) added to the "
                                           "proprioception, so the next action cannot be read off the current state")
    state_dropout: float = Field(default=0.0, ge=0.0, lt=1.0,
                                 description="training only: the share of samples whose proprioception is replaced "
                                             "by its training mean, so the policy must also act from its cameras")
    auxiliary_keys: list[str] = Field(
        default=[], description="arrays the camera features must predict in training (say the simulator's "
                                "observation.scene.plate): a supervision signal that teaches the trunk to find the "
                                "object; never an input, not needed to serve the policy")
    auxiliary_weight: float = Field(default=1.0, ge=0.0, description="weight of the auxiliary regression loss")
    privileged: bool = Field(default=False, description="must be set to read simulation-only arrays "
                                                        f"({SIMULATION_ONLY_PREFIX}*) as inputs: an oracle, never shipped "
                                                        "as a default policy")
    camera_features: int = Field(default=64, ge=8, description="features per camera")
    keypoints: int = Field(default=32, ge=4, description="spatial-softmax keypoints per camera")
    state_hidden: int = Field(default=256, ge=8)
    state_features: int = Field(default=64, ge=8)
    depth_max_m: float = Field(default=3.0, gt=0, description="depth is clipped to [0, this] and scaled to [0, 1]")
    rgb_encoder: Literal["resnet18_gn", "dinov3"] = Field(
        default="resnet18_gn", description="dinov3: a frozen pretrained ViT read from dinov3_path")
    dinov3_path: str | None = Field(
        default=None, description="local directory of a DINOv3 checkpoint in Hugging Face format "
                                  "(config.json + model.safetensors)")

    @model_validator(mode="after")
    def _dinov3_needs_weights(self) -> EncoderConfig:
        if self.rgb_encoder == "dinov3" and not self.dinov3_path:
            raise ValueError("rgb_encoder dinov3 needs dinov3_path: a local directory with the checkpoint")
        if not self.cameras and not self.state_keys:
            raise ValueError("the encoder needs at least one camera or one state array")
        if len(self.conv_channels) != len(self.conv_strides):
            raise ValueError(f"conv_channels has {len(self.conv_channels)} layers, conv_strides "
                             f"{len(self.conv_strides)}: one stride a layer")
        hidden = [k for k in self.state_keys if k.startswith(SIMULATION_ONLY_PREFIX)]
        if hidden and not self.privileged:
            raise ValueError(f"state_keys {hidden} are simulation-only (the simulator's object poses); a policy that "
                             "reads them is an oracle: set encoder.privileged: true to train one")
        if self.auxiliary_keys and not self.cameras:
            raise ValueError("auxiliary_keys are predicted from the camera features: the encoder has no camera")
        return self


class ChoiceConfig(_Strict):
    num_proposals: int = Field(default=5, ge=1, description="K")
    hidden: int = Field(default=1024, ge=8, description="width of the two-layer proposal and score MLPs")
    wta_epsilon: float = Field(
        default=0.0, ge=0.0, lt=1.0,
        description="relaxed winner-takes-all: losers share this weight of the action loss (0: hard WTA)")
    min_win_share: float = Field(
        default=0.0, ge=0.0, lt=1.0,
        description="at inference, proposals that won less than this share of the last training epoch's samples "
                    "are never selected (heads that never win never learn; 0: every head may be selected)")
    score_target: Literal["mse", "log_mse"] = Field(
        default="mse",
        description="what the scores regress: each proposal's MSE (the paper), or its logarithm, which weighs a "
                    "choice between two small errors (which arm starts, say) as much as one between large ones")
    score_weight: float = Field(default=1.0, gt=0.0, description="weight of the score loss beside the action loss")


class BCConfig(_Strict):
    hidden: int = Field(default=1024, ge=8)


class DiffusionConfig(_Strict):
    train_steps: int = Field(default=100, ge=2, description="DDPM diffusion steps (squared-cosine schedule)")
    down_dims: list[int] = Field(default=[64, 128, 256], min_length=1)
    kernel_size: int = Field(default=5, ge=1)
    groups: int = Field(default=8, ge=1, description="GroupNorm groups in the U-Net")
    step_embedding: int = Field(default=128, ge=8)
    sampler: Literal["ddpm", "ddim"] = Field(default="ddim", description="inference sampler")
    sampler_steps: int = Field(default=10, ge=1, description="DDIM steps (DDPM always takes train_steps)")


class TrainConfig(_Strict):
    epochs: int = Field(default=100, ge=1)
    batch_size: int = Field(default=64, ge=1)
    lr: float = Field(default=1e-4, gt=0)
    weight_decay: float = Field(default=1e-6, ge=0)
    warmup_steps: int = Field(default=200, ge=0)
    grad_clip: float = Field(default=1.0, gt=0)
    ema_decay: float = Field(default=0.999, ge=0, lt=1)
    window_stride: int = Field(default=1, ge=1, le=100,
                               description="an epoch visits every k-th window (a different one each epoch): consecutive "
                                           "20 Hz windows are nearly the same sample")
    idle_rad: float | None = Field(
        default=1e-3, ge=0.0,
        description="training skips each episode's still start: the windows whose executed actions all stay "
                    "within this of the first action (a demonstrator's reaction time before the first move). A "
                    "policy cannot tell the first still moment from the last, so such windows teach it to wait "
                    "forever; none: keep every window")
    start_windows: int = Field(
        default=0, ge=0,
        description="each episode's first this many windows (from its first move) are visited start_repeat times "
                    "an epoch: in them alone the policy decides what the rest of the episode follows (which hand "
                    "starts, say), and they are a small share of all windows")
    start_repeat: int = Field(default=1, ge=1, le=100, description="visits of each start window an epoch")
    val_fraction: float = Field(default=0.1, ge=0, lt=1, description="share of episodes held out (at least one)")
    max_val_samples: int = Field(default=512, ge=1)
    seed: int = Field(default=0, ge=0)
    threads: int | None = Field(default=None, ge=1, description="torch threads; none: torch's default")


class PolicyConfig(_Strict):
    policy: PolicyKind = "choice"
    encoder: EncoderConfig = EncoderConfig()
    action_keys: list[str] = Field(default=["action"], min_length=1,
                                   description="concatenated; add action.base for the base command")
    horizon: int = Field(default=16, ge=1, description="T: steps of a predicted action chunk")
    execute_steps: int = Field(default=8, ge=1, description="N: steps of a chunk executed before predicting again")
    relative_actions: bool = Field(
        default=False,
        description="predict the upper-body targets of a chunk relative to the joint positions observed at its "
                    "start (observation.state), normalised by the range of those offsets: a 2 cm push is then "
                    "a large signal instead of a small change of an absolute pose, and copying the current "
                    "state is no longer a good guess")
    temporal_ensemble: float | None = Field(
        default=None, ge=0, description="predict every tick and average the chunks that cover it with weights "
                                        "exp(-m i), i = 0 the oldest (as ACT does), m this value; "
                                        "none: execute N steps, then predict again")
    choice: ChoiceConfig = ChoiceConfig()
    bc: BCConfig = BCConfig()
    diffusion: DiffusionConfig = DiffusionConfig()
    train: TrainConfig = TrainConfig()

    @model_validator(mode="after")
    def _chunk(self) -> PolicyConfig:
        if self.execute_steps > self.horizon:
            raise ValueError(f"execute_steps {self.execute_steps} exceeds horizon {self.horizon}")
        if self.relative_actions and (self.encoder.state_keys[:1] != ["observation.state"] or self.action_keys[0] != "action"):
            raise ValueError("relative_actions predicts 'action' relative to 'observation.state': both must come first "
                             f"(state_keys {self.encoder.state_keys}, action_keys {self.action_keys})")
        return self

    @classmethod
    def load(cls, path: str | Path) -> PolicyConfig:
        """A YAML (or JSON) file of the fields to change; errors name the file and the field."""
        return load_yaml_model(cls, path)
