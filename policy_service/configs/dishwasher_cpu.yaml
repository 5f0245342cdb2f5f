# The dishwasher runs BENCHMARKS.md reports: the default networks with a schedule sized for a 2-core CPU
# (about 1,950 steps of batch 64 in 8 epochs): a higher learning rate and a shorter average than the
# defaults, which assume a GPU and hundreds of epochs.
train:
  epochs: 8
  lr: 3.0e-4
  warmup_steps: 100
  ema_decay: 0.995
  threads: 1
  seed: 0
