# Stage 1 of the shipped run (a new run with --config): the default configuration, except that rewards
# were not yet scaled (reward_scale arrived during the run; see config.py).
ppo:
  reward_scale: 1.0
# It also trained the weightless upper body and the welded waist the first stages did (config.py,
# upper_body_weightless, freeze_waist).
env:
  upper_body_weightless: true
  freeze_waist: true
