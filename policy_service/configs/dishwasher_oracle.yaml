# The oracle row of the dishwasher table: joint state and velocity plus the simulator's plate pose (privileged: a
# simulator's ground truth, never a default or shipped policy). The pipeline's upper bound: if this cannot
# pick the plate up, the problem is not vision. Cheap enough to train for many epochs on 2 cores.
encoder:
  cameras: {}
  state_keys: [observation.state, observation.state_velocity, observation.scene.plate]
  privileged: true
  state_noise: 0.01
train:
  epochs: 20
  batch_size: 128
  lr: 3.0e-4
  warmup_steps: 200
  ema_decay: 0.995
  threads: 1
  seed: 0
  start_windows: 10
  start_repeat: 20
