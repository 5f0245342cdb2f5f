# Stage 1 of the shipped run (a new run with --config): the default configuration, except that rewards
# were not yet scaled (reward_scale arrived during the run; see config.py).
ppo:
  reward_scale: 1.0
