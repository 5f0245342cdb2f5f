# Table IV: how the Choice Policy picks its proposal. The learned score against a random proposal, the
# mean of the proposals, and a single head (the best and the worst by validation MSE at the last epoch).
# The run is the shipped policy's (policy_service/policies/dishwasher_choice is its float16 export).
task: dishwasher
episodes: 30
seed: 5000
max_episode_s: 80
execute_steps: 12
policies:
  choice: runs/fixedcam_wide/choice
conditions: [in_distribution, select_random, select_mean, head_best, head_worst]
