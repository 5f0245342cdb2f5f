# Stage 12, after stage 11: turning. Not part of the shipped run (locomotion_service/policies/walk is
# stage 11): tried, it did not turn better and fell again after stops (BENCHMARKS.md, Locomotion).
# The stage-11 policy stops without falling, but asked to turn on the spot at +0.4 / -0.4 rad/s it
# turns at +0.13 / -0.07 on the stack's simulator, and walking straight it drifts up to 0.16 rad/s: the
# operator's turn to the eraser's stand took 10-40 s. The instantaneous yaw-rate kernel (sigma 0.1) is
# spent on the pelvis's yaw rocking with each step, whatever the mean turn; here the yaw rate averaged
# over half a second is scored against the command as well.
reward:
  turn_rate: 0.8
  turn_rate_tau_s: 0.5
