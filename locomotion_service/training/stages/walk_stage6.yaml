# Stage 6, after the first three (resume with --config; see BENCHMARKS.md, Further
# stages): after stage 5 the policy tracks well in the training simulator, but
# in the full simulator (1-2 ms steps) it vibrates: a stand command slides it 1-2 m in 10 s and the
# sim-to-sim yaw-rate error is 2 rad/s without a fall. Finer physics steps (2.5 ms, 4 substeps) show
# the chatter to training, and a heavier action-rate cost pays for smooth targets.
env:
  physics_dt: 0.0025
reward:
  action_rate: -0.4
