# Stage 10, after stage 9: the simulator's friction model, elliptic cones with impratio 10 (config.py,
# friction_cone, impratio). On the stack's simulator the stage-9 policy often falls in the second after
# it stops walking (the evaluation's stopping measure, BENCHMARKS.md, Locomotion), far less when only
# the cones are made pyramidal.
env:
  friction_cone: elliptic
  impratio: 10.0
