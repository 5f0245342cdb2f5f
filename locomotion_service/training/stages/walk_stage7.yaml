# Stage 7, after the first six: the robot's real weight. Stages 1-6 trained a robot whose frozen upper
# body (266 N of its 539 N) was held up from outside by its gravity compensation (config.py,
# upper_body_weightless). On the whole weight (the simulator's, and now the training model's), the stage-6
# policy falls in 9 of the evaluation grid's 10 commands in the training simulator and in 36 of 40 in the
# stack's (`chorus locomotion eval`, BENCHMARKS.md, Locomotion).
env:
  upper_body_weightless: false
  freeze_waist: true
