# Stage 7, after the first six: the robot's real weight. Stages 1-6 trained a robot whose frozen upper
# body (266 N of its 539 N) was held up from outside by its gravity compensation (config.py,
# upper_body_weightless); on the simulator, which carries the whole weight on the legs, the stage-6
# policy falls in 8 of the evaluation grid's 10 commands.
env:
  upper_body_weightless: false
  freeze_waist: true
