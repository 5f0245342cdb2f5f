# Stage 1 of the shipped run (a new run with --config): the default configuration, except that rewards
# were not yet scaled (reward_scale arrived during the run; see config.py).
ppo:
  reward_scale: 1.0
# It also trained the weightless upper body all six stages did (config.py, upper_body_weightless).
env:
  upper_body_weightless: true
