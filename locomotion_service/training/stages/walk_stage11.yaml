# Stage 11, after stage 10: stops. On the stack's simulator the stage-10 policy fell in 14 of 36 stops
# (the evaluation's stopping measure), 1.3-2 s after the stand command: its feet left on their edges, it
# leaned away over them without a step. Here the commands change every 2.5 s instead of 4 and 40 % of
# them are stand commands (twice the walk-to-stand transitions), a fall 1.5 s after its cause is
# weighed twice as far ahead (gamma 0.995: a 2 s horizon at 100 Hz instead of 1 s), and the physics
# steps at the simulator's 2 ms.
env:
  physics_dt: 0.002
  command_resample_s: 2.5
  stand_probability: 0.4
ppo:
  gamma: 0.995
