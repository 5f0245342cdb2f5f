# Stage 3 of the shipped run: the policy steps now, but in place (the joint reference lifts the feet
# straight up, and its weight paid more than moving). The reference is lightened and velocity tracking
# made worth more than stepping, so that strides pay.
reward:
  gait: 0.5
  lin_vel: 2.5
  ang_vel: 1.2
