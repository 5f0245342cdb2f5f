# Stage 9, after stage 8: the frozen arms welded in a new pose every episode, up to half-way from each
# joint's default to its limits (config.py, arm_pose_fraction). The operator holds the arms out at a task
# (the stack's simulator measures stand drift with the right arm held out, BENCHMARKS.md, Locomotion),
# and until now the legs had only carried them at the default pose.
env:
  arm_pose_fraction: 0.5
