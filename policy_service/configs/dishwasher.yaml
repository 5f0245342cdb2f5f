# The dishwasher recipe for 2 CPU cores: the paper's inputs (head RGB and both wrist cameras, 29-d
# proprioception) at 64 px through a plain conv trunk that leaves a 16x16 map for the spatial softmax
# (ResNet-18's 3x3 map at 96 px gave keypoints stuck at the corners); the joints' velocity (one frame of
# positions cannot tell a stroke from the way back); random shifts; proprioception noise against the
# next-target-equals-current-position shortcut; the simulator's plate pose as a training-only auxiliary
# target of the camera features (never an input); every 3rd window an epoch; each episode's first 10 windows
# (where the policy decides which hand starts the slide) 20 times an epoch.
encoder:
  cameras: {head_rgb: rgb, left_wrist_rgb: rgb, right_wrist_rgb: rgb}
  state_keys: [observation.state, observation.state_velocity]
  trunk: conv
  image_size: 64
  conv_channels: [32, 32, 64, 64]
  conv_strides: [2, 2, 1, 1]
  shift_px: 4
  state_noise: 0.02
  auxiliary_keys: [observation.scene.plate]
  auxiliary_weight: 1.0
train:
  epochs: 5
  batch_size: 64
  lr: 5.0e-4
  warmup_steps: 200
  ema_decay: 0.995
  window_stride: 3
  threads: 1
  seed: 0
  start_windows: 10
  start_repeat: 20
